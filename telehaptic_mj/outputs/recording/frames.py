"""What a recording shows, computed without Rerun: its colours and scales, the 3D frames at
display rate from the logged ``qpos``, the scene's bounds and the eye that frames them."""

from __future__ import annotations

import mujoco
import numpy as np

APPLICATION_ID = "telehaptic-mj"
DISPLAY_RATE = 60.0
"""3D frames per simulated second [Hz]."""
FORCE_ARROW_SCALE = 0.05
"""Length of a contact-force arrow per newton [m/N] (50 mm per N: the trainee's ~0.3 N
press is a 15 mm arrow, about two of the curve's 8 mm bumps, seen at the scene's scale).
The entity's name states it (``contact_force_50mm_per_N``)."""
FORCE_ENTITY = f"contact_force_{round(1e3 * FORCE_ARROW_SCALE)}mm_per_N"
"""The scene's arrow entity, named with its scale."""

ROLE_RGB = {"master": (70, 130, 220), "slave": (240, 140, 40)}
"""Each device's colour in the 3D scene and its plots: master blue, slave orange."""
CURVE_RGB = (40, 165, 75)
"""The curve's colour in the 3D scene (green: apart from both devices' colours; the
geoms' own alpha is kept, so a tube of tori stays see-through)."""
JOINT_RGB = ((228, 26, 28), (55, 126, 184), (77, 175, 74))
XYZ_RGB = ((228, 26, 28), (77, 175, 74), (55, 126, 184))
SENSED_RGB = (150, 70, 0)
"""The slave's sensed angles: a darker shade of its true angles' orange."""
REFERENCE_WIDTH = 5.0
"""[UI points] The reference is drawn as a wide light band, so the slave's line, which lies
within micro- to milliradians of it, shows on top of it instead of hiding it."""
REFERENCE_BAND_RGB = (175, 175, 175)
_CASE_RGB = {
    "1": (120, 120, 120),
    "2": (228, 26, 28),
    "3": (55, 126, 184),
    "4": (77, 175, 74),
    "3ff": (152, 78, 163),
}
_OTHER_CASE_RGB = ((255, 127, 0), (166, 86, 40), (247, 129, 191))


def case_rgb(key: str, index: int) -> tuple[int, int, int]:
    return _CASE_RGB.get(key, _OTHER_CASE_RGB[index % len(_OTHER_CASE_RGB)])


def case_prefix(case_key: str) -> str:
    """Entity prefix of a case: ``"3"`` -> ``"/case3"``."""
    return f"/case{case_key}"




def display_frames(n_steps: int, timestep: float, rate: float = DISPLAY_RATE) -> np.ndarray:
    """Step indices of the 3D frames: the steps nearest to multiples of 1/``rate`` [s],
    shape (n_frames,), increasing, within [0, n_steps)."""
    if n_steps <= 0:
        return np.zeros(0, dtype=int)
    times = np.arange(0.0, n_steps * timestep, 1.0 / rate)
    return np.unique(np.minimum(np.rint(times / timestep).astype(int), n_steps - 1))


def body_poses(model: mujoco.MjModel, qpos: np.ndarray, bodies: np.ndarray) -> np.ndarray:
    """World poses of ``bodies`` (k,) at each row of ``qpos`` (n, nq), by ``mj_kinematics``.

    Returns (n, k, 7): position [m] then the quaternion in Rerun's (x, y, z, w) order
    (MuJoCo's is (w, x, y, z)).
    """
    data = mujoco.MjData(model)
    out = np.empty((len(qpos), len(bodies), 7))
    for f, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[f, :, :3] = data.xpos[bodies]
        out[f, :, 3:6] = data.xquat[bodies, 1:4]
        out[f, :, 6] = data.xquat[bodies, 0]
    return out


def scene_bounds(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    geoms: np.ndarray,
    static_geoms: np.ndarray,
    points: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box [m] around what a 3D view shows: ``geoms`` (k,) at every row of
    ``qpos`` (n, nq), the fixed ``static_geoms`` (the curve) and ``points`` (m, 3) (the tips'
    paths). A capsule counts as its segment padded by its radius (the links are long and
    thin: their bounding spheres would double the box), any other geom as its bounding
    sphere (``geom_rbound``). Returns (lo, hi), (3,) each."""
    data = mujoco.MjData(model)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    moving = np.asarray(geoms, dtype=int)
    fixed = np.asarray(static_geoms, dtype=int)
    rows = qpos if moving.size else qpos[:1]
    for k, q in enumerate(rows):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        ids = moving if k or not fixed.size else np.concatenate([moving, fixed])
        if not ids.size:
            continue
        half = np.repeat(model.geom_rbound[ids][:, None], 3, axis=1)
        capsule = model.geom_type[ids] == mujoco.mjtGeom.mjGEOM_CAPSULE
        if capsule.any():
            c = ids[capsule]
            axis = data.geom_xmat[c].reshape(-1, 3, 3)[:, :, 2]  # world z of each geom
            half[capsule] = np.abs(axis) * model.geom_size[c, 1:2] + model.geom_size[c, 0:1]
        lo = np.minimum(lo, (data.geom_xpos[ids] - half).min(axis=0))
        hi = np.maximum(hi, (data.geom_xpos[ids] + half).max(axis=0))
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.size:
        lo = np.minimum(lo, pts.min(axis=0))
        hi = np.maximum(hi, pts.max(axis=0))
    if not np.isfinite(lo).all():
        lo, hi = np.full(3, -0.1), np.full(3, 0.1)
    return lo, hi


EYE_DIRECTION = np.array([0.45, 0.35, 1.0]) / np.linalg.norm([0.45, 0.35, 1.0])
"""From the look-at point toward the eye (world frame, y up): in front (+z, where the
user of the devices stands), a little to the right and above, so the links do not hide the
curve behind them."""
EYE_HALF_ANGLE = np.radians(20.0)
"""[rad] Half the narrower field of view the eye is placed for. The viewer's 3D views open
with a vertical field of view of about 55 degrees; a half-width pane in a landscape window
is narrower than it is tall, so the box is fitted into the smaller, horizontal angle."""


def eye_for_bounds(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eye position, look-at point) [m], (3,) each, that show the whole box ``lo``..``hi``:
    the eye looks at the box's centre along :data:`EYE_DIRECTION` from a distance at which
    the box's bounding sphere fits in a cone of half-angle :data:`EYE_HALF_ANGLE`."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    distance = radius / np.sin(EYE_HALF_ANGLE)
    return centre + distance * EYE_DIRECTION, centre


