"""A curve's primitives as MJCF geoms (:func:`add_curve_geoms`).

A torus is a ring of capsules whose axes are the chords of a regular polygon
(:data:`telehaptic_mj.world.curves.TORUS_SEGMENTS` sides). ``scripts/measure_torus.py``
compares it with MuJoCo's SDF torus plugin (accuracy and cost, ``assets/curves/README.md``):
the SDF torus reports less than half the true depth at each of its many contact points and
costs an order of magnitude more per step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from telehaptic_mj.world.curves import TORUS_SEGMENTS, Curve, quat_to_mat, torus_ring

# Contact classes: the device tips have contype 2, conaffinity 0, priority 1 and carry the
# contact solref/solimp, so a curve geom only has to accept them (conaffinity 2) and never
# start a contact itself (contype 0: curve geoms do not collide with each other).
CURVE_CONTACT = {"contype": "0", "conaffinity": "2", "condim": "1", "group": "1"}
SPHERE_RGBA = "0.30 0.55 0.85 1"
TORUS_RGBA = "0.25 0.70 0.60 0.55"


def _fmt(values: npt.ArrayLike) -> str:
    return " ".join(f"{v:.9g}" for v in np.asarray(values, dtype=float).ravel())


def torus_capsules(curve: Curve, segments: int = TORUS_SEGMENTS) -> tuple[np.ndarray, float]:
    """Every capsule of every torus: (ends (count, segments, 2, 3) [m], capsule radius [m])."""
    ends, cap_radius = torus_ring(curve.major_radius, curve.minor_radius, segments)
    rot = quat_to_mat(curve.quaternions())  # (count, 3, 3), local -> world
    world = np.einsum("cij,skj->cski", rot, ends) + curve.centres[:, None, None, :]
    return world, cap_radius


def curve_geom_count(curve: Curve, segments: int = TORUS_SEGMENTS) -> int:
    """How many geoms :func:`add_curve_geoms` adds for ``curve``: one per sphere, ``segments``
    capsules per torus."""
    return curve.count if curve.primitive == "sphere" else curve.count * segments


def add_curve_geoms(
    parent: Any, curve: Curve, name_prefix: str = "curve", segments: int = TORUS_SEGMENTS
) -> int:
    """Add the curve's primitives to a ``dm_control.mjcf`` worldbody (or body) element.

    Spheres become geoms ``{prefix}_sphere_{i:02d}``; each torus becomes ``segments``
    capsules ``{prefix}_torus_{i:02d}_seg_{j:02d}`` (:func:`torus_ring`), all placed
    directly in ``parent`` with coordinates in its frame (the world frame for the
    worldbody). Flat on purpose: MuJoCo's broad phase costs far less for many geoms in one
    body than spread over many static bodies (``scripts/measure_torus.py``). Every geom only
    accepts contacts from the device tips (:data:`CURVE_CONTACT`) and carries no solref:
    the tips do. Returns the number of geoms added.
    """
    width = max(2, len(str(curve.count - 1)))
    if curve.primitive == "sphere":
        for i, c in enumerate(curve.centres):
            parent.add(
                "geom",
                name=f"{name_prefix}_sphere_{i:0{width}d}",
                type="sphere",
                size=_fmt([curve.radius]),
                pos=_fmt(c),
                rgba=SPHERE_RGBA,
                **CURVE_CONTACT,
            )
        return curve_geom_count(curve)
    ends, cap_radius = torus_capsules(curve, segments)
    seg_width = max(2, len(str(segments - 1)))
    for i in range(curve.count):
        for j in range(segments):
            parent.add(
                "geom",
                name=f"{name_prefix}_torus_{i:0{width}d}_seg_{j:0{seg_width}d}",
                type="capsule",
                size=_fmt([cap_radius]),
                fromto=_fmt(ends[i, j]),
                rgba=TORUS_RGBA,
                **CURVE_CONTACT,
            )
    return curve_geom_count(curve, segments)
