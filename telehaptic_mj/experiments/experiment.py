"""Running cases and collecting their results: what ``telehaptic run`` does, minus the I/O."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from telehaptic_mj import __version__
from telehaptic_mj.backend.jit import python_function
from telehaptic_mj.control.rls import physical_arx
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.metrics import case_metrics, reduction, summarize
from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.experiments.cases import (
    CASES,
    DEFAULT_CURVES,
    PD_FRONT,
    case_config,
    curves_for,
)
from telehaptic_mj.experiments.plausibility import check_run
from telehaptic_mj.experiments.probe import POSES, ProbeResult, config_at, stiffest_push
from telehaptic_mj.experiments.probe_cache import (
    cached_probe,
    cached_released,
    cached_torque_step,
)
from telehaptic_mj.experiments.released import ReleasedResult
from telehaptic_mj.world.curves import Curve

# (after, before) pairs whose relative reductions the tables report: the thesis's, then
# every baseline against case 2 and case 3 against every baseline.
REDUCTIONS = (
    ("3", "2"), ("4", "3"), ("4", "2"),
    ("3ff", "2"), ("3pd", "2"), ("3frozen", "2"), ("3w0", "2"),
    ("3", "3ff"), ("3", "3pd"), ("3", "3frozen"), ("3", "3w0"),
)
DEVICE_BUDGET_N_PER_MM = 1e-3 * PHANTOM_15.max_stiffness
"""The slave's stable stiffness [N/mm] every direction at every pose must stay under."""
CHATTER_SATURATION = 0.01
"""A chatter-free run saturates in under this fraction of its steps ..."""
CHATTER_TORQUE_STEP = 2.0
"""... and changes its torque step to step by at most this multiple of case 2's (RMS)."""


@dataclass
class CaseOutcome:
    key: str
    result: RunResult
    summary: dict[str, Any]
    probe: ProbeResult | None = None
    """The case's controller probed for its rendered stiffness (free space, master held)."""
    stiffest: dict[str, Any] | None = None
    """The probe along the stiffest direction at the start pose, a pulse and a slow ramp,
    and the closed form along the path (:func:`stiffest_probe`), when probed."""
    released: tuple[ReleasedResult, ReleasedResult] | None = None
    """The case's controller with the stylus released, friction on and off
    (:func:`telehaptic_mj.experiments.released.released_check`, kept in the user's cache:
    :func:`telehaptic_mj.experiments.probe_cache.cached_released`), when probed."""
    reference_torque_step: float | None = None
    """Case 2's RMS torque step [N m] on this curve and these seeds, run for this case's
    chatter verdict when case 2 is not among the cases run (None: it is, or not needed)."""
    suspect: str | None = None
    """Why a run that did not fail is physically implausible
    (:mod:`telehaptic_mj.experiments.plausibility`), naming the seed when several ran; None: it is
    plausible."""

    @property
    def failed(self) -> bool:
        return self.result.failure is not None

    @property
    def status(self) -> str:
        """"failed" (the watchdog stopped it), "suspect" or "ok"."""
        return "failed" if self.failed else ("suspect" if self.suspect else "ok")


def suspect_reason(result: RunResult) -> str | None:
    """The first plausibility finding over a run's seeds, or None (a failed run is the
    watchdog's: not judged)."""
    if result.failure is not None:
        return None
    seeds = result.config.seeds
    for seed, why in zip(seeds, check_run(result), strict=True):
        if why is not None:
            return f"seed {seed}: {why}" if len(seeds) > 1 else why
    return None


