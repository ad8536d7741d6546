"""The servo renderer (:mod:`telehaptic_mj.world.proxy`): its distance against the closed-form
torus distance and finite differences, the proxy on the surfaces and never through them, the
spring-damper against K depth + B rate, and the loop's objects that no longer push as contacts."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from telehaptic_mj.devices import closedform
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import SERVO_SURFACE, case_config
from telehaptic_mj.world.curve_files import builtin_curve
from telehaptic_mj.world.curves import torus_distance
from telehaptic_mj.world.proxy import (
    MAX_ACTIVE,
    STEP_MAX,
    grown_objects,
    object_distance,
    proxy_force,
    proxy_step,
)
from telehaptic_mj.world.scene import set_pose

RNG_SEED = 7


def _settle(objs: tuple, x: np.ndarray, p: np.ndarray, samples: int = 50) -> np.ndarray:
    """The proxy after ``samples`` servo samples with the tip held at ``x``."""
    centres, axis, major, minor = objs
    normals, resting = np.zeros((MAX_ACTIVE, 3)), np.zeros(MAX_ACTIVE, dtype=np.int64)
    for _ in range(samples):
        p = np.array(proxy_step(centres, axis, major, minor, major + minor, STEP_MAX,
                                4, 3, *x, *p, normals, resting))
    return p


def test_the_distance_is_the_closed_form_torus_distance_and_its_gradient() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        c = rng.uniform(-0.01, 0.01, 3)
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        x = c + rng.uniform(-0.015, 0.015, 3)
        r = x - c
        phi, *g = object_distance(*c, *a, 0.0063, 0.006, *x)
        assert phi == pytest.approx(torus_distance(*r, *a, 0.0063, 0.006), abs=1e-15)
        # The gradient by central differences (step 1e-7 m; the distance is smooth there,
        # its second derivative ~1/(6 mm), so the error is ~1e-7 / 6e-3 ~ 1e-5 at most).
        fd = [(object_distance(*c, *a, 0.0063, 0.006, *(x + e))[0]
               - object_distance(*c, *a, 0.0063, 0.006, *(x - e))[0]) / 2e-7
              for e in 1e-7 * np.eye(3)]
        np.testing.assert_allclose(g, fd, atol=1e-5)
        # A sphere is the torus of ring radius 0.
        assert object_distance(*c, *a, 0.0, 0.008, *x)[0] == pytest.approx(
            np.linalg.norm(r) - 0.008, abs=1e-15)


def test_the_proxy_settles_on_the_sphere_surface_nearest_the_tip() -> None:
    curve = builtin_curve("cubic_spheres")
    objs = grown_objects(curve)
    centre, grown = curve.centres[10], objs[3]
    others = np.delete(curve.centres, 10, axis=0)
    rng = np.random.default_rng(RNG_SEED)
    checked = 0
    for _ in range(200):
        u = rng.normal(size=3)
        u[2] = abs(u[2]) + 0.5  # on the side the tip rides on
        u /= np.linalg.norm(u)
        expected = centre + grown * u
        # Only where that point is on the union's surface (the grown spheres overlap).
        if np.linalg.norm(others - expected, axis=1).min() < grown + 1e-5:
            continue
        checked += 1
        start = centre + (grown + 0.001) * u
        depth = rng.uniform(0.0005, 0.004)
        x = centre + (grown - depth) * u
        p = _settle(objs, x, start)
        # On the grown surface, on the ray from the centre through the tip (the nearest
        # surface point of a sphere).
        assert np.linalg.norm(p - centre) == pytest.approx(grown, abs=1e-12)
        np.testing.assert_allclose(p, expected, atol=1e-9)
    assert checked >= 10


def test_the_proxy_does_not_pop_through_a_sphere() -> None:
    curve = builtin_curve("cubic_spheres")
    objs = grown_objects(curve)
    centre, grown = curve.centres[10], objs[3]
    up = np.asarray(curve.touch_normal)
    p = centre + (grown + 0.0005) * up
    # The tip driven straight down through the sphere, 0.1 mm a sample, to beyond its far
    # side: the proxy stays on top (a proxy free to jump would follow the nearest surface).
    for z in np.arange(grown, -grown - 0.002, -1e-4):
        p = _settle(objs, centre + z * up, p, samples=1)
        assert (p - centre) @ up > 0.0
        assert np.linalg.norm(p - centre) >= grown - 1e-12


def test_the_proxy_stays_in_the_tubes_bore() -> None:
    curve = builtin_curve("cubic_tori")
    objs = grown_objects(curve)
    centres, axis, major, minor = objs
    rng = np.random.default_rng(RNG_SEED)
    s = rng.uniform(0.02, curve.length - 0.02, 30)
    path, tangent = curve.point_and_tangent_at(s)
    for k in range(len(s)):
        across = np.cross(tangent[k], rng.normal(size=3))
        across /= np.linalg.norm(across)
        x = path[k] + rng.uniform(0.0005, 0.003) * across  # into the wall
        p = _settle(objs, x, path[k])
        phi = min(object_distance(*centres[i], *axis[i], major, minor, *p)[0]
                  for i in range(len(centres)))
        # Alternating projections between overlapping grown tori end within a micrometre
        # of the free bore (the tube's clearance is 300 um).
        assert phi >= -1e-6
        # The proxy is no farther from the tip than the bore's edge toward it.
        assert np.linalg.norm(p - path[k]) <= 0.0007
        assert np.linalg.norm(p - x) < np.linalg.norm(x - path[k])


def test_the_force_is_k_depth_plus_b_rate_along_the_normal() -> None:
    rng = np.random.default_rng(RNG_SEED)
    k, b = 230.0, 2.0
    for _ in range(50):
        x = rng.uniform(-0.01, 0.01, 3)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        depth = rng.uniform(1e-5, 3e-3)
        v = rng.normal(scale=0.05, size=3)
        f = np.array(proxy_force(k, b, *x, *(x + depth * n), *v))
        rate = -(v @ n)  # how fast the tip goes deeper
        np.testing.assert_allclose(f, (k * depth + b * rate) * n, rtol=1e-12, atol=1e-15)
    assert proxy_force(k, b, *x, *x, *v) == (0.0, 0.0, 0.0)


def _contacts_with_tip_in_a_sphere(result) -> int:
    """MuJoCo's contacts with the run's model and the slave's tip at a sphere's centre."""
    sc = result.scene
    data = mujoco.MjData(sc.model)
    set_pose(sc.model, data, sc.slave, closedform.ik(sc.slave.params, sc.curve.centres[5]))
    mujoco.mj_forward(sc.model, data)
    return int(data.ncon)


@pytest.mark.parametrize("render", ["contact", "servo"])
def test_servo_rendered_objects_accept_no_contact(render: str) -> None:
    config = case_config("2", render=render, duration=0.05)
    result = simulate(config)
    assert result.failure is None
    touching = _contacts_with_tip_in_a_sphere(result)
    assert (touching == 0) if render == "servo" else (touching > 0)


def test_a_servo_run_renders_the_objects_force_from_the_sensed_tip() -> None:
    """In the loop, the slave's environment torque the trace logs is J^T F of the
    renderer's force at the sensed tip, and the tip is pushed out of the spheres."""
    config = case_config("2", render="servo", duration=2.0)
    config = dataclasses.replace(config, contact=dataclasses.replace(
        config.contact, stiffness=230.0, damping=2.0))
    result = simulate(config)
    assert result.failure is None
    tr = result.trace
    touching = np.abs(tr.tau_env_slave).max(axis=-1) > 0
    assert touching[:, 0].mean() > 0.5  # the trainer presses the curve most of the run
    depth = result.config.curve.penetration(tr.tip_slave[:, 0]).max(axis=1)
    # The trainer's ~1.6 N press over K = 0.23 N/mm is ~7 mm; the spheres hold the tip to
    # within that, and far less than their 8 mm grown radius.
    assert np.nanmax(depth) < 0.008


