"""The composed scene: names, prefixes, who may touch what, and stepping without warnings."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from telehaptic_mj.devices import closedform
from telehaptic_mj.experiments.cases import curve_pair
from telehaptic_mj.world.curve_files import builtin_curve
from telehaptic_mj.world.scene import HandMass, build_scene, set_pose

SCENES = {
    "free": None,
    "spheres": "cubic_spheres",
    "tube": "cubic_tori",
}


def _scene(kind: str):
    name = SCENES[kind]
    curve = None if name is None else builtin_curve(name)
    return build_scene(curve, trainer_hand=HandMass(0.554), trainee_hand=HandMass(0.554))


@pytest.mark.parametrize("kind", sorted(SCENES))
def test_every_body_joint_site_actuator_is_named_with_its_prefix(kind: str) -> None:
    m = _scene(kind).model
    for obj, count in (("body", m.nbody), ("joint", m.njnt), ("site", m.nsite),
                       ("actuator", m.nu)):
        names = [mujoco.mj_id2name(m, getattr(mujoco.mjtObj, f"mjOBJ_{obj.upper()}"), i)
                 for i in range(count)]
        assert all(names), f"unnamed {obj}"
        assert len(set(names)) == len(names), f"duplicate {obj} names"
    for i in range(m.njnt):
        assert m.joint(i).name.startswith(("master/", "slave/"))
    for role in ("master", "slave"):
        for j in ("theta1", "theta2", "theta3"):
            m.joint(f"{role}/{j}")
        m.site(f"{role}/tip")


@pytest.mark.parametrize("kind", sorted(SCENES))
def test_only_the_tips_can_touch_and_only_the_curve(kind: str) -> None:
    sc = _scene(kind)
    m = sc.model
    tips = {sc.master.tip_geom, sc.slave.tip_geom}

    def can_collide(a: int, b: int) -> bool:
        return bool((m.geom_contype[a] & m.geom_conaffinity[b])
                    or (m.geom_contype[b] & m.geom_conaffinity[a]))

    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            if can_collide(a, b):
                pair = {a, b}
                assert len(pair & tips) == 1, (m.geom(a).name, m.geom(b).name)
                other = (pair - tips).pop()
                assert other in set(sc.curve_geoms.tolist()), m.geom(other).name


@pytest.mark.parametrize("kind", sorted(SCENES))
def test_scene_steps_1s_under_random_torques_without_mujoco_warnings(kind: str) -> None:
    sc = _scene(kind)
    m = sc.model
    d = mujoco.MjData(m)
    spheres, _ = curve_pair()
    start = spheres.start_point()
    for dev in sc.devices:
        set_pose(m, d, dev, closedform.ik(dev.params, start))
    rng = np.random.default_rng(3)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for step in range(1000):
        if step % 10 == 0:
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
    warnings = [d.warning[i].number for i in range(int(mujoco.mjtWarning.mjNWARNING))]
    assert not any(warnings), warnings
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()


def test_both_tips_start_at_the_origin_in_the_zero_pose() -> None:
    sc = _scene("free")
    d = mujoco.MjData(sc.model)
    mujoco.mj_forward(sc.model, d)
    for dev in sc.devices:
        np.testing.assert_allclose(d.site_xpos[dev.tip_site], 0.0, atol=1e-12)
