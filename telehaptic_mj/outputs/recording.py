"""Rerun recordings of runs: the 3D scene at display rate, the time series at 1 kHz.

* :func:`record_run`, :func:`record_cases` — one ``.rrd`` with every case beside the
  others (each under ``/case<K>``, on the timelines ``sim_time`` and ``step``), and a
  blueprint: a compare tab, then one tab per case;
* :func:`read_series`, :func:`check_recording` — reading one back;
* :func:`display_frames`, :func:`body_poses` — the 3D frames, from the logged ``qpos``.

The only module that imports Rerun (``rerun-sdk`` 0.41). docs/outputs.md ("The recording")
gives the entity layout. Files are written to a temporary file beside the target and renamed
over it: an interrupted write never leaves a truncated ``.rrd``.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.engine.metrics import tip_error, touching
from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.errors import InputError, OptionError
from telehaptic_mj.experiments.cases import CASES
from telehaptic_mj.experiments.experiment import CaseOutcome

APPLICATION_ID = "telehaptic-mj"
DISPLAY_RATE = 60.0
"""3D frames per simulated second [Hz]."""
FORCE_ARROW_SCALE = 0.01
"""Length of a contact-force arrow per newton [m/N] (10 mm per N)."""

ROLE_RGB = {"master": (70, 130, 220), "slave": (240, 140, 40)}
"""Each device's colour in the 3D scene and its plots: master blue, slave orange."""
CURVE_RGB = (40, 165, 75)
"""The curve's colour in the 3D scene (green: apart from both devices' colours; the
geoms' own alpha is kept, so a tube of tori stays see-through)."""
_JOINT_RGB = ((228, 26, 28), (55, 126, 184), (77, 175, 74))
_XYZ_RGB = ((228, 26, 28), (77, 175, 74), (55, 126, 184))
_SENSED_RGB = (150, 70, 0)
"""The slave's sensed angles: a darker shade of its true angles' orange."""
_REFERENCE_WIDTH = 5.0
"""[UI points] The reference is drawn as a wide light band, so the slave's line, which lies
within micro- to milliradians of it, shows on top of it instead of hiding it."""
_REFERENCE_BAND_RGB = (175, 175, 175)
_CASE_RGB = {
    "1": (120, 120, 120),
    "2": (228, 26, 28),
    "3": (55, 126, 184),
    "4": (77, 175, 74),
    "3ff": (152, 78, 163),
}
_OTHER_CASE_RGB = ((255, 127, 0), (166, 86, 40), (247, 129, 191))


def _case_rgb(key: str, index: int) -> tuple[int, int, int]:
    return _CASE_RGB.get(key, _OTHER_CASE_RGB[index % len(_OTHER_CASE_RGB)])


def case_prefix(case_key: str) -> str:
    """Entity prefix of a case: ``"3"`` -> ``"/case3"``."""
    return f"/case{case_key}"


# --- numbers derived from a trace (no Rerun) ------------------------------------------------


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