def run_cases(
    keys: Sequence[str],
    curves: tuple[Curve, Curve] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    probe: bool = False,
    bounded: bool = False,
    **overrides: Any,
) -> list[CaseOutcome]:
    """Run the cases in order; a case that goes unstable is kept, marked failed.
    ``probe``: also measure each case's rendered stiffness (its probe, kept
    in the user's cache: :func:`telehaptic_mj.experiments.probe_cache.cached_probe`);
    ``bounded``: keep memory bounded in the runs' length (metrics accumulated as they go, a
    decimated trace: :meth:`telehaptic_mj.engine.loop.TelehapticLoop.run`)."""
    out = []
    for key in keys:
        config = case_config(key, curves, **overrides)
        cb = None if progress is None else (lambda i, n, k=key: progress(f"case {k}", i, n))
        result = simulate(config, cb, bounded=bounded)
        pr = cached_probe(config, stiff_hand=False) if probe else None
        rel = (cached_released(config, True), cached_released(config, False)) if probe else None
        out.append(CaseOutcome(key, result, summarize(case_metrics(result)), pr,
                               stiffest_probe(config) if probe else None, rel,
                               suspect=suspect_reason(result)))
    if out and "2" not in keys:
        # Each run's chatter verdict on its own: case 2's reference for this curve, these
        # seeds and settings, run here since it was not asked for (on the spheres of a
        # given tube's path; none when they cannot be built: no verdict then).
        ref_curves = curves
        if curves is not None and curves[0] is None and curves[1] is not None:
            (spheres, _), _ = curves_for(("2",), curves[1])
            ref_curves = None if spheres is None else (spheres, curves[1])
        if curves is None or ref_curves is not None:
            step = cached_torque_step(case_config("2", ref_curves, **overrides), bounded)
            for o in out:
                o.reference_torque_step = step
    return out


SLOW_RAMP = 2.0
"""[s] The slow ramp's rise: a quasi-static push, which shows integral action and the
hold's stiffness without the closed loop's lag."""


def stiffest_probe(config: RunConfig) -> dict[str, Any]:
    """The stiffness along the stiffest direction of the controller's tip stiffness matrix
    at the start, the middle and the end of the path
    (:func:`telehaptic_mj.experiments.probe.stiffest_push` at
    :func:`telehaptic_mj.experiments.probe.config_at` each pose): a 1 N pulse (the
    probe's default) and a slow ramp of :data:`SLOW_RAMP`, fitted and static [N/mm],
    beside the closed form there and its largest over the path (all cached as the probe
    is). The top-level keys are the start's; ``poses`` holds each pose's, and
    ``measured_max_n_per_mm`` the largest fit or static stiffness over all of them."""
    poses: dict[str, dict[str, Any]] = {}
    for pose in POSES:
        at = config_at(config, pose)
        d, k_start, k_path = stiffest_push(at)
        push = {"stiffest": tuple(float(v) for v in d)}
        pulse = cached_probe(at, directions=push, stiff_hand=False)
        ramp = cached_probe(at, directions=push, rise=SLOW_RAMP, stiff_hand=False)
        poses[pose] = {
            "direction": list(push["stiffest"]),
            "pulse_fit_n_per_mm": pulse.rendered_stiffness_n_per_mm["stiffest"],
            "pulse_static_n_per_mm": pulse.static_stiffness_n_per_mm["stiffest"],
            "ramp_fit_n_per_mm": ramp.rendered_stiffness_n_per_mm["stiffest"],
            "ramp_static_n_per_mm": ramp.static_stiffness_n_per_mm["stiffest"],
            "ramp_hold_drift": ramp.hold_drift["stiffest"],
            "closed_form_n_per_mm": 1e-3 * k_start,
            "closed_form_path_max_n_per_mm": 1e-3 * k_path,
            "saturated_fraction": max(pulse.max_saturated_fraction,
                                      ramp.max_saturated_fraction),
        }
    start = poses["start"]
    measured = [p[k] for p in poses.values() for k in _MEASURED]
    return {
        **{k: v for k, v in start.items() if k != "closed_form_n_per_mm"},
        "closed_form_start_n_per_mm": start["closed_form_n_per_mm"],
        "closed_form_path_max_n_per_mm": max(p["closed_form_path_max_n_per_mm"]
                                             for p in poses.values()),
        "saturated_fraction": max(p["saturated_fraction"] for p in poses.values()),
        "measured_max_n_per_mm": max(measured),
        "poses": poses,
    }


_MEASURED = ("pulse_fit_n_per_mm", "ramp_fit_n_per_mm", "ramp_static_n_per_mm")
"""The stiffest-direction probe's measurements that count toward the largest rendered."""


