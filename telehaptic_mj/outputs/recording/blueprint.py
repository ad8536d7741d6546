"""The recording's blueprint: a compare tab, then one tab per case (its 3D view framed on
the scene, and its plots)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.experiments.cases import CASES
from telehaptic_mj.outputs.recording.frames import (
    case_prefix,
    display_frames,
    eye_for_bounds,
    scene_bounds,
)
from telehaptic_mj.outputs.recording.geometry import device_bodies, geom_archetype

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
        for body in device_bodies(model, role)
        for _, g in body.geoms
        if geom_archetype(model, np.array([g]), np.zeros((1, 4), dtype=np.uint8)) is not None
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
        # Each angle beside its differences: the reference and the slave lie within micro- to
        # milliradians of each other, which only a panel of their difference can show. Two
        # columns of three rows, not six stacked: each plot is then a third of the view high.
        rrb.Grid(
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
            grid_columns=2,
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


