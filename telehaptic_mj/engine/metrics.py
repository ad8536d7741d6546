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
from collections.abc import Callable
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
    [m] (analytic geometry, :meth:`Curve.penetration`; 0 in free space), the largest over
    the steps by :func:`largest_over_steps` (a tip's depth in its deepest sphere or torus is
    1-Lipschitz in its position)."""
    if curve is None:
        return np.zeros(tips.shape[1])
    if curve.primitive == "torus":
        return _torus_penetration(curve, tips)
    return np.maximum(largest_over_steps(lambda p: curve.penetration(p).max(axis=1), tips), 0.0)


def _torus_penetration(curve: Any, tips: np.ndarray) -> np.ndarray:
    """:func:`penetration` for a tube, (n_sim,) [m]: the largest over the steps of
    :func:`_torus_depth` (by :func:`largest_over_steps`), floored at 0."""
    return np.maximum(largest_over_steps(lambda p: _torus_depth(curve, p), tips), 0.0)


def _torus_depth(curve: Any, pts: np.ndarray) -> np.ndarray:
    """How deep [m] a tip centred at each point (k, 3) [m] sits in the deepest torus it
    penetrates, (k,); -inf where it penetrates none.

    A torus (ring radius R, tube r) is at least |p - c| - R - r from a point p at distance
    |p - c| from its centre (the ring circle lies at R from c), so a tip penetrates it only
    if |p - c| < R + r + tip radius; only those pairs (with a relative margin for rounding)
    are evaluated. Each (tip, torus) depth TIP_RADIUS - :func:`torus_sdf` is the same
    arithmetic as :meth:`Curve.penetration`'s."""
    reach = float(curve.major_radius) + float(curve.minor_radius) + TIP_RADIUS
    point, torus = np.nonzero(_squared_distances(pts, curve.centres)
                              < (reach * (1.0 + 1e-9)) ** 2)
    out = np.full(len(pts), -np.inf)
    if point.size:
        depth = TIP_RADIUS - torus_sdf(pts[point] - curve.centres[torus], curve.tangents[torus],
                                       curve.major_radius, curve.minor_radius)
        np.maximum.at(out, point, depth)
    return out


LIPSCHITZ_STRIDE = 16
"""Steps between the points at which :func:`largest_over_steps` evaluates every tip."""


def largest_over_steps(f: Callable[[np.ndarray], np.ndarray], tips: np.ndarray) -> np.ndarray:
    """max over the steps of f(tip) per simulation, (n_sim,), for a 1-Lipschitz ``f`` of
    points (k, 3) [m] -> (k,) (a distance, a penetration depth) and ``tips``
    (n_steps, n_sim, 3) [m]; exactly the maximum of ``f`` over every tip.

    ``f`` is evaluated at every :data:`LIPSCHITZ_STRIDE`-th step; every other tip p_i is
    within |p_i - p_j| of the value at its nearest evaluated step j (f(p_i) <= f(p_j) +
    |p_i - p_j|), and only the tips whose bound reaches the largest value so far (with a
    relative margin of 1e-9 and 1 fm against rounding) are evaluated too. A tip's path is
    smooth at 1 kHz, so those are the few steps around each maximum."""
    n_steps, n_sim, _ = tips.shape
    if n_steps == 0:
        return np.full(n_sim, -np.inf)
    tips = np.asarray(tips, dtype=float)
    coarse = np.unique(np.r_[np.arange(0, n_steps, LIPSCHITZ_STRIDE), n_steps - 1])
    value = _in_blocks(f, tips[coarse].reshape(-1, 3)).reshape(len(coarse), n_sim)
    best = value.max(axis=0)
    step = np.arange(n_steps)
    j = np.searchsorted(coarse, step)  # the evaluated step at or after each step ...
    before = np.maximum(j - 1, 0)
    j = np.where(np.abs(coarse[before] - step) < np.abs(coarse[np.minimum(j, len(coarse) - 1)]
                                                       - step), before,
                 np.minimum(j, len(coarse) - 1))  # ... or before it, whichever is nearer
    bound = value[j] + np.linalg.norm(tips - tips[coarse[j]], axis=-1)  # (n_steps, n_sim)
    rows, sims = np.nonzero(bound * (1.0 + 1e-9) + 1e-15 >= best)
    keep = ~np.isin(rows, coarse)
    rows, sims = rows[keep], sims[keep]
    if rows.size:
        np.maximum.at(best, sims, _in_blocks(f, tips[rows, sims]))
    return best


EVALUATION_BLOCK = 256
"""Points per call of a metric's point function (:func:`_in_blocks`)."""


def _in_blocks(f: Callable[[np.ndarray], np.ndarray], pts: np.ndarray) -> np.ndarray:
    """f over points (k, 3) [m], :data:`EVALUATION_BLOCK` at a time, (k,): a point
    function's temporaries (a tip against every primitive, (k, count, 3)) stay the size of
    one block whatever the chunk, so a run's peak memory does not depend on how many of its
    steps the bounds leave to evaluate."""
    out = np.empty(len(pts))
    for a in range(0, len(pts), EVALUATION_BLOCK):
        out[a : a + EVALUATION_BLOCK] = f(pts[a : a + EVALUATION_BLOCK])
    return out