@pytest.fixture(scope="module")
def servo_run():
    """A short servo-rendered case 3 (0.2 s rest, then 0.6 s of the pass) at the stiffest
    surface the servos render stably."""
    return simulate(case_config("3", render="servo", contact=SERVO_SURFACE, duration=0.8,
                                hold=0.2))


def test_the_trace_carries_each_proxy_on_the_surface_and_its_force(servo_run) -> None:
    tr = servo_run.trace
    curve = servo_run.config.curve
    centres, axis, major, minor = grown_objects(curve)
    k = servo_run.config.contact.stiffness
    pressed = 0
    for proxies, forces, theta, params in (
            (tr.proxy_master, tr.f_object_master, tr.theta_master_sensed,
             servo_run.scene.master.params),
            (tr.proxy_slave, tr.f_object_slave, tr.theta_slave_sensed,
             servo_run.scene.slave.params)):
        tips = closedform.fk(params, theta[:, 0])  # the sensed tips the servo rendered at
        # The damper's part is B |v . n| <= B |v|; the sensed (filtered) tip speed stays
        # within twice the true tip's largest.
        true = tr.tip_master if params is servo_run.scene.master.params else tr.tip_slave
        v_max = 2.0 * np.linalg.norm(np.diff(true[:, 0], axis=0), axis=1).max() / 1e-3
        b = servo_run.config.contact.damping
        for i in range(0, tr.steps_done, 20):
            p, f, x = proxies[i, 0], forces[i, 0], tips[i]
            phi = min(object_distance(*centres[j], *axis[j], major, minor, *p)[0]
                      for j in range(len(centres)))
            assert phi >= -1e-6  # never inside the (grown) objects
            if np.linalg.norm(p - x) > 1e-4:
                pressed += 1
                # The spring part is K (p - x); the rest is the damper, along p - x.
                n = (p - x) / np.linalg.norm(p - x)
                np.testing.assert_allclose(np.cross(f, n), 0.0, atol=1e-9)
                assert abs(f @ n - k * np.linalg.norm(p - x)) <= b * v_max
    assert pressed > 10


