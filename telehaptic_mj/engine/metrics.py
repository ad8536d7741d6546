"""Metrics of a run, from its :class:`telehaptic_mj.engine.trace.Trace` (batch-first).

Every function takes arrays of shape (n_steps, n_sim, ...) and returns one value per
simulation (leading axis n_sim); :func:`summarize` averages over simulations for the
tables.

The thesis's relative tracking error (5.5) is pointwise (theta_m - theta_s)/theta_m and
blows up where theta_m crosses zero; it is aggregated here as
RMS(theta_ref - theta_slave) / RMS(theta_ref) per joint.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.world.curves import torus_sdf

TOUCH_THRESHOLD = 1e-6
"""A tip touches when its contact torque exceeds this [N m] (the solver's zero is exact)."""


def relative_tracking_error(theta_ref: np.ndarray, theta_slave: np.ndarray) -> np.ndarray:
    """RMS(theta_ref - theta_slave) / RMS(theta_ref) per joint, shape (n_sim, 3) [1]."""
    err = np.sqrt(np.mean((theta_ref - theta_slave) ** 2, axis=0))
    ref = np.sqrt(np.mean(theta_ref**2, axis=0))
    return err / np.maximum(ref, 1e-12)


def rms_joint_error(theta_ref: np.ndarray, theta_slave: np.ndarray) -> np.ndarray:
    """RMS(theta_ref - theta_slave) per joint, shape (n_sim, 3) [rad]."""
    return np.sqrt(np.mean((theta_ref - theta_slave) ** 2, axis=0))


def tip_error(tip_master: np.ndarray, tip_slave: np.ndarray) -> np.ndarray:
    """Distance between the tips at every step, shape (n_steps, n_sim) [m]."""
    return np.linalg.norm(tip_master - tip_slave, axis=-1)


def touching(tau_env: np.ndarray) -> np.ndarray:
    """Whether a device's tip is in contact at each step, shape (n_steps, n_sim)."""
    return np.abs(tau_env).max(axis=-1) > TOUCH_THRESHOLD


def penetration(curve: Any, tips: np.ndarray) -> np.ndarray:
    """Deepest penetration of the tips into the curve's primitives per simulation, (n_sim,)
    [m] (analytic geometry; 0 in free space)."""
    if curve is None:
        return np.zeros(tips.shape[1])
    if curve.primitive == "torus":
        return _torus_penetration(curve, tips)
    n_steps, n_sim, _ = tips.shape
    out = np.zeros(n_sim)
    # In chunks: penetration() is (k, count) per call.
    for sim in range(n_sim):
        pts = tips[:, sim]
        depth = 0.0
        for start in range(0, n_steps, 2000):
            depth = max(depth, float(curve.penetration(pts[start : start + 2000]).max()))
        out[sim] = max(depth, 0.0)
    return out


NEAREST_TORI = 16
"""Tori per tip that :func:`_torus_penetration` evaluates: the nearest by centre."""


def _torus_penetration(curve: Any, tips: np.ndarray) -> np.ndarray:
    """:func:`penetration` for a tube: the depth TIP_RADIUS - :func:`torus_sdf` of each tip
    in its :data:`NEAREST_TORI` nearest tori (by centre, a k-d tree), (n_sim,) [m].

    A torus (ring radius R, tube r) is at least |p - c| - R - r from a point p at distance
    |p - c| from its centre, so a tip penetrates it only if |p - c| < R + r + tip radius. A
    tip whose NEAREST_TORI-th nearest centre is no closer than that meets every torus it
    penetrates among them; any other tip (a dense tube) is evaluated against all. Each
    (tip, torus) depth is the same arithmetic as :meth:`Curve.penetration`'s."""
    n_steps, n_sim, _ = tips.shape
    pts = np.asarray(tips, dtype=float).reshape(-1, 3)
    k = min(NEAREST_TORI, curve.count)
    distance, nearest = _centre_tree(curve).query(pts, k=k)
    distance, nearest = distance.reshape(-1, k), nearest.reshape(-1, k)
    reach = float(curve.major_radius) + float(curve.minor_radius) + TIP_RADIUS
    dense = distance[:, -1] < reach * (1.0 + 1e-9) if k < curve.count else np.zeros(len(pts), bool)
    rel = pts[:, None, :] - curve.centres[nearest]
    depth = TIP_RADIUS - torus_sdf(rel, curve.tangents[nearest], curve.major_radius,
                                   curve.minor_radius)
    deepest = depth.max(axis=1)
    if dense.any():
        deepest[dense] = curve.penetration(pts[dense]).max(axis=1)
    return np.maximum(deepest.reshape(n_steps, n_sim).max(axis=0, initial=0.0), 0.0)


@functools.lru_cache(maxsize=8)
def _centre_tree(curve: Any) -> Any:
    """A k-d tree of the curve's primitive centres (a curve is immutable)."""
    from scipy.spatial import cKDTree  # a metric's import, paid once per process

    return cKDTree(curve.centres)


PATH_SAMPLES = 4000
"""Points at equal arc length on which :func:`path_distance` measures the distance to a path."""


def path_distance(curve: Any, tips: np.ndarray) -> np.ndarray:
    """Distance of each tip centre from the nearest of :data:`PATH_SAMPLES` points of the
    curve's path, shape (n_steps, n_sim) [m] for ``tips`` (n_steps, n_sim, 3) [m].

    The nearest sample comes from a k-d tree (``scipy.spatial.cKDTree``, exact nearest
    neighbour); the distance is then |tip - sample| as numpy computes it, so the result is
    the minimum over all samples without an (n_steps, PATH_SAMPLES) distance matrix."""
    path, tree = _path_tree(curve)
    pts = np.asarray(tips, dtype=float).reshape(-1, 3)
    _, nearest = tree.query(pts)
    return np.linalg.norm(pts - path[nearest], axis=-1).reshape(tips.shape[:-1])


@functools.lru_cache(maxsize=8)
def _path_tree(curve: Any) -> tuple[np.ndarray, Any]:
    """:func:`path_distance`'s samples (PATH_SAMPLES, 3) [m] of a curve and their k-d tree,
    made once per curve (a curve is immutable; a run's metrics use it at every chunk)."""
    from scipy.spatial import cKDTree  # a metric's import, paid once per process

    path = curve.point_at(np.linspace(0.0, curve.length, PATH_SAMPLES))
    return path, cKDTree(path)


def tube_escape(curve: Any, tips: np.ndarray) -> np.ndarray:
    """For a tube: the largest distance of the tip *centre* beyond the bore (the rings'
    inner circle), (n_sim,) [m]; <= 0 means the tip never left the tube (to leave between
    two rings its centre must cross that circle). How far the tip's surface sinks into the
    wall is :func:`penetration`'s. ``nan`` for other curves."""
    if curve is None or curve.primitive != "torus":
        return np.full(tips.shape[1], np.nan)
    bore = curve.major_radius - curve.minor_radius
    return path_distance(curve, tips).max(axis=0) - bore


def saturated_fraction(tau_cmd: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Fraction of steps in which any joint's command reaches its torque limit, (n_sim,)."""
    return (np.abs(tau_cmd) >= limit * (1.0 - 1e-9)).any(axis=-1).mean(axis=0)


def rms_torque_step(tau: np.ndarray) -> np.ndarray:
    """RMS over steps and joints of the applied torque's step-to-step change
    tau(i+1) - tau(i), (n_sim,) [N m]: a servo that chatters changes its torque by a
    large part of its range every step."""
    if tau.shape[0] < 2:
        return np.zeros(tau.shape[1])
    return np.sqrt(np.mean(np.diff(tau, axis=0) ** 2, axis=(0, 2)))


LIMIT_CYCLE_SWING = 0.2
"""A torque swinging about its local mean by more than this fraction of the joint's
limit (RMS over a window) is in a limit cycle."""
LIMIT_CYCLE_WINDOW = 0.2
"""[s] The window over which the swing is measured."""
LIMIT_CYCLE_SMOOTH = 0.02
"""[s] The local mean: a moving average this long (a hand's forces change slower)."""


def limit_cycle_time(tau: np.ndarray, limit: np.ndarray, timestep: float) -> np.ndarray:
    """When a sustained limit cycle starts, per simulation, (n_sim,) [s] (nan: none).

    The swing of a joint's torque is its departure from a moving average of
    :data:`LIMIT_CYCLE_SMOOTH`; a limit cycle is a window of :data:`LIMIT_CYCLE_WINDOW`
    over which the swing's RMS exceeds :data:`LIMIT_CYCLE_SWING` of the joint's limit. A
    chattering servo (bang-bang between the limits, an oscillation of a few steps per
    period) swings by a large part of its range; the dither of quantised encoders and a
    coupling following a hand do not. Divergence is the watchdog's; this catches what
    stays bounded.
    """
    n_steps, n_sim = tau.shape[:2]
    out = np.full(n_sim, np.nan)
    w = max(int(round(LIMIT_CYCLE_WINDOW / timestep)), 1)
    k = max(int(round(LIMIT_CYCLE_SMOOTH / timestep)), 1)
    if n_steps <= w + k:
        return out

    def moving_mean(x: np.ndarray, n: int) -> np.ndarray:
        c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
        return (c[n:] - c[:-n]) / n

    swing = (tau[k - 1 :] - moving_mean(tau, k)) / limit  # (n_steps - k + 1, n_sim, 3)
    power = moving_mean(swing**2, w).max(axis=-1)  # worst joint, (.., n_sim)
    for sim in range(n_sim):
        hit = np.flatnonzero(power[:, sim] > LIMIT_CYCLE_SWING**2)
        if hit.size:
            out[sim] = (hit[0] + k - 1) * timestep
    return out


def path_deviation(curve: Any, tips: np.ndarray) -> np.ndarray:
    """Largest distance of the tip centre from the curve's path (its centre line),
    (n_sim,) [m]."""
    return path_distance(curve, tips).max(axis=0)


def tube_slack(curve: Any, tip_radius: float) -> float:
    """How far [m] a tip's centre may leave a tube's path before it touches a ring: the
    clearance at a ring, widened midway between two rings a spacing s apart, where the
    tip (radius R) clears the ring tubes (radius r, ring radius R_m) up to
    R_m - sqrt((R + r)^2 - (s / 2)^2)."""
    spacing = curve.length / max(curve.count - 1, 1)
    reach = (tip_radius + curve.minor_radius) ** 2 - (0.5 * spacing) ** 2
    return float(curve.major_radius - np.sqrt(max(reach, 0.0)))


def case_metrics(result: Any) -> dict[str, np.ndarray]:
    """All metrics of one :class:`telehaptic_mj.engine.trace.RunResult`, each with a leading axis
    of simulations (those the loop accumulated as it went, for a bounded-memory run)."""
    if getattr(result, "metrics", None) is not None:
        out = dict(result.metrics)
        out["realtime_factor"] = np.full(result.trace.tip_slave.shape[1], result.realtime_factor)
        return out
    tr = result.trace
    scene = result.scene
    curve = result.config.curve
    tip_err = tip_error(tr.tip_master, tr.tip_slave)
    limit = scene.slave.params.torque_limit_array
    out: dict[str, np.ndarray] = {
        "relative_tracking_error": relative_tracking_error(tr.theta_ref, tr.theta_slave),
        "rms_joint_error_rad": rms_joint_error(tr.theta_ref, tr.theta_slave),
        "rms_tip_error_mm": 1e3 * np.sqrt(np.mean(tip_err**2, axis=0)),
        "max_tip_error_mm": 1e3 * tip_err.max(axis=0),
        "contact_fraction": touching(tr.tau_env_master).mean(axis=0),
        "slave_contact_fraction": touching(tr.tau_env_slave).mean(axis=0),
        "max_torque_ratio": (np.abs(tr.tau_slave) / limit).max(axis=(0, 2)),
        "saturated_fraction": saturated_fraction(tr.tau_slave_cmd, limit),
        "rms_torque_step_n_m": rms_torque_step(tr.tau_slave),
        "limit_cycle_s": limit_cycle_time(tr.tau_slave, limit, scene.model.opt.timestep),
        "max_penetration_mm": 1e3
        * np.maximum(penetration(curve, tr.tip_master), penetration(curve, tr.tip_slave)),
        "max_tube_escape_mm": 1e3 * tube_escape(curve, tr.tip_slave),
        "max_path_deviation_mm": 1e3 * (
            path_deviation(curve, tr.tip_slave) if curve is not None and curve.primitive == "torus"
            else np.full(tr.tip_slave.shape[1], np.nan)
        ),
        "realtime_factor": np.full(tr.tip_slave.shape[1], result.realtime_factor),
    }
    if tr.rls_coefficients is not None:
        out["rls_coefficients"] = tr.rls_coefficients[tr.steps_done - 1]
    return out


def summarize(metrics: dict[str, np.ndarray]) -> dict[str, Any]:
    """Means over simulations, as plain Python values (JSON-ready)."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        v = np.asarray(value, dtype=float)
        if key == "rls_coefficients":
            out[key] = {
                "order": ["a1", "a2", "b1", "b2"],
                "per_joint": v.mean(axis=0).tolist(),
            }
            continue
        if key == "limit_cycle_s":  # the earliest over simulations; None if none has one
            m = np.nanmin(v, axis=0) if np.isfinite(v).any() else v[0]
        elif key.startswith("max_") or key == "saturated_fraction":
            m = np.nanmax(v, axis=0) if np.isfinite(v).any() else v[0]
        else:
            m = np.nanmean(v, axis=0) if np.isfinite(v).any() else v[0]
        out[key] = m.tolist() if np.ndim(m) else (None if not np.isfinite(m) else float(m))
    return out


def reduction(before: float, after: float) -> float:
    """Relative reduction 1 - after/before [1]."""
    return 1.0 - after / before if before > 0 else float("nan")


class StreamingMetrics:
    """The metrics of :func:`case_metrics`, accumulated over a run's trace in consecutive
    chunks (each a :class:`telehaptic_mj.engine.trace.Trace` of (k, n_sim, ...) rows), so a long
    run need not hold its whole trace.

    Maxima, counts and fractions equal :func:`case_metrics`'s exactly; the RMS values are
    sums of squares carried from chunk to chunk, equal to the whole-trace ones to rounding
    (a relative 1e-12 over a million steps; ``tests/test_streaming_metrics.py``); the limit
    cycle's start is found in windows that overlap the chunk boundaries.
    """

    def __init__(self, curve: Any, limit: np.ndarray, timestep: float, n_sim: int) -> None:
        self.curve = curve
        self.limit = np.asarray(limit, dtype=float)
        self.h = timestep
        self.n = 0
        z3, z1 = np.zeros((n_sim, 3)), np.zeros(n_sim)
        self.sq_err, self.sq_ref = z3.copy(), z3.copy()
        self.sq_tip, self.max_tip = z1.copy(), z1.copy()
        self.touch_m, self.touch_s, self.saturated = z1.copy(), z1.copy(), z1.copy()
        self.max_ratio = z1.copy()
        self.sq_step, self.prev_tau = z1.copy(), None
        self.depth = z1.copy()
        self.escape = np.full(n_sim, -np.inf)
        self.deviation = z1.copy()
        self.cycle = np.full(n_sim, np.nan)
        self.w = max(int(round(LIMIT_CYCLE_WINDOW / timestep)), 1)
        self.k = max(int(round(LIMIT_CYCLE_SMOOTH / timestep)), 1)
        self.tail = np.zeros((0, n_sim, 3))
        self.rls_last: np.ndarray | None = None
        self.tube = curve is not None and curve.primitive == "torus"

    def update(self, tr: Any) -> None:
        """Add the rows of one chunk (the next ones in time)."""
        k_rows = tr.tip_slave.shape[0]
        if k_rows == 0:
            return
        self.sq_err += ((tr.theta_ref - tr.theta_slave) ** 2).sum(axis=0)
        self.sq_ref += (tr.theta_ref**2).sum(axis=0)
        err = tip_error(tr.tip_master, tr.tip_slave)
        self.sq_tip += (err**2).sum(axis=0)
        self.max_tip = np.maximum(self.max_tip, err.max(axis=0))
        self.touch_m += touching(tr.tau_env_master).sum(axis=0)
        self.touch_s += touching(tr.tau_env_slave).sum(axis=0)
        self.max_ratio = np.maximum(self.max_ratio,
                                    (np.abs(tr.tau_slave) / self.limit).max(axis=(0, 2)))
        self.saturated += (np.abs(tr.tau_slave_cmd) >= self.limit * (1.0 - 1e-9)).any(
            axis=-1).sum(axis=0)
        tau = np.asarray(tr.tau_slave)
        steps = np.diff(tau if self.prev_tau is None else np.concatenate([self.prev_tau, tau]),
                        axis=0)
        self.sq_step += (steps**2).sum(axis=(0, 2))
        self.prev_tau = tau[-1:].copy()
        self._limit_cycle(tau)
        if self.curve is not None:
            self.depth = np.maximum(self.depth, np.maximum(penetration(self.curve, tr.tip_master),
                                                           penetration(self.curve, tr.tip_slave)))
        if self.tube:
            self.escape = np.maximum(self.escape, tube_escape(self.curve, tr.tip_slave))
            self.deviation = np.maximum(self.deviation, path_deviation(self.curve, tr.tip_slave))
        if tr.rls_coefficients is not None:
            self.rls_last = np.array(tr.rls_coefficients[-1])
        self.n += k_rows

    def _limit_cycle(self, tau: np.ndarray) -> None:
        """:func:`limit_cycle_time` over the rows so far, in windows reaching back into the
        previous chunks by ``w + k - 2`` rows."""
        x = np.concatenate([self.tail, tau])
        g0 = self.n - self.tail.shape[0]  # the global row of x[0]
        keep = self.w + self.k - 2
        self.tail = x[max(x.shape[0] - keep, 0):].copy() if keep > 0 else x[:0].copy()
        if x.shape[0] < self.w + self.k or np.isfinite(self.cycle).all():
            return
        hits = limit_cycle_time(x, self.limit, self.h)
        for sim in np.flatnonzero(np.isnan(self.cycle) & np.isfinite(hits)):
            # The row index, so the time is computed as the whole-trace function does.
            self.cycle[sim] = (round(hits[sim] / self.h) + g0) * self.h

    def metrics(self, realtime_factor: float) -> dict[str, np.ndarray]:
        """The dict :func:`case_metrics` returns, for the rows added so far."""
        n = max(self.n, 1)
        n_sim = self.max_tip.shape[0]
        nan = np.full(n_sim, np.nan)
        out: dict[str, np.ndarray] = {
            "relative_tracking_error": np.sqrt(self.sq_err / n)
            / np.maximum(np.sqrt(self.sq_ref / n), 1e-12),
            "rms_joint_error_rad": np.sqrt(self.sq_err / n),
            "rms_tip_error_mm": 1e3 * np.sqrt(self.sq_tip / n),
            "max_tip_error_mm": 1e3 * self.max_tip,
            "contact_fraction": self.touch_m / n,
            "slave_contact_fraction": self.touch_s / n,
            "max_torque_ratio": self.max_ratio,
            "saturated_fraction": self.saturated / n,
            "rms_torque_step_n_m": np.sqrt(self.sq_step / max(3 * (self.n - 1), 1))
            if self.n >= 2 else np.zeros(n_sim),
            "limit_cycle_s": self.cycle.copy(),
            "max_penetration_mm": 1e3 * self.depth,
            "max_tube_escape_mm": 1e3 * self.escape if self.tube else nan,
            "max_path_deviation_mm": 1e3 * self.deviation if self.tube else nan,
            "realtime_factor": np.full(n_sim, realtime_factor),
        }
        if self.rls_last is not None:
            out["rls_coefficients"] = self.rls_last
        return out