def against_front(summary: dict[str, Any], k_worst: float, config: RunConfig) -> dict[str, Any]:
    """A case against the PD front (:data:`telehaptic_mj.experiments.cases.PD_FRONT`): the
    front's points that are no worse on RMS tip error [mm], RMS torque step [N m] and
    worst-direction stiffness along the path [N/mm] (``k_worst``, closed form) and better
    on one, and whether the run is the front's task (the thesis's cubic, 12 s, speed 1,
    seeds 0-2), on which alone the comparison is like for like."""
    me = {"rms_tip_error_mm": summary["rms_tip_error_mm"],
          "rms_torque_step_n_m": summary["rms_torque_step_n_m"],
          "worst_direction_stiffness_n_per_mm": k_worst}
    points = [PD_FRONT["points"][i] for i in PD_FRONT["front"]]
    better = [i for i, p in zip(PD_FRONT["front"], points, strict=True) if dominates(p, me)]
    curve = config.curve if config.curve is not None else config.path_curve
    same = (curve.name == DEFAULT_CURVES[0] and config.duration == 12.0 and config.speed == 1.0
            and tuple(config.seeds) == (0, 1, 2))
    best_tip = min((p["rms_tip_error_mm"] for p in points), default=None)
    return {"dominated_by": better, "dominated": bool(better), "front_best_tip_mm": best_tip,
            "same_task": same, **me}


def dominates(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether ``a`` is no worse than ``b`` on every objective of the PD front and better
    on one (:data:`PD_OBJECTIVES`)."""
    no_worse = all(a[k] <= b[k] for k in PD_OBJECTIVES)
    return no_worse and any(a[k] < b[k] for k in PD_OBJECTIVES)


PD_OBJECTIVES = ("rms_tip_error_mm", "rms_torque_step_n_m", "worst_direction_stiffness_n_per_mm")
"""What the PD front minimises."""


def _mean(values: list[float | None] | None) -> float | None:
    if values is None or None in values:
        return None
    return sum(values) / len(values)


def reductions(outcomes: Sequence[CaseOutcome]) -> dict[str, dict[str, float]]:
    """Relative reductions between cases (1 - after/before): of the RMS tip error and the
    mean over joints of the RMS joint error (the primary figures), and of the thesis's mean
    relative tracking error."""
    # A failed case's metrics describe a truncated run: no reduction is computed from it.
    by_key = {o.key: o.summary for o in outcomes if not o.failed}
    out = {}
    for after, before in REDUCTIONS:
        if after in by_key and before in by_key:
            a, b = by_key[after], by_key[before]
            out[f"{after}_vs_{before}"] = {
                "rms_tip_error": reduction(b["rms_tip_error_mm"], a["rms_tip_error_mm"]),
                "rms_joint_error": reduction(
                    _mean(b["rms_joint_error_rad"]), _mean(a["rms_joint_error_rad"])
                ),
                "mean_relative_tracking_error": reduction(
                    _mean(b["relative_tracking_error"]), _mean(a["relative_tracking_error"])
                ),
            }
    return out


def chatter(outcomes: Sequence[CaseOutcome]) -> dict[str, bool | None]:
    """Per case, whether it is chatter-free: saturated in under
    :data:`CHATTER_SATURATION` of its steps, its RMS step-to-step torque change at most
    :data:`CHATTER_TORQUE_STEP` times case 2's (in the same run, else the reference
    :func:`run_cases` ran for it), and no limit cycle (None without either)."""
    by_key = {o.key: o.summary for o in outcomes}
    case2 = by_key.get("2")
    out: dict[str, bool | None] = {}
    for o in outcomes:
        m = o.summary
        ref = case2["rms_torque_step_n_m"] if case2 is not None else o.reference_torque_step
        if ref is None or m["rms_torque_step_n_m"] is None:
            out[o.key] = None
            continue
        out[o.key] = bool(
            m["saturated_fraction"] < CHATTER_SATURATION
            and m["rms_torque_step_n_m"] <= CHATTER_TORQUE_STEP * ref
            and m["limit_cycle_s"] is None
        )
    return out


def _settings(outcome: CaseOutcome) -> dict[str, Any]:
    c = outcome.result.config
    return {
        "duration_s": c.duration,
        "speed": c.speed,
        "seeds": list(c.seeds),
        "contact": dataclasses.asdict(c.contact),
        "render": c.render,
        "coupling": dataclasses.asdict(c.gains),
        "rls": dataclasses.asdict(c.rls),
        "trainer": dataclasses.asdict(c.trainer),
        "trainee": dataclasses.asdict(c.trainee),
        "trainee_behaviour": dataclasses.asdict(c.behaviour),
        "sensing": dataclasses.asdict(c.sensing),
        "press_depth_m": c.press_depth,
    }


FEEDFORWARD_PAR = 3
"""Coefficients per joint of the identified feedforward
(:class:`telehaptic_mj.control.identified.IdentifiedFeedforward`: drag, inertia, friction),
against the ARX filters' four."""


