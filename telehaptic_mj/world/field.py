"""The magnetic field: an attractive force field that keeps a tip on a curve.

The thesis's other solution for keeping a blind trainee on the curve (Sections 1.2 and
5.4: GHOST's ``gstConstantForceField`` around the spheres, left out then for its CPU
cost); OpenHaptics' snap constraint is the same idea.

* :class:`FieldParams` — the force law's constants;
* :class:`RideLine` — the line the tip rides on, as a fine polyline, and the distance of
  points to its *ribbon* (the line swept back along ``-touch_normal`` into the spheres,
  as far as their centres);
* :func:`field_force` — the force law over arrays with a leading simulation axis;
* :func:`field_energy` — its potential, for energy checks;
* :class:`FieldRenderer` — the per-step form the 1 kHz loop calls: the force at the
  slave's *sensed* tip, rendered by its motors as tau = J^T F, saturated and rounded
  by its DAC like every other torque it outputs; its record :class:`FieldState`, stepped
  by :func:`field_kernel`;
* :class:`NoField` — the record of a run without a field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import ROW, SHARED
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.dac import saturate_quantise
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.devices.params import DeviceParams
from telehaptic_mj.errors import OptionError

RIDE_SPACING = 2.5e-4
"""[m] Polyline step of the ride line: its chords stay within kappa d^2 / 8 < 1e-6 m of
the spline for the built-in curves' tightest bend (13.3 mm)."""


SEARCH_WINDOW = 16
"""Segments searched either side of the last step's nearest one (4 mm of line; a tip
moves ~0.02 mm per 1 ms step). Exact as long as no two parts of the line come within
twice the capture radius of each other (a graph y = f(x) never does)."""


