"""The magnetic field: its force law against the formula with an independent nearest
point, bounded, continuous, within its stiffness, passive; and the case that renders it."""

from __future__ import annotations

import numpy as np
import pytest

from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import CASES, case_config, curve_pair
from telehaptic_mj.world.curve_files import builtin_curve
from telehaptic_mj.world.field import FieldParams, RideLine, field_energy, field_force

P = FieldParams()


@pytest.fixture(scope="module")
def curve():
    return builtin_curve("cubic_spheres")


@pytest.fixture(scope="module")
def line(curve):
    return RideLine(curve)


def _points_near(curve, rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    """Random points within ``spread`` [m] of the ride line (every direction)."""
    s = rng.uniform(0.01, curve.length - 0.01, n)
    base = curve.ride_point_at(s)
    return base + rng.uniform(-spread, spread, (n, 3))


def _reference(curve, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The documented law with the nearest point found by brute force on the spline
    itself, sampled every ~0.8 um (not the polyline the field uses)."""
    s = np.linspace(0.0, curve.length, 200001)
    ride = curve.ride_point_at(s)
    tangent = curve.tangent_at(s)
    n = np.asarray(curve.touch_normal, float)
    out = np.zeros_like(x)
    for a in range(len(x)):
        k = int(np.argmin(np.linalg.norm(ride - x[a], axis=1)))
        w = x[a] - ride[k]
        if w @ n < 0:  # into the spheres: on the ribbon, as far back as the path's plane
            w = w - max(w @ n, -curve.ride_offset()) * n
        d = np.linalg.norm(w)
        if d >= P.capture:
            continue
        fade = (1 - d / P.capture) ** 2
        t = tangent[k]
        damp = -P.damping * fade * (v[a] - (v[a] @ t) * t)
        mag = np.linalg.norm(damp)
        if mag > P.max_damping_force:
            damp *= P.max_damping_force / mag
        out[a] = -P.stiffness * fade * w + damp
    return out


def test_the_force_matches_the_documented_law(curve, line) -> None:
    rng = np.random.default_rng(3)
    x = _points_near(curve, rng, 200, 0.007)
    v = rng.normal(0.0, 0.05, (200, 3))
    got = field_force(P, line, x, v)
    want = _reference(curve, x, v)
    # The field follows a polyline of 0.25 mm chords: a chord's direction differs from the
    # spline's tangent by up to kappa * 0.125 mm (3.1e-3 rad on the cubic, bend radius
    # 40.3 mm), which turns the force by as much; the chords' sag (< 0.2 um) and the
    # reference's sampling (0.4 um) add K x 0.6 um.
    bound = 0.125e-3 / 0.0403 * np.linalg.norm(want, axis=1) + P.stiffness * 0.6e-6
    assert np.all(np.linalg.norm(got - want, axis=1) <= bound)
    assert np.abs(want).max() > 0.2  # the points do feel the field


def test_the_pull_is_bounded_and_fades_smoothly_at_the_capture_radius(curve, line) -> None:
    s = 0.5 * curve.length
    base = curve.ride_point_at(s)
    across = np.cross(curve.touch_normal, curve.tangent_at(s))
    d = np.linspace(0.0, 1.2 * P.capture, 1201)
    f = field_force(P, line, base + d[:, None] * across, np.zeros((len(d), 3)))
    mag = np.linalg.norm(f, axis=1)
    assert mag.max() == pytest.approx(P.peak_force, rel=1e-3)  # 4 K R / 27
    assert d[np.argmax(mag)] == pytest.approx(P.capture / 3, abs=2e-5)
    assert np.all(mag[d > P.capture + 1e-9] == 0.0)
    # Continuous with zero slope at R: the force just inside is second order in R - d.
    eps = 1e-4
    inside = field_force(P, line, (base + (P.capture - eps) * across)[None], np.zeros((1, 3)))
    assert np.linalg.norm(inside) == pytest.approx(P.stiffness * P.capture * (eps / P.capture)
                                                   ** 2, rel=0.05)
    # It pulls toward the line.
    assert np.all(np.einsum("ij,j->i", f[1:1000], across) < 0)


def test_pressed_into_the_spheres_the_field_does_not_push_back(curve, line) -> None:
    s = np.linspace(0.02, curve.length - 0.02, 50)
    pressed = curve.ride_point_at(s) - 0.001 * curve.touch_normal  # 1 mm into the spheres
    f = field_force(P, line, pressed, np.zeros_like(pressed))
    assert np.all(f @ curve.touch_normal == 0.0)  # nothing pushes the tip out
    # In the plane, what is left is the spline's distance from the 0.25 mm chords
    # (sag kappa d^2 / 8 < 0.2 um): K x 0.2 um = 0.1 mN.
    assert np.abs(f).max() < P.stiffness * 2e-7


def test_behind_the_spheres_a_tip_feels_no_pull(curve, line) -> None:
    """The ribbon ends at the path's plane (the spheres' centres): a tip more than the
    capture radius behind that plane (the spheres' back, ride offset behind it, is
    further) feels nothing, wherever it is across the curve, and on the way there the
    force changes no faster than K."""
    n = np.asarray(curve.touch_normal, float)
    rng = np.random.default_rng(11)
    s = rng.uniform(0.01, curve.length - 0.01, 400)
    assert P.capture < curve.ride_offset()  # the condition for the spheres' back
    # Behind the plane by the capture radius up to 2 cm; across it within the capture
    # radius of the path (an unbounded ribbon pulls every one of them sideways).
    back = rng.uniform(P.capture, 0.02, 400)
    inplane = rng.uniform(-P.capture, P.capture, (400, 3))
    inplane -= (inplane @ n)[:, None] * n
    x = curve.point_at(s) - back[:, None] * n + inplane
    f = field_force(P, line, x, rng.normal(0.0, 0.05, (400, 3)))
    assert np.all(f == 0.0)
    # Touching the spheres' back (centre a ride offset behind the plane): nothing either.
    touch = curve.point_at(s) - curve.ride_offset() * n + 0.3 * inplane
    assert np.all(field_force(P, line, touch, np.zeros_like(touch)) == 0.0)
    # From the ride line down past the ribbon's edge, 2 mm across the curve: continuous
    # (steps of 10 um change the force by at most K x 10 um, 1 % for the polyline) and
    # pulling back across; past the edge it pulls toward the edge (+normal) too.
    s0 = 0.5 * curve.length
    across = np.cross(n, curve.tangent_at(s0))
    depth = np.linspace(0.0, curve.ride_offset() + P.capture + 0.002, 1601)
    pts = curve.ride_point_at(s0) + 0.002 * across - depth[:, None] * n
    fd = field_force(P, line, pts, np.zeros_like(pts))
    step = depth[1] - depth[0]
    assert np.linalg.norm(np.diff(fd, axis=0), axis=1).max() <= 1.01 * P.stiffness * step
    assert np.all(fd[depth < curve.ride_offset()] @ across < 0)
    past = (depth > curve.ride_offset() + 1e-4) & (depth < curve.ride_offset() + 0.004)
    assert np.all(fd[past] @ n > 0)
    assert np.all(fd[depth > curve.ride_offset() + np.sqrt(P.capture**2 - 0.002**2)] == 0.0)


def test_the_fields_stiffness_is_at_most_k(curve, line) -> None:
    rng = np.random.default_rng(5)
    x = _points_near(curve, rng, 300, 0.006)
    x[:, 2] = np.abs(x[:, 2])  # the ride side (the ride line is on z = 0)
    zero = np.zeros((1, 3))
    h = 1e-7
    worst = 0.0
    for p in x:
        jac = np.empty((3, 3))
        for c in range(3):
            dp = np.zeros(3)
            dp[c] = h
            jac[:, c] = (field_force(P, line, (p + dp)[None], zero)
                         - field_force(P, line, (p - dp)[None], zero))[0] / (2 * h)
        worst = max(worst, np.linalg.norm(0.5 * (jac + jac.T), 2))
    # The cubic's tightest bend (40 mm) is more than twice the capture radius, the bound's
    # condition; 1 % for the finite differences and the polyline's 0.25 mm kinks.
    assert worst <= P.stiffness * 1.01
    assert worst > 0.5 * P.stiffness  # the probe reached the stiff centre


def test_the_spring_part_does_no_work_round_a_closed_loop(curve, line) -> None:
    """Conservative: the work of F round any closed loop is zero (here circles of 4-8 mm
    crossing the capture radius and the ribbon)."""
    rng = np.random.default_rng(7)
    zero_v = np.zeros((4001, 3))
    scale = P.stiffness * P.capture**2 / 12  # the well's depth [J]
    for _ in range(10):
        s = rng.uniform(0.02, curve.length - 0.02)
        c = curve.ride_point_at(s) + rng.uniform(-0.003, 0.003, 3)
        r = rng.uniform(0.004, 0.008)
        a, b = np.linalg.qr(rng.normal(size=(3, 2)))[0].T
        phi = np.linspace(0.0, 2 * np.pi, 4001)
        pts = c + r * (np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b)
        f = field_force(P, line, pts, zero_v)
        dx = np.diff(pts, axis=0)
        work = np.sum(0.5 * (f[1:] + f[:-1]) * dx)
        pull = np.sum(np.abs(0.5 * (f[1:] + f[:-1]) * dx))
        assert pull > 0.05 * scale  # the loop does pass through the field
        assert abs(work) < 1e-3 * scale


def _energy_run(line, curve, damping: float, device_b: float, steps: int, dt: float,
                hold: bool) -> np.ndarray:
    """A 0.6 kg point (stylus + hand) released 5 mm off the line with 30 mm/s; semi-implicit
    Euler; ``hold``: the force held over each 1 ms step (as the loop renders it)."""
    params = FieldParams(damping=damping)
    m = 0.6
    s0 = 0.3 * curve.length
    across = np.cross(curve.touch_normal, curve.tangent_at(s0))
    x = curve.ride_point_at(s0) + 0.005 * across + 0.002 * curve.touch_normal
    v = np.array([0.01, -0.02, 0.02])
    e = np.empty(steps)
    every = int(round(1e-3 / dt)) if hold else 1
    f = np.zeros(3)
    for i in range(steps):
        if i % every == 0:
            f = field_force(params, line, x[None], v[None])[0]
        v = v + dt * (f - device_b * v) / m
        x = x + dt * v
        _, d, _ = line.nearest(x[None])
        e[i] = 0.5 * m * v @ v + field_energy(params, d)[0]
    return e


def test_the_field_is_passive_in_an_energy_probe(curve, line) -> None:
    # Continuous time (20 us steps): without damping the energy is conserved, with it it
    # never rises.
    e0 = _energy_run(line, curve, damping=0.0, device_b=0.0, steps=20000, dt=2e-5, hold=False)
    assert np.ptp(e0) < 5e-3 * e0[0]  # semi-implicit Euler's bounded energy error
    e1 = _energy_run(line, curve, damping=P.damping, device_b=0.0, steps=20000, dt=2e-5,
                     hold=False)
    # Never rises (1e-12 J: rounding), and the damping across the line takes a part.
    assert np.all(np.diff(e1) < 1e-12) and e1[-1] < 0.9 * e1[0]
    # Rendered at 1 kHz with a hold, the device's own damping must exceed K T / 2 (Colgate
    # and Schenkel's passivity condition for a sampled spring): with 0.3 N s/m > 0.25 the
    # energy ends below its start.
    e2 = _energy_run(line, curve, damping=P.damping, device_b=0.3, steps=3000, dt=1e-4,
                     hold=True)
    assert e2[-1] < e2[0] and e2.max() < 1.01 * e2[0]
    # ...and the hold is what makes the condition needed: with no damping at all the held
    # spring gains energy (the probe can tell).
    e3 = _energy_run(line, curve, damping=0.0, device_b=0.0, steps=3000, dt=1e-4, hold=True)
    assert e3[-1] > 1.002 * e3[0]


def test_case_3field_keeps_the_tip_nearer_the_path_than_case_3() -> None:
    assert CASES["3field"].field is not None and CASES["3"].field is None
    pair = curve_pair()
    off = {}
    across = RideLine(pair[0])  # the ribbon: off the path across it or above it
    for key in ("3", "3field"):
        r = simulate(case_config(key, pair, duration=4.0, seeds=(0, 1)))
        assert r.failure is None
        tips = r.trace.tip_slave
        _, d, _ = across.nearest(tips.reshape(-1, 3))
        off[key] = np.sqrt(np.mean(d.reshape(tips.shape[:2]) ** 2, axis=0))
        limit = r.scene.slave.params.torque_limit_array
        assert np.all(np.abs(r.trace.tau_slave) <= limit + 1e-12)
    assert np.all(off["3field"] < off["3"]), off