def test_a_contact_trace_has_no_proxies() -> None:
    result = simulate(case_config("3", duration=0.05))
    assert not result.trace.servo_rendered and result.trace.f_object_slave is None


def test_the_recording_shows_the_proxies_and_the_curve(servo_run, tmp_path) -> None:
    from rerun.chunk import RrdReader

    from telehaptic_mj.outputs import recording

    path = tmp_path / "servo.rrd"
    recording.record_run(servo_run, path, "3", strict=True)
    entities = {c.entity_path for c in RrdReader(path).stream().to_chunks()}
    assert any(e.endswith("/proxies") for e in entities)
    assert any(e.endswith("/proxy_springs") for e in entities)
    assert any(e.endswith("/curve") for e in entities)  # drawn though not in the run's model


def test_a_sweep_varies_the_rendering_and_refuses_anything_between() -> None:
    from telehaptic_mj.errors import OptionError
    from telehaptic_mj.sweeps.grid import PARAMS, parse_param

    base = case_config("3")
    assert PARAMS["servo"].apply(base, 1.0).render == "servo"
    assert PARAMS["servo"].apply(base, 0.0).render == "contact"
    assert parse_param("servo=0,1") == ("servo", (0.0, 1.0))
    with pytest.raises(OptionError, match="servo: 0.5 is not one of 0, 1"):
        parse_param("servo=0.5")


def test_the_trace_file_carries_the_proxies_and_forces(servo_run, tmp_path) -> None:
    from telehaptic_mj.engine.metrics import case_metrics, summarize
    from telehaptic_mj.experiments.experiment import CaseOutcome
    from telehaptic_mj.outputs.tracefile import load_trace, write_trace

    outcome = CaseOutcome("3", servo_run, summarize(case_metrics(servo_run)), None, None)
    data = load_trace(write_trace(tmp_path / "servo.npz", [outcome]))
    n = servo_run.trace.steps_done
    np.testing.assert_array_equal(data["proxy_slave"][0, :n], servo_run.trace.proxy_slave)
    np.testing.assert_array_equal(data["f_object_master"][0, :n],
                                  servo_run.trace.f_object_master)