def feedforward_dict(activity: dict[str, np.ndarray]) -> dict[str, Any]:
    """The JSON of the identified feedforward's estimator, every entry a list per seed of a
    list per joint: RLS updates, coefficients the projection moved, trace(P) at the end and
    its largest, the coefficients at the end [N m] (drag, inertia, friction, in the
    regressors' units) and their largest move from the start; per seed, its energy tank's
    smallest and last energy, the energy credited (and the joints' damping and friction's
    part of it) and drawn [J] and the fraction of steps the tank scaled the feedforward
    down."""
    tank = {k: activity[k].tolist() for k in ("tank_energy_min_j", "tank_energy_end_j",
                                               "tank_credited_j", "tank_credited_device_j",
                                               "tank_drawn_j", "scaled_fraction")
            if k in activity}
    return {**tank,
        "updates": activity["updates"].tolist(),
        "projected": activity["rejected"].tolist(),
        "trace_p_end": activity["trace_p_end"].tolist(),
        "trace_p_max": activity["trace_p_max"].tolist(),
        "coefficients_end": activity["theta_end"].tolist(),
        "largest_move_from_start": activity["move_max"].tolist(),
        "coefficients": ["drag", "inertia", "friction"],
    }


def estimator_dict(activity: dict[str, np.ndarray]) -> dict[str, Any]:
    """The JSON of a run's estimator activity (:meth:`RunResult.estimator
    <telehaptic_mj.engine.trace.RunResult>`), every entry a list per seed of a list per
    joint: the updates kept and undone, trace(P) at the end and its largest, the largest
    move of each coefficient from the prior (a1, a2 absolute; b1, b2 over the prior's |b1|),
    the model at the end and whether it is physical
    (:func:`telehaptic_mj.control.rls.physical_arx`) with its largest pole modulus."""
    th0, th = activity["theta0"], activity["theta_end"]
    move = activity["move_max"]
    scale = np.abs(th0[..., 2])
    scale = np.where(scale > 0.0, scale, 1.0)  # a filter from w(0) = 0: b moves unscaled
    poles = np.array([[float(np.abs(np.roots([1.0, *th[s, j, :2]])).max())
                       for j in range(th.shape[1])] for s in range(th.shape[0])])
    # The kernel's own Python function: a few calls after the run, not worth importing numba
    is_physical = python_function(physical_arx)
    physical = [[bool(is_physical(*map(float, th[s, j]))) for j in range(th.shape[1])]
                for s in range(th.shape[0])]
    return {
        "updates": activity["updates"].tolist(),
        "updates_undone": activity["rejected"].tolist(),
        "trace_p_end": activity["trace_p_end"].tolist(),
        "trace_p_max": activity["trace_p_max"].tolist(),
        "largest_move_from_prior": {
            "a1": move[..., 0].tolist(), "a2": move[..., 1].tolist(),
            "b1_over_prior_b1": (move[..., 2] / scale).tolist(),
            "b2_over_prior_b1": (move[..., 3] / scale).tolist(),
        },
        "coefficients_end": th.tolist(),
        "largest_pole_end": poles.tolist(),
        "physical_end": physical,
    }