# --- geometry ------------------------------------------------------------------------------


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(quat_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def _rgba(rgb: tuple[int, int, int], alpha: float = 1.0) -> tuple[int, int, int, int]:
    return (*rgb, int(round(255 * alpha)))


def _geom_archetype(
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
class _Body:
    entity: str
    """Entity path under the case's scene, e.g. ``"master/forearm_link"``."""
    body_id: int
    geoms: tuple[tuple[str, int], ...]
    """(entity leaf, geom id) of the geoms attached to the body."""


def _device_bodies(model: mujoco.MjModel, role: str) -> list[_Body]:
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
        out.append(_Body(entity=name, body_id=b, geoms=tuple(leaves)))
    return out


# --- logging one case ------------------------------------------------------------------------


@dataclass(frozen=True)
class _Series:
    path: str
    names: tuple[str, ...]
    colors: tuple[tuple[int, int, int], ...]
    values: np.ndarray
    """(n_steps,) or (n_steps, k)."""
    widths: tuple[float, ...] | None = None
    """Line widths [UI points]; None: the viewer's default."""


def _series(result: RunResult, key: str, sim: int, case_index: int = 0) -> list[_Series]:
    """Every time series of one simulation of a run, in SI units except the tip error (mm)."""
    tr, sc = result.trace, result.scene
    n = tr.steps_done
    ref, slave = tr.theta_ref[:n, sim], tr.theta_slave[:n, sim]
    sensed = tr.theta_slave_sensed[:n, sim]
    out: list[_Series] = []
    for j in range(3):
        th = f"θ{j + 1}"
        out += [
            _Series(
                f"joints/theta{j + 1}/reference_rad",
                (f"{th} reference [rad]",),
                (_REFERENCE_BAND_RGB,),
                ref[:, j],
                (_REFERENCE_WIDTH,),
            ),
            _Series(
                f"joints/theta{j + 1}/slave_rad",
                (f"{th} slave [rad]",),
                (ROLE_RGB["slave"],),
                slave[:, j],
            ),
            _Series(
                f"joints/theta{j + 1}/slave_sensed_rad",
                (f"{th} slave sensed [rad]",),
                (_SENSED_RGB,),
                sensed[:, j],
            ),
            _Series(
                f"joints/theta{j + 1}/sensing_error_rad",
                (f"{th} sensed − true [rad]",),
                (_SENSED_RGB,),
                sensed[:, j] - slave[:, j],
            ),
        ]
    out.append(
        _Series(
            "joints/master_rad",
            tuple(f"θ{j} master [rad]" for j in (1, 2, 3)),
            _JOINT_RGB,
            tr.theta_master[:n, sim],
        )
    )
    out.append(
        _Series(
            "joints/master_sensed_rad",
            tuple(f"θ{j} master sensed [rad]" for j in (1, 2, 3)),
            tuple(tuple(c // 2 for c in rgb) for rgb in _JOINT_RGB),
            tr.theta_master_sensed[:n, sim],
        )
    )
    rgb = _case_rgb(key, case_index)
    for j in range(3):
        # The case in the name: the compare tab plots these for every case in one view.
        out.append(
            _Series(
                f"errors/theta{j + 1}_rad",
                (f"case {key}: θ{j + 1} error [rad]",),
                (rgb,),
                ref[:, j] - slave[:, j],
            )
        )
    tip_mm = 1e3 * tip_error(tr.tip_master[:n, sim], tr.tip_slave[:n, sim])
    out.append(_Series("errors/tip_mm", (f"case {key}: tip error [mm]",), (rgb,), tip_mm))
    out += [
        _Series(
            "torques/slave_command_Nm",
            tuple(f"τ{j} command [N m]" for j in (1, 2, 3)),
            _JOINT_RGB,
            tr.tau_slave[:n, sim],
        ),
        _Series(
            "torques/compensation_Nm",
            tuple(f"τc{j} [N m]" for j in (1, 2, 3)),
            _JOINT_RGB,
            tr.tau_comp[:n, sim],
        ),
    ]
    for role, dev, theta, tau in (
        ("slave", sc.slave, slave, tr.tau_env_slave[:n, sim]),
        ("master", sc.master, tr.theta_master[:n, sim], tr.tau_env_master[:n, sim]),
    ):
        out += [
            _Series(
                f"environment/{role}_torque_Nm",
                tuple(f"{role} τenv{j} [N m]" for j in (1, 2, 3)),
                _JOINT_RGB,
                tau,
            ),
            _Series(
                f"environment/{role}_force_N",
                tuple(f"{role} F{c} [N]" for c in "xyz"),
                _XYZ_RGB,
                closedform.tip_force(dev.params, theta, tau),
            ),
        ]
    if tr.rls_coefficients is not None:
        coef = tr.rls_coefficients[:n, sim]
        for j in range(3):
            th = f"θ{j + 1}"
            out += [
                _Series(
                    f"rls/theta{j + 1}/a",
                    (f"{th} a1 [1]", f"{th} a2 [1]"),
                    _JOINT_RGB[:2],
                    coef[:, j, 0:2],
                ),
                _Series(
                    f"rls/theta{j + 1}/b_rad_per_Nm",
                    (f"{th} b1 [rad/(N m)]", f"{th} b2 [rad/(N m)]"),
                    _JOINT_RGB[:2],
                    coef[:, j, 2:4],
                ),
            ]
    out += [
        _Series(
            "hands/trainer_force_N",
            tuple(f"trainer F{c} [N]" for c in "xyz"),
            _XYZ_RGB,
            tr.force_trainer[:n, sim],
        ),
        _Series(
            "hands/trainee_force_N",
            tuple(f"trainee F{c} [N]" for c in "xyz"),
            _XYZ_RGB,
            tr.force_trainee[:n, sim],
        ),
    ]
    return out


def _info_markdown(result: RunResult, key: str, summary: dict[str, Any] | None, sim: int) -> str:
    c = result.config
    curve = c.curve if c.curve is not None else c.path_curve
    title = CASES[key].title if key in CASES else key
    lines = [
        f"# Case {key}: {title}",
        "",
        f"- surface: {c.curve.name if c.curve is not None else 'none (free space)'}",
        f"- trainer's path: {curve.name if curve is not None else '-'}",
        f"- compensation: {c.compensation}",
        f"- duration: {c.duration:g} s, {result.trace.steps_done} steps recorded",
        f"- seed: {c.seeds[sim]} (simulation {sim} of {len(c.seeds)})",
        f"- status: {'FAILED: ' + str(result.failure) if result.failure else 'ok'}",
    ]
    if summary:
        over = f" (means over the batch's {len(c.seeds)} simulations)" if len(c.seeds) > 1 else ""
        lines += ["", f"Metrics{over}:", "", "| metric | value |", "|---|---|"]
        for name, value in summary.items():
            lines.append(f"| {name} | {value} |")
    return "\n".join(lines) + "\n"


def _log_case(
    rec: rr.RecordingStream,
    key: str,
    result: RunResult,
    sim: int,
    summary: dict[str, Any] | None,
    case_index: int = 0,
) -> None:
    tr, sc = result.trace, result.scene
    model = sc.model
    n = tr.steps_done
    if not 0 <= sim < tr.qpos.shape[1]:
        raise OptionError(f"simulation {sim} is not in this run (it has {tr.qpos.shape[1]})")
    base = case_prefix(key)
    scene = f"{base}/scene"
    h = float(model.opt.timestep)
    steps = np.arange(n)
    index = [rr.TimeColumn("sim_time", duration=tr.time[:n]), rr.TimeColumn("step", sequence=steps)]

    rec.log(
        f"{base}/info",
        rr.TextDocument(
            _info_markdown(result, key, summary, sim), media_type=rr.MediaType.MARKDOWN
        ),
        static=True,
    )

    # Time series: one column send per entity, every step.
    for s in _series(result, key, sim, case_index):
        path = f"{base}/{s.path}"
        style = rr.SeriesLines(
            names=list(s.names),
            colors=list(s.colors),
            widths=None if s.widths is None else list(s.widths),
        )
        rec.log(path, style, static=True)
        rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=s.values))

    # Static scene: frame, geometry in body frames, curve, whole paths.
    rec.log(scene, rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
    bodies: list[_Body] = []
    for role in ("master", "slave"):
        role_bodies = _device_bodies(model, role)
        bodies += role_bodies
        for body in role_bodies:
            for leaf, g in body.geoms:
                is_tip = model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
                rgba = np.array([_rgba(ROLE_RGB[role], 0.6 if is_tip else 1.0)])
                arch = _geom_archetype(model, np.array([g]), rgba)
                if arch is not None:
                    rec.log(f"{scene}/{body.entity}/{leaf}", arch, static=True)
    if sc.curve_geoms.size:
        geoms = np.asarray(sc.curve_geoms)
        for kind in np.unique(model.geom_type[geoms]):
            ids = geoms[model.geom_type[geoms] == kind]
            rgba = np.rint(255 * model.geom_rgba[ids]).astype(np.uint8)
            rgba[:, :3] = CURVE_RGB
            arch = _geom_archetype(model, ids, rgba)
            if arch is not None:
                suffix = "" if np.unique(model.geom_type[geoms]).size == 1 else f"_{int(kind)}"
                rec.log(f"{scene}/curve{suffix}", arch, static=True)
    tips = np.stack([tr.tip_master[:n, sim], tr.tip_slave[:n, sim]], axis=1)  # (n, 2, 3)
    roles_rgba = [_rgba(ROLE_RGB["master"]), _rgba(ROLE_RGB["slave"])]
    rec.log(
        f"{scene}/paths",
        rr.LineStrips3D(
            [tips[:, 0], tips[:, 1]],
            colors=[_rgba(ROLE_RGB["master"], 0.35), _rgba(ROLE_RGB["slave"], 0.35)],
            radii=0.0003,
            labels=["master tip path", "slave tip path"],
        ),
        static=True,
    )
    if n == 0:
        return

    # 3D frames at display rate.
    frames = display_frames(n, h)
    n_f = frames.size
    frame_index = [
        rr.TimeColumn("sim_time", duration=tr.time[frames]),
        rr.TimeColumn("step", sequence=frames),
    ]
    poses = body_poses(model, tr.qpos[frames, sim], np.array([b.body_id for b in bodies]))
    for k, body in enumerate(bodies):
        rec.send_columns(
            f"{scene}/{body.entity}",
            indexes=frame_index,
            columns=rr.Transform3D.columns(translation=poses[:, k, :3], quaternion=poses[:, k, 3:]),
        )
    rec.send_columns(
        f"{scene}/tips",
        indexes=frame_index,
        columns=rr.Points3D.columns(
            positions=tips[frames],
            colors=np.tile(roles_rgba, (n_f, 1)),
            radii=np.full(2 * n_f, 0.001),
        ).partition(np.full(n_f, 2)),
    )
    # Contact forces on touching tips, from the contact point (the tip surface toward the
    # obstacle, opposite the force), 10 mm per newton.
    force = np.stack(
        [
            closedform.tip_force(
                sc.master.params, tr.theta_master[frames, sim], tr.tau_env_master[frames, sim]
            ),
            closedform.tip_force(
                sc.slave.params, tr.theta_slave[frames, sim], tr.tau_env_slave[frames, sim]
            ),
        ],
        axis=1,
    )  # (n_f, 2, 3)
    touch = np.stack(
        [touching(tr.tau_env_master[frames, sim]), touching(tr.tau_env_slave[frames, sim])], axis=1
    )
    touch &= np.isfinite(force).all(axis=-1)
    mag = np.linalg.norm(force, axis=-1, keepdims=True)
    unit = np.divide(force, mag, out=np.zeros_like(force), where=mag > 0)
    origin = tips[frames] - TIP_RADIUS * unit
    rec.send_columns(
        f"{scene}/contact_force_10mm_per_N",
        indexes=frame_index,
        columns=rr.Arrows3D.columns(
            origins=origin[touch],
            vectors=FORCE_ARROW_SCALE * force[touch],
            colors=np.array(roles_rgba)[np.nonzero(touch)[1]],
            labels=[f"{m:.2f} N" for m in mag[..., 0][touch]],
        ).partition(touch.sum(axis=1)),
    )
    # Trail: each frame carries the path since the previous frame (sharing its first point
    # with the previous segment's last, so the pieces join).
    starts = np.concatenate([[0], frames[:-1]])
    strips = [tips[a : b + 1, r] for a, b in zip(starts, frames, strict=True) for r in (0, 1)]
    rec.send_columns(
        f"{scene}/trail",
        indexes=frame_index,
        columns=rr.LineStrips3D.columns(
            strips=strips,
            colors=np.tile(roles_rgba, (n_f, 1)),
            radii=np.full(2 * n_f, 0.0006),
        ).partition(np.full(n_f, 2)),
    )


# --- blueprint ---------------------------------------------------------------------------------


Eye = tuple[np.ndarray, np.ndarray]
"""(eye position, look-at point) of a 3D view [m], world frame (:func:`eye_for_bounds`)."""


def case_eye(result: RunResult, sim: int = 0) -> Eye:
    """The eye that frames one simulation of a run: both devices at every 3D frame, the
    curve and the tips' paths (:func:`scene_bounds`, :func:`eye_for_bounds`)."""
    tr, sc = result.trace, result.scene
    model = sc.model
    n = tr.steps_done
    drawn = [
        g
        for role in ("master", "slave")
        for body in _device_bodies(model, role)
        for _, g in body.geoms
        if _geom_archetype(model, np.array([g]), np.zeros((1, 4), dtype=np.uint8)) is not None
    ]
    frames = display_frames(n, float(model.opt.timestep))
    qpos = tr.qpos[frames, sim] if frames.size else tr.qpos[:1, sim]
    tips = np.concatenate([tr.tip_master[:n, sim], tr.tip_slave[:n, sim]])
    lo, hi = scene_bounds(model, qpos, np.array(drawn, dtype=int), sc.curve_geoms, tips)
    return eye_for_bounds(lo, hi)


def _scene_view(key: str, name: str, eye: Eye | None = None) -> rrb.Spatial3DView:
    trail = f"{case_prefix(key)}/scene/trail"
    controls = (
        None
        if eye is None
        else rrb.EyeControls3D(
            position=eye[0].tolist(), look_target=eye[1].tolist(), eye_up=[0.0, 1.0, 0.0]
        )
    )
    return rrb.Spatial3DView(
        origin=f"{case_prefix(key)}/scene",
        name=name,
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.01),
        eye_controls=controls,
        # The trail accumulates every segment logged up to the cursor.
        overrides={
            trail: [
                rrb.VisibleTimeRanges(
                    timeline="sim_time",
                    start=rrb.TimeRangeBoundary.infinite(),
                    end=rrb.TimeRangeBoundary.cursor_relative(),
                ),
                rr.LineStrips3D.from_fields().visualizer(),
            ]
        },
    )


def _plot(name: str, *paths: str) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(name=name, origin="/", contents=list(paths))


def _case_tab(key: str, has_rls: bool, eye: Eye | None = None) -> rrb.Horizontal:
    b = case_prefix(key)
    groups = [
        # Each angle above its differences: the reference and the slave lie within micro- to
        # milliradians of each other, which only a panel of their difference can show.
        rrb.Vertical(
            *[
                v
                for j in (1, 2, 3)
                for v in (
                    _plot(
                        f"θ{j} reference (grey band) vs slave, true and sensed [rad]",
                        f"{b}/joints/theta{j}/reference_rad",
                        f"{b}/joints/theta{j}/slave_rad",
                        f"{b}/joints/theta{j}/slave_sensed_rad",
                    ),
                    _plot(
                        f"θ{j} reference − slave, sensed − true [rad]",
                        f"{b}/errors/theta{j}_rad",
                        f"{b}/joints/theta{j}/sensing_error_rad",
                    ),
                )
            ],
            name="angles",
        ),
        rrb.Vertical(
            *[_plot(f"θ{j} error [rad]", f"{b}/errors/theta{j}_rad") for j in (1, 2, 3)],
            _plot("tip error [mm]", f"{b}/errors/tip_mm"),
            name="errors",
        ),
        rrb.Vertical(
            _plot("slave torque command [N m]", f"{b}/torques/slave_command_Nm"),
            _plot("compensation torque [N m]", f"{b}/torques/compensation_Nm"),
            name="torques",
        ),
        rrb.Vertical(
            _plot("slave environment torque [N m]", f"{b}/environment/slave_torque_Nm"),
            _plot("slave tip environment force [N]", f"{b}/environment/slave_force_N"),
            _plot("master environment torque [N m]", f"{b}/environment/master_torque_Nm"),
            _plot("master tip environment force [N]", f"{b}/environment/master_force_N"),
            name="environment",
        ),
    ]
    if has_rls:
        groups.append(
            rrb.Grid(
                *[
                    v
                    for j in (1, 2, 3)
                    for v in (
                        _plot(f"θ{j} RLS a1, a2 [1]", f"{b}/rls/theta{j}/a"),
                        _plot(f"θ{j} RLS b1, b2 [rad/(N m)]", f"{b}/rls/theta{j}/b_rad_per_Nm"),
                    )
                ],
                grid_columns=2,
                name="RLS",
            )
        )
    groups += [
        rrb.Vertical(
            _plot("trainer's hand force on the master [N]", f"{b}/hands/trainer_force_N"),
            _plot("trainee's hand force on the slave [N]", f"{b}/hands/trainee_force_N"),
            _plot(
                "master angles, true and sensed (darker) [rad]",
                f"{b}/joints/master_rad",
                f"{b}/joints/master_sensed_rad",
            ),
            name="hands",
        ),
        rrb.TextDocumentView(origin=f"{b}/info", name="summary"),
    ]
    title = CASES[key].title if key in CASES else key
    return rrb.Horizontal(
        _scene_view(key, f"case {key}: {title}", eye),
        rrb.Tabs(*groups),
        column_shares=[1, 1],
        name=f"case {key}",
    )


def _compare_tab(keys: Sequence[str], eyes: dict[str, Eye]) -> rrb.Horizontal:
    scenes = [_scene_view(k, f"case {k}", eyes.get(k)) for k in keys]
    plots = [_plot("tip error, all cases [mm]", *[f"{case_prefix(k)}/errors/tip_mm" for k in keys])]
    plots += [
        _plot(
            f"θ{j} error, all cases [rad]", *[f"{case_prefix(k)}/errors/theta{j}_rad" for k in keys]
        )
        for j in (1, 2, 3)
    ]
    return rrb.Horizontal(
        rrb.Grid(*scenes, grid_columns=2 if len(keys) > 1 else 1),
        rrb.Vertical(*plots),
        column_shares=[1, 1],
        name="compare",
    )


def blueprint(
    cases: Sequence[tuple[str, bool]], eyes: dict[str, Eye] | None = None
) -> rrb.Blueprint:
    """The default layout for ``cases`` [(case key, has RLS coefficients)]: a compare tab
    (when there are several), then a tab per case. ``eyes`` (by case key, :func:`case_eye`)
    places each case's 3D views' eye; a case without one opens on the viewer's default."""
    eyes = eyes or {}
    tabs = [_case_tab(k, rls, eyes.get(k)) for k, rls in cases]
    if len(cases) > 1:
        tabs.insert(0, _compare_tab([k for k, _ in cases], eyes))
    return rrb.Blueprint(
        rrb.Tabs(*tabs),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=False,
    )


# --- writing -----------------------------------------------------------------------------------


def _write(
    path: str | os.PathLike[str],
    runs: Sequence[tuple[str, RunResult, dict[str, Any] | None]],
    application_id: str,
    recording_id: str | None,
    strict: bool,
    sim: int,
) -> Path:
    path = Path(path)
    if path.suffix != ".rrd":
        raise OptionError(f"{path}: a recording's name must end in .rrd")
    keys = [k for k, _, _ in runs]
    if len(set(keys)) != len(keys):
        raise OptionError(f"each case may appear once in a recording, got {keys}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    previous_strict = rr.strict_mode()
    rec: rr.RecordingStream | None = None
    try:
        # mkstemp creates the file 0600; give the recording the permissions of a new file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        if strict:
            rr.set_strict_mode(True)
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        if not rec.is_enabled():
            raise OptionError("Rerun logging is disabled (RERUN=off?); cannot write a recording")
        layout = blueprint(
            [(k, r.trace.rls_coefficients is not None) for k, r, _ in runs],
            {k: case_eye(r, sim) for k, r, _ in runs if 0 <= sim < r.trace.qpos.shape[1]},
        )
        rec.save(tmp, default_blueprint=layout)
        for i, (key, result, summary) in enumerate(runs):
            _log_case(rec, key, result, sim, summary, i)
        rec.flush()
        rec.disconnect()  # closes the file sink: writes the footer (chunk manifest)
        rec = None
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # Ctrl-C, a logging mistake in strict mode, a full disk: keep whatever was at the
        # target, remove the partial file.
        if rec is not None:
            try:
                rec.disconnect()
            except Exception:  # noqa: BLE001 - the original error matters, not this one
                pass
        tmp.unlink(missing_ok=True)
        raise
    finally:
        rr.set_strict_mode(previous_strict)
    return path


def record_run(
    result: RunResult,
    path: str | os.PathLike[str],
    case_key: str,
    *,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    strict: bool = False,
    sim: int = 0,
    summary: dict[str, Any] | None = None,
) -> Path:
    """Write one run (:class:`telehaptic_mj.engine.trace.RunResult`) as a recording at ``path``.

    The case's entities sit under ``/case<case_key>`` (module docstring). ``strict`` turns
    Rerun's logging warnings into exceptions. ``sim`` picks the simulation of a batch;
    ``summary`` (the run's metrics, :func:`telehaptic_mj.engine.metrics.summarize`) goes into the
    case's info text. Returns ``path``.
    """
    return _write(path, [(case_key, result, summary)], application_id, recording_id, strict, sim)


def record_cases(
    outcomes: Sequence[CaseOutcome],
    path: str | os.PathLike[str],
    *,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    strict: bool = False,
    sim: int = 0,
) -> list[Path]:
    """Write the cases (:class:`telehaptic_mj.experiments.experiment.CaseOutcome`) as one
    recording at
    ``path``, each under its own prefix, with a compare tab (module docstring).

    Returns the files written (one).
    """
    if not outcomes:
        raise OptionError("no cases to record")
    runs = [(o.key, o.result, o.summary) for o in outcomes]
    return [_write(path, runs, application_id, recording_id, strict, sim)]


# --- reading -----------------------------------------------------------------------


def read_series(path: str | os.PathLike[str], entity: str) -> np.ndarray:
    """The scalars logged on ``entity`` in a recording, in step order, shape (rows, k)."""
    rows: list[tuple[np.ndarray, np.ndarray]] = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        step = batch.column("step").to_numpy()
        values = np.array(batch.column("Scalars:scalars").to_pylist(), dtype=float)
        rows.append((step, values.reshape(len(step), -1)))
    if not rows:
        raise InputError(f"{path}: no scalars on {entity}")
    step = np.concatenate([s for s, _ in rows])
    values = np.concatenate([v for _, v in rows])
    return values[np.argsort(step, kind="stable")]


def check_recording(path: str | os.PathLike[str]) -> None:
    """Raise :class:`InputError` unless ``path`` is a readable Rerun recording."""
    try:
        if not RrdReader(path).recordings():
            raise InputError(f"{path}: no recording in this file")
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - Rerun's reader raises various types
        raise InputError(f"{path}: not a readable Rerun recording ({exc})") from None
