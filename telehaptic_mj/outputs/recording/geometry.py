"""The devices' and the curve's geoms as Rerun archetypes (capsules, ellipsoids, boxes,
meshes), posed per body."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(quat_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def with_alpha(rgb: tuple[int, int, int], alpha: float = 1.0) -> tuple[int, int, int, int]:
    return (*rgb, int(round(255 * alpha)))


def geom_archetype(
    model: mujoco.MjModel, geoms: np.ndarray, colors: np.ndarray
) -> rr.AsComponents | None:
    """One archetype for geoms of one type (in their body's frame), or None for a type
    drawn nowhere (planes, meshes, height fields)."""
    kind = int(model.geom_type[geoms[0]])
    size = model.geom_size[geoms]
    pos = model.geom_pos[geoms]
    quat = model.geom_quat[geoms]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # MuJoCo: centred on pos, axis local z, half-length size[1]. Rerun: from the local
        # origin to (0, 0, length) along z; so start the capsule half a length back.
        rot = np.empty((len(geoms), 9))
        for k, q in enumerate(quat):
            mujoco.mju_quat2Mat(rot[k], q)
        axis = rot.reshape(-1, 3, 3)[:, :, 2]
        return rr.Capsules3D(
            lengths=2.0 * size[:, 1],
            radii=size[:, 0],
            translations=pos - axis * size[:, 1:2],
            quaternions=_xyzw(quat),
            colors=colors,
        )
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(
            half_sizes=np.repeat(size[:, :1], 3, axis=1),
            centers=pos,
            colors=colors,
            fill_mode=rr.components.FillMode.Solid,
        )
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(
            half_sizes=size,
            centers=pos,
            quaternions=_xyzw(quat),
            colors=colors,
            fill_mode=rr.components.FillMode.Solid,
        )
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(
            lengths=2.0 * size[:, 1],
            radii=size[:, 0],
            centers=pos,
            quaternions=_xyzw(quat),
            colors=colors,
        )
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(
            half_sizes=size,
            centers=pos,
            quaternions=_xyzw(quat),
            colors=colors,
            fill_mode=rr.components.FillMode.Solid,
        )
    return None


@dataclass(frozen=True)
class Body:
    entity: str
    """Entity path under the case's scene, e.g. ``"master/forearm_link"``."""
    body_id: int
    geoms: tuple[tuple[str, int], ...]
    """(entity leaf, geom id) of the geoms attached to the body."""


def device_bodies(model: mujoco.MjModel, role: str) -> list[Body]:
    """The bodies of one device that carry geoms, with their geoms."""
    out = []
    for b in range(1, model.nbody):
        name = model.body(b).name
        if not name.startswith(f"{role}/"):
            continue
        geoms = np.flatnonzero(model.geom_bodyid == b)
        if geoms.size == 0:
            continue
        leaves = []
        for g in geoms:
            gname = model.geom(int(g)).name
            leaves.append((gname.rsplit("/", 1)[-1] if gname else f"geom{int(g)}", int(g)))
        out.append(Body(entity=name, body_id=b, geoms=tuple(leaves)))
    return out