OVER_SEEDS = ("each seed is one simulation of a batch; every figure is the mean over the "
              "seeds, except max_* and saturated_fraction (the worst seed) and "
              "limit_cycle_s (the earliest); 'estimator' is per seed")
"""How the metrics of several seeds are combined into one row (metrics.summarize)."""


def report_dict(
    outcomes: Sequence[CaseOutcome], skipped: dict[str, str] | None = None
) -> dict[str, Any]:
    """The JSON document of ``telehaptic run``; ``skipped``: the cases the curve does not
    allow, and why (:func:`telehaptic_mj.experiments.cases.curves_for`)."""
    cases = {}
    free = chatter(outcomes)
    for o in outcomes:
        r = o.result
        curve = r.config.curve if r.config.curve is not None else r.config.path_curve
        cases[o.key] = {
            "title": CASES[o.key].title,
            "status": o.status,
            "failure": None if r.failure is None else str(r.failure),
            "suspect": o.suspect,
            "curve": None if r.config.curve is None else curve.name,
            "path": curve.name,
            "compensation": r.config.compensation,
            "steps": r.steps_done,
            "coupling": dataclasses.asdict(r.config.gains),
            **o.summary,
            "chatter_free": free[o.key],
        }
        if r.estimator is not None and r.estimator["theta_end"].shape[-1] == FEEDFORWARD_PAR:
            cases[o.key]["feedforward_estimator"] = feedforward_dict(r.estimator)
        elif r.estimator is not None:
            cases[o.key]["estimator"] = estimator_dict(r.estimator)
        if o.probe is not None:
            p = o.probe.to_dict()
            cases[o.key]["rendered_stiffness_n_per_mm"] = p["rendered_stiffness_n_per_mm"]
            cases[o.key]["static_stiffness_n_per_mm"] = p["static_stiffness_n_per_mm"]
            cases[o.key]["within_stiffness_budget"] = p["within_budget"]
            cases[o.key]["probe_saturated_fraction"] = p["max_saturated_fraction"]
        if o.stiffest is not None:
            st = o.stiffest
            measured = [*cases[o.key].get("rendered_stiffness_n_per_mm", {}).values(),
                        st["measured_max_n_per_mm"]]
            worst = max(measured + [st["closed_form_path_max_n_per_mm"]])
            cases[o.key]["stiffest_direction_probe"] = st
            cases[o.key]["rendered_stiffness_max_n_per_mm"] = max(measured)
            # Within the budget: every push measured and the closed form at every pose.
            cases[o.key]["within_stiffness_budget"] = bool(worst < DEVICE_BUDGET_N_PER_MM)
            if PD_FRONT is not None:
                cases[o.key]["against_pd_front"] = against_front(
                    o.summary, st["closed_form_path_max_n_per_mm"], r.config)
        if o.released is not None:
            on, off = o.released
            cases[o.key]["released_stylus"] = {"friction": on.to_dict(),
                                               "no_friction": off.to_dict()}
            cases[o.key]["released_stylus_limit_cycle_free"] = (
                on.limit_cycle_free and off.limit_cycle_free)
    front = None if PD_FRONT is None else {
        "command": PD_FRONT["command"], "task": PD_FRONT["task"],
        "front": [PD_FRONT["points"][i] for i in PD_FRONT["front"]],
        "best": None if PD_FRONT["best"] is None else PD_FRONT["points"][PD_FRONT["best"]],
        "candidates": len(PD_FRONT["points"]),
        "feasible": sum(p["feasible"] for p in PD_FRONT["points"])}
    return {
        "telehaptic_mj": __version__,
        "pd_front": front,
        "status": ("failed" if any(o.failed for o in outcomes)
                   else "suspect" if any(o.suspect for o in outcomes) else "ok"),
        "settings": _settings(outcomes[0]) if outcomes else {},
        "over_seeds": OVER_SEEDS,
        "cases": cases,
        "reductions": reductions(outcomes),
        "skipped": dict(skipped or {}),
    }
