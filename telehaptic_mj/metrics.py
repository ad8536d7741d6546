"""Metrics of a run, from its :class:`telehaptic_mj.loop.Trace` (batch-first).

Every function takes arrays of shape (n_steps, n_sim, ...) and returns one value per
simulation (leading axis n_sim); :func:`summarize` averages over simulations for the
tables.

The thesis's relative tracking error (5.5) is pointwise (theta_m - theta_s)/theta_m and
blows up where theta_m crosses zero (NOTES.md); it is aggregated here as
RMS(theta_ref - theta_slave) / RMS(theta_ref) per joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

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


def tube_escape(curve: Any, tips: np.ndarray) -> np.ndarray:
    """For a tube: the largest distance of the tip *centre* beyond the bore (the rings'
    inner circle), (n_sim,) [m]; <= 0 means the tip never left the tube (to leave between
    two rings its centre must cross that circle). How far the tip's surface sinks into the
    wall is :func:`penetration`'s. ``nan`` for other curves."""
    if curve is None or curve.primitive != "torus":
        return np.full(tips.shape[1], np.nan)
    bore = curve.major_radius - curve.minor_radius
    s = np.linspace(0.0, curve.length, 4000)
    path = curve.point_at(s)
    out = np.empty(tips.shape[1])
    for sim in range(tips.shape[1]):
        pts = tips[:, sim]
        worst = -np.inf
        for start in range(0, len(pts), 1000):
            chunk = pts[start : start + 1000]
            d = np.linalg.norm(chunk[:, None, :] - path[None, :, :], axis=-1).min(axis=1)
            worst = max(worst, float(d.max()))
        out[sim] = worst - bore
    return out


def case_metrics(result: Any) -> dict[str, np.ndarray]:
    """All metrics of one :class:`telehaptic_mj.loop.RunResult`, each with a leading axis
    of simulations."""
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
        "max_penetration_mm": 1e3
        * np.maximum(penetration(curve, tr.tip_master), penetration(curve, tr.tip_slave)),
        "max_tube_escape_mm": 1e3 * tube_escape(curve, tr.tip_slave),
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
        if key.startswith("max_"):
            m = np.nanmax(v, axis=0) if np.isfinite(v).any() else v[0]
        else:
            m = np.nanmean(v, axis=0) if np.isfinite(v).any() else v[0]
        out[key] = m.tolist() if np.ndim(m) else (None if not np.isfinite(m) else float(m))
    return out


def reduction(before: float, after: float) -> float:
    """Relative reduction 1 - after/before [1]."""
    return 1.0 - after / before if before > 0 else float("nan")