@dataclass(frozen=True)
class FieldParams:
    """The force law (:func:`field_force`). SI units.

    With d the distance from the tip's centre to the ride line's ribbon (the line swept
    back into the spheres as far as their centres, :class:`RideLine`), w the unit vector
    from the ribbon's nearest point to the tip, u = d / ``capture`` and t the line's
    tangent there:

        F = -K d (1 - u)^2 w  -  B (1 - u)^2 (v - (v.t) t)      for d < capture,
        F = 0                                                   beyond,

    the damping term clipped to ``max_damping_force``. The spring part is -grad U(d) with
    U(d) = K (d^2/2 - 2 d^3 / (3 R) + d^4 / (4 R^2)) (R = capture): conservative, hence
    lossless; the damping part opposes the velocity across the line, hence dissipative.
    The spring is continuous with zero slope at the capture radius (a smooth fade-out),
    peaks at d = R/3 with 4 K R / 27, and its stiffness is at most K in every direction
    (K along w at d = 0; f(d)/d = K (1 - u)^2 <= K across; K d kappa / (1 - kappa d) (1 -
    u)^2 <= K along the line where the bend radius 1/kappa is at least 2 R).
    """

    stiffness: float = 500.0
    """K [N/m]: 0.5 N/mm, 27 % of the device's 1.86 N/mm (the case gives the RLS
    correction the budget's rest)."""
    capture: float = 0.006
    """R [m]: the pull reaches 6 mm from the line the tip rides on (the spheres' 4 mm
    radius and 2 mm more)."""
    damping: float = 1.0
    """B [N s/m] across the line: damps the pull's oscillation (well below the trainee
    hand's 6.45 N s/m)."""
    max_damping_force: float = 0.5
    """[N] Cap of the damping term (still dissipative: it opposes the velocity)."""

    def __post_init__(self) -> None:
        for name in ("stiffness", "capture", "damping", "max_damping_force"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise OptionError(f"field {name} must be finite and >= 0, got {v!r}")
        if self.capture == 0:
            raise OptionError("field capture must be > 0 m")

    @property
    def peak_force(self) -> float:
        """The spring part's largest force [N], 4 K R / 27 at d = R / 3."""
        return 4.0 * self.stiffness * self.capture / 27.0


class RideLine:
    """The line a tip rides on along a curve, as a polyline every :data:`RIDE_SPACING`.

    ``points`` (k, 3) [m], ``normal`` (3,) the curve's touch normal, or zero (the ribbon
    is the line: a tube, or ``ribbon=False``); ``depth`` [m] how far the ribbon runs from
    the line along ``-normal``: the ride offset (sphere + tip radius), down to the
    spheres' centres, the curve's own plane.

    A tip pressed into the spheres is on the ribbon (d = 0: the field does not push it
    out); no tip resting on the spheres or between two of them sinks deeper than their
    centres. Bounded there, the ribbon's far edge is the path itself, so the field
    reaches ``capture`` behind the curve's plane and no further: with a capture radius
    below the ride offset (6 mm < 8 mm for the built-in curves) a tip behind the spheres
    (its centre at least the ride offset behind the plane) feels no pull, and a trainee
    who slips off behind the curve is not led along it from behind. The distance to the
    bounded ribbon is still a distance to a fixed set: the field stays conservative and
    continuous, and its edge is a line, with the same stiffness bound as the line's.
    """

    def __init__(self, curve: object, tip_radius: float = TIP_RADIUS, ribbon: bool = True
                 ) -> None:
        n = max(int(math.ceil(curve.length / RIDE_SPACING)) + 1, 2)
        s = np.linspace(0.0, curve.length, n)
        self.points = np.ascontiguousarray(curve.ride_point_at(s, tip_radius))
        self.step = float(s[1] - s[0])
        """[m] Arc length between neighbouring points."""
        normal = np.asarray(curve.touch_normal, dtype=float)
        # Only a raised line has a side the tip rides on; in a tube the ribbon is the line.
        # ``ribbon`` False: distances to the line itself (how far off the path a tip is).
        ride = ribbon and curve.ride_offset(tip_radius) > 0
        self.normal = normal / np.linalg.norm(normal) if ride else np.zeros(3)
        self.depth = float(curve.ride_offset(tip_radius)) if ride else 0.0
        """[m] How far the ribbon runs back from the line along ``-normal``."""

    def nearest(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For points ``x`` (n, 3) [m]: the vector w_vec (n, 3) from the ribbon's nearest
        point to x, its length d (n,) [m] and the line's unit tangent there (n, 3)."""
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
        w = np.empty_like(x)
        d = np.empty(len(x))
        t = np.empty_like(x)
        _nearest_kernel(self.points, self.normal, self.depth, x, w, d, t, np.full(len(x), -1),
                        0, np.inf, np.empty(len(x)))
        return w, d, t

    def locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`nearest` and the arc length [m] (n,) of the nearest point."""
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
        w = np.empty_like(x)
        d = np.empty(len(x))
        t = np.empty_like(x)
        seg = np.full(len(x), -1)
        u = np.empty(len(x))
        _nearest_kernel(self.points, self.normal, self.depth, x, w, d, t, seg, 0, np.inf, u)
        return w, d, t, (seg + u) * self.step


@njit(cache=True)
def _segment_distance2(q: np.ndarray, i: int, x: np.ndarray, a: int) -> tuple[float, float]:
    """Squared distance from x[a] to the segment q[i] q[i+1] and the nearest point's
    parameter u in [0, 1]."""
    ex = q[i + 1, 0] - q[i, 0]
    ey = q[i + 1, 1] - q[i, 1]
    ez = q[i + 1, 2] - q[i, 2]
    rx = x[a, 0] - q[i, 0]
    ry = x[a, 1] - q[i, 1]
    rz = x[a, 2] - q[i, 2]
    u = (rx * ex + ry * ey + rz * ez) / (ex * ex + ey * ey + ez * ez)
    u = min(max(u, 0.0), 1.0)
    dx = rx - u * ex
    dy = ry - u * ey
    dz = rz - u * ez
    return dx * dx + dy * dy + dz * dz, u


@njit(cache=True)
def _nearest_kernel(
    q: np.ndarray, normal: np.ndarray, depth: float, x: np.ndarray, w_out: np.ndarray,
    d_out: np.ndarray, t_out: np.ndarray, hint: np.ndarray, window: int, capture: float,
    u_out: np.ndarray,
) -> None:
    """Nearest point of the polyline ``q`` (k, 3) to each x (n, 3), exact per segment;
    then up to ``depth`` [m] of the component along -``normal`` (into the spheres) is
    dropped: the distance to the ribbon, the line swept ``depth`` back along -``normal``
    (exact for a line in a plane across ``normal``, as a curve's path is). Writes the
    offset vector, its length and the segment's unit tangent.

    ``hint`` (n,) int: the segment found last time for each point (-1: none). The search
    looks ``window`` segments either side of it, and the whole polyline when there is no
    hint, when the best segment is at the window's edge (the tip moved along more than
    the window) or when the point is at least ``capture`` [m] from it (another part of the
    line may be nearer). ``hint`` is updated, and ``u_out`` (n,) gets the nearest point's
    place in its segment (0 to 1).
    """
    k = q.shape[0] - 1  # segments
    for a in range(x.shape[0]):
        h = hint[a]
        lo, hi = 0, k
        if h >= 0:
            lo, hi = max(h - window, 0), min(h + window + 1, k)
        best, bi, bu = 1e300, 0, 0.0
        for i in range(lo, hi):
            dd, u = _segment_distance2(q, i, x, a)
            if dd < best:
                best, bi, bu = dd, i, u
        edge = (bi == lo and lo > 0) or (bi == hi - 1 and hi < k)
        if h >= 0 and (edge or best >= capture * capture):
            for i in range(k):
                dd, u = _segment_distance2(q, i, x, a)
                if dd < best:
                    best, bi, bu = dd, i, u
        hint[a] = bi
        u_out[a] = bu
        ex = q[bi + 1, 0] - q[bi, 0]
        ey = q[bi + 1, 1] - q[bi, 1]
        ez = q[bi + 1, 2] - q[bi, 2]
        el = math.sqrt(ex * ex + ey * ey + ez * ez)
        wx = x[a, 0] - q[bi, 0] - bu * ex
        wy = x[a, 1] - q[bi, 1] - bu * ey
        wz = x[a, 2] - q[bi, 2] - bu * ez
        along = wx * normal[0] + wy * normal[1] + wz * normal[2]
        # Into the spheres: on the ribbon down to ``depth``, beyond it the ribbon's edge.
        along = max(along, -depth)
        if along < 0.0:
            wx -= along * normal[0]
            wy -= along * normal[1]
            wz -= along * normal[2]
        w_out[a, 0] = wx
        w_out[a, 1] = wy
        w_out[a, 2] = wz
        d_out[a] = math.sqrt(wx * wx + wy * wy + wz * wz)
        t_out[a, 0] = ex / el
        t_out[a, 1] = ey / el
        t_out[a, 2] = ez / el


@njit(cache=True)
def _force_kernel(
    k_spring: float, capture: float, b: float, f_damp_max: float, w: np.ndarray,
    d: np.ndarray, t: np.ndarray, v: np.ndarray, out: np.ndarray,
) -> None:
    """The force law of :class:`FieldParams` from :meth:`RideLine.nearest`'s output."""
    for a in range(w.shape[0]):
        for c in range(3):
            out[a, c] = 0.0
        if d[a] >= capture:
            continue
        fade = (1.0 - d[a] / capture) ** 2
        # Spring: -K d fade w/d = -K fade w_vec (continuous through d = 0).
        for c in range(3):
            out[a, c] = -k_spring * fade * w[a, c]
        vt = v[a, 0] * t[a, 0] + v[a, 1] * t[a, 1] + v[a, 2] * t[a, 2]
        fx = -b * fade * (v[a, 0] - vt * t[a, 0])
        fy = -b * fade * (v[a, 1] - vt * t[a, 1])
        fz = -b * fade * (v[a, 2] - vt * t[a, 2])
        mag = math.sqrt(fx * fx + fy * fy + fz * fz)
        scale = f_damp_max / mag if mag > f_damp_max else 1.0
        out[a, 0] += scale * fx
        out[a, 1] += scale * fy
        out[a, 2] += scale * fz


def field_force(params: FieldParams, line: RideLine, x: np.ndarray, v: np.ndarray
                ) -> np.ndarray:
    """The field's force [N] (n, 3) on tips at ``x`` [m] moving at ``v`` [m/s], (n, 3)."""
    w, d, t = line.nearest(x)
    out = np.empty_like(w)
    _force_kernel(params.stiffness, params.capture, params.damping, params.max_damping_force,
                  w, d, t, np.ascontiguousarray(v, dtype=float).reshape(-1, 3), out)
    return out


def field_energy(params: FieldParams, d: np.ndarray) -> np.ndarray:
    """The spring part's potential U(d) [J] at distances ``d`` [m] (:class:`FieldParams`);
    K R^2 / 12 beyond the capture radius."""
    r = params.capture
    dd = np.minimum(np.asarray(d, dtype=float), r)
    return params.stiffness * (dd**2 / 2 - 2 * dd**3 / (3 * r) + dd**4 / (4 * r * r))


@njit(cache=True)
def _render_kernel(
    l1: float, l2: float, theta: np.ndarray, dtheta: np.ndarray, tip: np.ndarray,
    vel: np.ndarray,
) -> None:
    """Tip position (3.10) and velocity J dtheta from (n, 3) angles and rates
    (:func:`telehaptic_mj.devices.closedform.tip_point`, ``jac_entries``)."""
    for a in range(theta.shape[0]):
        t1, t2, t3 = theta[a, 0], theta[a, 1], theta[a, 2]
        tip[a, 0], tip[a, 1], tip[a, 2] = closedform.tip_point(l1, l2, t1, t2, t3)
        j = closedform.jac_entries(l1, l2, t1, t2, t3)
        w1, w2, w3 = dtheta[a, 0], dtheta[a, 1], dtheta[a, 2]
        vel[a, 0] = j[0] * w1 + j[1] * w2 + j[2] * w3
        vel[a, 1] = j[4] * w2 + j[5] * w3  # j[3] = 0: y does not move with theta1
        vel[a, 2] = j[6] * w1 + j[7] * w2 + j[8] * w3


@njit(cache=True)
def _add_torque_kernel(
    l1: float, l2: float, theta: np.ndarray, force: np.ndarray, limit: np.ndarray,
    quantum: np.ndarray, jtf: np.ndarray, tau: np.ndarray,
) -> None:
    """tau <- dac(sat(tau + J^T F)): the field's torque ``jtf`` = J^T F
    (:func:`telehaptic_mj.devices.closedform.tip_torque_kernel`) added to the slave's command
    and the sum saturated at ``limit`` and rounded to ``quantum`` (0: exact)
    (:func:`telehaptic_mj.devices.dac.saturate_quantise`), (n, 3)."""
    closedform.tip_torque_kernel(l1, l2, theta, force, jtf)
    for a in range(theta.shape[0]):
        for j in range(3):
            tau[a, j] = saturate_quantise(tau[a, j] + jtf[a, j], limit[j], quantum[j])


@njit(cache=True)
def field_kernel(field: FieldState, theta: np.ndarray, dtheta: np.ndarray, tau: np.ndarray
                 ) -> None:
    """One step of :class:`FieldRenderer` (its record ``field``): the force at the tip of
    the sensed angles ``theta`` [rad] moving at J dtheta (``dtheta`` [rad/s], (n_sim, 3)),
    its J^T F added to ``tau`` (n_sim, 3) [N m] in place, saturated and rounded."""
    _render_kernel(field.l1, field.l2, theta, dtheta, field.tip, field.vel)
    _nearest_kernel(field.points, field.normal, field.depth, field.tip, field.w, field.d,
                    field.t, field.hint, field.window, field.capture, field.u)
    _force_kernel(field.stiffness, field.capture, field.damping, field.max_damping_force,
                  field.w, field.d, field.t, field.vel, field.force)
    _add_torque_kernel(field.l1, field.l2, theta, field.force, field.limit, field.quantum,
                       field.jtf, tau)


class FieldState(NamedTuple):
    """The field as the slave renders it (:class:`FieldRenderer`) for ``n_sim``
    simulations; SI units."""

    l1: float
    """The slave's link lengths [m]."""
    l2: float
    tip: np.ndarray
    """The sensed tip (n_sim, 3) [m]."""
    vel: np.ndarray
    """Its velocity J dtheta (n_sim, 3) [m/s]."""
    points: np.ndarray
    """The ride line's polyline (k, 3) [m] (:class:`RideLine`)."""
    normal: np.ndarray
    """Its ribbon's normal (3,), or zero."""
    depth: float
    """How far the ribbon runs back along -normal [m]."""
    w: np.ndarray
    """From the ribbon's nearest point to the tip (n_sim, 3) [m]."""
    d: np.ndarray
    """Its length (n_sim,) [m]."""
    t: np.ndarray
    """The line's unit tangent there (n_sim, 3)."""
    hint: np.ndarray
    """The segment nearest each tip last step (n_sim,) int (-1: search all)."""
    window: int
    """Segments searched either side of the hint (:data:`SEARCH_WINDOW`)."""
    capture: float
    """R [m] (:class:`FieldParams`)."""
    u: np.ndarray
    """The nearest point's place in its segment (n_sim,), 0 to 1."""
    stiffness: float
    """K [N/m]."""
    damping: float
    """B [N s/m]."""
    max_damping_force: float
    """[N]"""
    force: np.ndarray
    """The last step's field force (n_sim, 3) [N]."""
    limit: np.ndarray
    """The slave's torque limits (3,) [N m]."""
    quantum: np.ndarray
    """Its DAC's step (3,) [N m] (0: exact)."""
    jtf: np.ndarray
    """The field's joint torques J^T F (n_sim, 3) [N m] (scratch)."""

    axes = {"l1": SHARED, "l2": SHARED, "tip": ROW, "vel": ROW, "points": SHARED,
            "normal": SHARED, "depth": SHARED, "w": ROW, "d": ROW, "t": ROW, "hint": ROW,
            "window": SHARED, "capture": SHARED, "u": ROW, "stiffness": SHARED,
            "damping": SHARED, "max_damping_force": SHARED, "force": ROW, "limit": SHARED,
            "quantum": SHARED, "jtf": ROW}
    kernel = field_kernel


@njit(cache=True)
def no_field_kernel(field: NoField, theta: np.ndarray, dtheta: np.ndarray, tau: np.ndarray
                    ) -> None:
    """A run without a field: ``tau`` stays as it is."""


class NoField(NamedTuple):
    """No field: a record without state, whose kernel adds nothing (the compiled loop for
    it has no field step at all)."""

    axes = {}
    kernel = no_field_kernel


class FieldRenderer:
    """The field as the slave renders it each step (preallocated, no per-step allocation).

    The device knows its tip only through its sensors: the force is computed at the tip
    of the sensed angles, moving at J(theta) dtheta of the sensed rates, and output
    through the motors as tau = J^T F on top of the controller's command.
    """

    def __init__(self, params: FieldParams, curve: object, device: DeviceParams, n_sim: int,
                 quantum: np.ndarray) -> None:
        self.params = params
        self.line = RideLine(curve)
        self.l1, self.l2 = float(device.l1), float(device.l2)
        self.limit = np.asarray(device.torque_limit_array, dtype=float)
        self.quantum = np.asarray(quantum, dtype=float)
        self.tip = np.zeros((n_sim, 3))
        self.vel = np.zeros((n_sim, 3))
        self.w = np.zeros((n_sim, 3))
        self.d = np.zeros(n_sim)
        self.t = np.zeros((n_sim, 3))
        self.force = np.zeros((n_sim, 3))
        """The last step's field force [N], (n_sim, 3)."""
        self.hint = np.full(n_sim, -1, dtype=np.int64)
        """The polyline segment nearest to each tip last step (-1: search all)."""
        self.u = np.zeros(n_sim)
        ln = self.line
        self.state = FieldState(
            self.l1, self.l2, self.tip, self.vel, ln.points, ln.normal, float(ln.depth),
            self.w, self.d, self.t, self.hint, SEARCH_WINDOW, float(params.capture), self.u,
            float(params.stiffness), float(params.damping), float(params.max_damping_force),
            self.force, self.limit, self.quantum, np.zeros((n_sim, 3)))
        """The renderer's record (the same arrays), which the compiled loop steps."""

    def add_torque(self, theta: np.ndarray, dtheta: np.ndarray, tau: np.ndarray) -> None:
        """Add the field's J^T F to ``tau`` (n_sim, 3) [N m] in place, saturated and
        rounded; ``theta``, ``dtheta`` (n_sim, 3): the slave's sensed angles and rates
        (:func:`field_kernel`)."""
        field_kernel(self.state, theta, dtheta, tau)
