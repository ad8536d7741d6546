"""Case 4's tube in the composed scene: the contacts the tips get, and what a step costs."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.engine import loop
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.world.curve_files import builtin_curve
from telehaptic_mj.world.curves import torus_ring_deviation
from telehaptic_mj.world.scene import HandMass, Scene, build_scene, set_pose

MIDPHASE = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)


def _tube_scene() -> Scene:
    return build_scene(builtin_curve("cubic_tori"), trainer_hand=HandMass(0.554),
                       trainee_hand=HandMass(0.554))


def _tip_points(scene: Scene, n: int, seed: int) -> np.ndarray:
    """Tip centres (n, 3) [m] inside the tube: on the path's cross sections at random arc
    lengths, in random directions across it; half of them from the axis to half the bore's
    clearance (free of the wall), half from the clearance to 1.5 mm into the wall."""
    curve = scene.curve
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.05, 0.95, n) * curve.length
    base, tangent = curve.point_and_tangent_at(s)
    u = rng.normal(size=(n, 3))
    u -= np.sum(u * tangent, axis=1, keepdims=True) * tangent
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    bore = curve.major_radius - curve.minor_radius
    clearance = bore - TIP_RADIUS
    reach = np.where(np.arange(n) % 2 == 0, rng.uniform(0.0, 0.5 * clearance, n),
                     rng.uniform(clearance, clearance + 1.5e-3, n))
    return base + reach[:, None] * u


def _contacts_at(scene: Scene, data: mujoco.MjData, point: np.ndarray) -> list[tuple]:
    """Both tips at ``point`` (each device by its own IK): every contact MuJoCo makes, as
    (geom1, geom2, dist, frame, pos) tuples, in MuJoCo's order."""
    for dev in scene.devices:
        set_pose(scene.model, data, dev, closedform.ik(dev.params, point[None, :])[0])
    mujoco.mj_forward(scene.model, data)
    return [(int(c.geom[0]), int(c.geom[1]), float(c.dist), tuple(c.frame), tuple(c.pos))
            for c in data.contact[: data.ncon]]


def test_the_tube_scene_builds_without_the_midphase() -> None:
    assert _tube_scene().model.opt.disableflags & MIDPHASE


def test_without_the_midphase_the_tips_get_the_same_contacts_in_the_same_order() -> None:
    """The midphase only prunes pairs; turning it off must not add, drop or reorder any
    contact (the golden results hold the trajectories bit for bit on the same grounds)."""
    off = _tube_scene()
    on = _tube_scene()
    on.model.opt.disableflags &= ~MIDPHASE
    d_off, d_on = mujoco.MjData(off.model), mujoco.MjData(on.model)
    touched = 0
    for point in _tip_points(off, 300, seed=4):
        got = _contacts_at(off, d_off, point)
        assert got == _contacts_at(on, d_on, point)
        touched += bool(got)
    assert touched > 100  # the states reach the wall, not only the free bore


def test_each_tip_meets_the_wall_where_the_analytic_torus_says_within_the_ring_bound() -> None:
    """At each tip centre, the deepest MuJoCo contact depth of that tip equals the analytic
    penetration into the tori (:meth:`Curve.penetration`) within the capsule ring's stated
    deviation from the torus (:func:`torus_ring_deviation`); a tip deeper than that bound
    always has a contact and one farther out than it never does."""
    scene = _tube_scene()
    curve = scene.curve
    bound = torus_ring_deviation(curve.major_radius) + 1e-9
    data = mujoco.MjData(scene.model)
    checked = {"in": 0, "out": 0}
    for point in _tip_points(scene, 300, seed=5):
        contacts = _contacts_at(scene, data, point)
        for dev in scene.devices:
            centre = data.geom_xpos[dev.tip_geom]
            np.testing.assert_allclose(centre, point, atol=1e-9)  # IK put the tip there
            analytic = float(curve.penetration(centre[None, :]).max())
            depths = [-c[2] for c in contacts if dev.tip_geom in c[:2]]
            if analytic > bound:
                assert depths, (dev.role, analytic)
                assert max(depths) == pytest.approx(analytic, abs=bound)
                checked["in"] += 1
            elif analytic < -bound:
                assert not depths, (dev.role, analytic, depths)
                checked["out"] += 1
    assert min(checked.values()) > 50, checked


def _loop_cpu_per_step(key: str, duration: float) -> float:
    """CPU seconds per step of case ``key``'s loop (bounded memory, as ``telehaptic run``),
    its final metrics included."""
    act = build_actors(case_config(key, duration=duration))
    t0 = time.process_time()
    result = loop.TelehapticLoop(act).run(bounded=True)
    cpu = time.process_time() - t0
    assert result.metrics is not None  # the run accumulated its metrics chunk by chunk
    return cpu / act.n_steps


def test_a_case_4_step_costs_at_most_two_and_a_half_case_3_steps() -> None:
    """The loop as ``telehaptic run`` drives it (bounded memory: a run longer than
    :data:`loop.CHUNK_STEPS` steps accumulates its metrics chunk by chunk, the tube's
    distance to the path and penetration at every step among them), case 3 and case 4
    alternating in this process, the cheapest of three runs each.

    The tube's 720 capsules and its metrics make a case 4 step cost about twice a case 3
    step; the bound leaves a quarter of that again for a loaded machine, and fails a tube
    whose metrics or collisions cost several case 3 steps."""
    duration = 1.05 * loop.CHUNK_STEPS * 1e-3  # [s]: one chunk flushed in the run, one after
    cost: dict[str, list[float]] = {"3": [], "4": []}
    for _ in range(3):
        for key in cost:
            cost[key].append(_loop_cpu_per_step(key, duration))
    ratio = min(cost["4"]) / min(cost["3"])
    assert ratio <= 2.5, (ratio, cost)
