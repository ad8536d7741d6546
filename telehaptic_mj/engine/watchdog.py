"""The watchdog: stops a run that goes unstable, naming the step and the quantity.

* :class:`Watchdog` — judges each simulation's state (finite, joint speed, penetration);
* :func:`watch_kernel` — the compiled loop's cheap pre-check, a superset of the watchdog's
  failures, so the watchdog judges only the steps it flags; its record :class:`Watch`, the
  curve's shape for it :class:`CurveGeometry` (:func:`watch_geometry`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import NESTED, ROW, SHARED
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.errors import SimulationUnstable
from telehaptic_mj.world.curves import torus_distance
from telehaptic_mj.world.scene import last_mujoco_warning

WATCH_EVERY = 10
"""Steps between the watchdog's checks (10 ms: far shorter than a divergence takes to
leave the workspace)."""
MAX_JOINT_SPEED = 50.0
"""[rad/s] A PHANToM joint at 50 rad/s moves its tip at ~10 m/s: only a diverging
integration gets there."""
MAX_PENETRATION = 0.010
"""[m] A tip 10 mm inside a surface (5x the 2 mm design bound) has tunnelled through it."""


class CurveGeometry(NamedTuple):
    """The curve's shape for :func:`watch_kernel`'s penetration check, SI units."""

    kind: int
    """0 no curve, 1 spheres, 2 tori (:func:`telehaptic_mj.world.curves.torus_sdf`)."""
    centres: np.ndarray
    """(k, 3) [m]."""
    tangents: np.ndarray
    """The tori's axes (k, 3), or (0, 3)."""
    radius: float
    major: float
    minor: float
    tip_radius: float

    axes = {"kind": SHARED, "centres": SHARED, "tangents": SHARED, "radius": SHARED,
            "major": SHARED, "minor": SHARED, "tip_radius": SHARED}


@njit(cache=True)
def watch_kernel(qvel: np.ndarray, site_xpos: np.ndarray, tips: np.ndarray,
                  skip: np.ndarray, geometry: CurveGeometry) -> bool:
    """Whether any simulation not in ``skip`` may fail :meth:`Watchdog.check_rows`: a
    non-finite state, a joint speed or a tip penetration within a hair (1e-9 relative, 1 nm)
    of its bound. A superset: the watchdog then judges those steps exactly.

    ``geometry``: the curve's spheres of ``radius`` or tori (:class:`CurveGeometry`; a
    torus's distance is :func:`telehaptic_mj.world.curves.torus_distance`).
    """
    kind, centres, tangents, radius, major, minor, tip_r = geometry
    for a in range(qvel.shape[0]):
        if skip[a]:
            continue
        for k in range(qvel.shape[1]):
            v = qvel[a, k]
            if not math.isfinite(v) or abs(v) > MAX_JOINT_SPEED * (1.0 - 1e-9):
                return True
        for d in range(tips.shape[0]):
            x0, x1, x2 = (site_xpos[a, tips[d], 0], site_xpos[a, tips[d], 1],
                          site_xpos[a, tips[d], 2])
            if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
                return True
            for c in range(centres.shape[0]):
                r0, r1, r2 = x0 - centres[c, 0], x1 - centres[c, 1], x2 - centres[c, 2]
                if kind == 1:
                    depth = radius + tip_r - math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
                else:
                    depth = tip_r - torus_distance(r0, r1, r2, tangents[c, 0], tangents[c, 1],
                                                   tangents[c, 2], major, minor)
                if depth > MAX_PENETRATION - 1e-9:
                    return True
    return False



def watch_geometry(curve: object | None) -> CurveGeometry:
    """:func:`watch_kernel`'s ``geometry`` for ``curve`` (None: no curve)."""
    z = np.zeros((0, 3))
    if curve is None:
        return CurveGeometry(0, z, z, 0.0, 0.0, 0.0, 0.0)
    kind = 1 if curve.primitive == "sphere" else 2
    tangents = np.ascontiguousarray(curve.tangents, dtype=float) if kind == 2 else z
    return CurveGeometry(kind, np.ascontiguousarray(curve.centres, dtype=float), tangents,
                         float(curve.radius or 0.0), float(curve.major_radius or 0.0),
                         float(curve.minor_radius or 0.0), float(TIP_RADIUS))


class Watch(NamedTuple):
    """The compiled loop's watch on its simulations (:func:`watch_kernel`)."""

    every: int
    """Steps between checks (:data:`WATCH_EVERY`)."""
    skip: np.ndarray
    """The simulations that have stopped (n_sim,) bool."""
    geometry: CurveGeometry

    axes = {"every": SHARED, "skip": ROW, "geometry": NESTED}



def _mujoco_says() -> str:
    """MuJoCo's last warning, quoted for an instability message (or nothing)."""
    msg = last_mujoco_warning()
    return f" (MuJoCo: {msg.strip()})" if msg else ""


class Watchdog:
    """Stops a run that goes unstable, naming the step and the quantity."""

    def __init__(self, curve: object | None) -> None:
        self.curve = curve

    def check(self, step: int, qvel: np.ndarray, tips: np.ndarray) -> SimulationUnstable | None:
        """``qvel`` (n_sim, nv) [rad/s], ``tips`` (n_sim, 2, 3) [m] at ``step``: the first
        simulation's failure (:meth:`check_rows`), or None."""
        failed = self.check_rows(step, qvel, tips)
        return failed[0][1] if failed else None

    def check_rows(
        self, step: int, qvel: np.ndarray, tips: np.ndarray, skip: np.ndarray | None = None
    ) -> list[tuple[int, SimulationUnstable]]:
        """(simulation, failure) of every simulation that is unstable at ``step``, in order,
        each judged on its own state (a non-finite state, then the joint speed, then the
        penetration); ``skip`` (n_sim,) bool: simulations not to judge (already failed)."""
        finite = np.isfinite(qvel).all(axis=1) & np.isfinite(tips).all(axis=(1, 2))
        speed = np.abs(qvel).max(axis=1)
        if self.curve is not None:
            n = tips.shape[0]
            with np.errstate(invalid="ignore"):
                depth = self.curve.penetration(tips.reshape(-1, 3)).reshape(n, -1).max(axis=1)
        else:
            depth = np.zeros(len(speed))
        bad = ~finite | (speed > MAX_JOINT_SPEED) | (depth > MAX_PENETRATION)
        if skip is not None:
            bad &= ~skip
        out = []
        for a in np.flatnonzero(bad):
            if not finite[a]:
                out.append((int(a), SimulationUnstable(
                    step, "state", "is not finite (NaN or inf)" + _mujoco_says())))
            elif speed[a] > MAX_JOINT_SPEED:
                out.append((int(a), SimulationUnstable(
                    step, "joint speed",
                    f"{float(speed[a]):.3g} rad/s exceeds {MAX_JOINT_SPEED:g} rad/s"
                    + _mujoco_says())))
            else:
                out.append((int(a), SimulationUnstable(
                    step, "contact penetration",
                    f"{1e3 * float(depth[a]):.3g} mm exceeds {1e3 * MAX_PENETRATION:g} mm")))
        return out