PATH_SAMPLES = 4000
"""Points at equal arc length on which :func:`path_distance` measures the distance to a path."""

PATH_BLOCK = 64
"""Consecutive path samples per bounding sphere in :func:`path_distance`'s search."""


def path_distance(curve: Any, pts: np.ndarray) -> np.ndarray:
    """Distance of each point (k, 3) [m] from the nearest of :data:`PATH_SAMPLES` points of
    the curve's path, (k,) [m].

    An exact nearest-neighbour search by bounding spheres: the samples, in blocks of
    :data:`PATH_BLOCK` consecutive ones, each lie within their block's sphere (centre c_b,
    radius rho_b), so no sample of block b is nearer a point p than |p - c_b| - rho_b. Each
    point is first compared with every sample of the block whose centre is nearest, which
    bounds its distance d from above; then only the blocks with |p - c_b| - rho_b <= d can
    hold a nearer sample, and only their samples are compared (squared distances). The
    distance is then |p - sample| as numpy computes it: the minimum over all samples,
    without a (k, PATH_SAMPLES) distance matrix."""
    blocks, centre, rho = _path_blocks(curve)
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    to_centre = np.sqrt(_squared_distances(pts, centre))  # (k, blocks)
    first = to_centre.argmin(axis=1)
    d2 = _block_distances(pts, blocks[first])  # (k, PATH_BLOCK)
    within = d2.argmin(axis=1)
    best = d2[np.arange(len(pts)), within]
    nearest = np.stack([first, within], axis=1)
    candidate = to_centre - rho <= np.sqrt(best)[:, None] * (1.0 + 1e-9)
    candidate[np.arange(len(pts)), first] = False
    for block in np.flatnonzero(candidate.any(axis=0)):
        rows = np.flatnonzero(candidate[:, block])
        d2 = _squared_distances(pts[rows], blocks[block])
        k = d2.argmin(axis=1)
        d2k = d2[np.arange(rows.size), k]
        closer = d2k < best[rows]
        best[rows[closer]] = d2k[closer]
        nearest[rows[closer], 0] = block
        nearest[rows[closer], 1] = k[closer]
    return np.linalg.norm(pts - blocks[nearest[:, 0], nearest[:, 1]], axis=-1)


def _squared_distances(pts: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Squared distances (k, m) [m^2] between points (k, 3) and centres (m, 3) [m], summed
    over the axes in order (x, then y, then z)."""
    d2 = np.subtract.outer(pts[:, 0], centres[:, 0]) ** 2
    for axis in (1, 2):
        d2 += np.subtract.outer(pts[:, axis], centres[:, axis]) ** 2
    return d2


def _block_distances(pts: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Squared distances (k, m) [m^2] from each point (k, 3) to its own samples (k, m, 3)
    [m], in :func:`_squared_distances`'s order of operations."""
    d2 = (pts[:, 0, None] - samples[:, :, 0]) ** 2
    for axis in (1, 2):
        d2 += (pts[:, axis, None] - samples[:, :, axis]) ** 2
    return d2


@functools.lru_cache(maxsize=8)
def _path_blocks(curve: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`path_distance`'s :data:`PATH_SAMPLES` samples of a curve's path in blocks of
    :data:`PATH_BLOCK`, (blocks, PATH_BLOCK, 3) [m] (the last block padded with its last
    sample), and the centres (blocks, 3) [m] and radii (blocks,) [m] of the spheres that
    hold each block, with a relative margin of 1e-9 against rounding. Made once per curve
    (a curve is immutable; a run's metrics use it at every chunk)."""
    path = curve.point_at(np.linspace(0.0, curve.length, PATH_SAMPLES))
    n_blocks = -(-len(path) // PATH_BLOCK)
    padded = np.concatenate([path, np.repeat(path[-1:], n_blocks * PATH_BLOCK - len(path), 0)])
    blocks = padded.reshape(n_blocks, PATH_BLOCK, 3)
    centre = blocks.mean(axis=1)
    rho = np.linalg.norm(blocks - centre[:, None, :], axis=-1).max(axis=1) * (1.0 + 1e-9)
    return blocks, centre, rho


def tube_escape(curve: Any, tips: np.ndarray) -> np.ndarray:
    """For a tube: the largest distance of the tip *centre* beyond the bore (the rings'
    inner circle), (n_sim,) [m]; <= 0 means the tip never left the tube (to leave between
    two rings its centre must cross that circle). How far the tip's surface sinks into the
    wall is :func:`penetration`'s. ``nan`` for other curves."""
    if curve is None or curve.primitive != "torus":
        return np.full(tips.shape[1], np.nan)
    return path_deviation(curve, tips) - bore_radius(curve)


def bore_radius(curve: Any) -> float:
    """A tube's bore [m]: the radius of its rings' inner circle, R - r."""
    return float(curve.major_radius - curve.minor_radius)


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
    return largest_over_steps(lambda p: path_distance(curve, p), tips)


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
            # One search for both: the escape is the deviation beyond the bore.
            deviation = path_deviation(self.curve, tr.tip_slave)
            self.deviation = np.maximum(self.deviation, deviation)
            self.escape = np.maximum(self.escape, deviation - bore_radius(self.curve))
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
