"""The thesis's figures redrawn from our own runs (:func:`telehaptic_mj.experiments.report.compute`
runs them), and ``report.md`` beside them.

* :func:`figure_specs` — every figure, and the run each is drawn from;
* :func:`write_report` — draws every figure, writes it atomically, then ``report.json``
  and last ``report.md``;
* :func:`render_markdown` — report.md's text, with the tables of
  :mod:`telehaptic_mj.outputs.report_tables`.

Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot, no global
backend switch); nothing here prints.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy.signal import butter, sosfiltfilt

from telehaptic_mj import __version__
from telehaptic_mj.control.sensing import encoder_quantum
from telehaptic_mj.devices import openloop
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.metrics import relative_tracking_error
from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.experiments.report import CASE_KEYS, Progress, ReportData, padded
from telehaptic_mj.io import atomic_write_bytes, atomic_write_json
from telehaptic_mj.outputs import atlas
from telehaptic_mj.outputs.figures import (
    case_title,
    failed_note,
    figure_joints,
    figure_model_joint,
    figure_open_loop,
    figure_relative_errors,
    figure_rls,
    first_sim,
    pdf_bytes,
    png_bytes,
    styled,
    theta_label,
)
from telehaptic_mj.outputs.report_tables import (
    CASE_HEADER,
    MODEL_HEADER,
    REDUCTION_HEADER,
    RLS_HEADER,
    STUDY_HEADER,
    THESIS_CASE_CLAIMS,
    THESIS_MODEL_CLAIMS,
    case_rows,
    chapter3_rows,
    markdown_table,
    model_rows,
    reduction_rows,
    rls_rows,
    study_rows,
)
from telehaptic_mj.outputs.study_figure import figure_study
from telehaptic_mj.outputs.text import number, shorter_or_longer

PLANT_FIGURES = {"linear": (19, 20, 21), "nonlinear": (22, 23, 24)}
"""Figure numbers 4.x of each replay's joints 1-3."""

# --- what the error figures' texture is ---------------------------------------------------

TEXTURE_SPLIT_HZ = 20.0
"""[Hz] The error figures' fine texture is the part of e above this (the velocity filter's
cut-off); the tracking error proper lies below."""
SAWTOOTH_DROP = 0.2e-3
"""[rad] A sawtooth tooth of e3: a fall of more than this within :data:`SAWTOOTH_WINDOW`."""
SAWTOOTH_WINDOW = 30
"""[steps] The window of a tooth's fall (30 ms)."""


@dataclass(frozen=True)
class ErrorTexture:
    """What the error figures' fine structure is made of, measured on one run."""

    ref_change_fraction: float
    """Fraction of the 1 ms steps at which theta_ref changes at all [1]."""
    ref_jump: np.ndarray
    """Median size of a change of theta_ref per joint [rad], (3,)."""
    master_quantum: np.ndarray
    """The master's encoder quantum per joint [rad], (3,)."""
    slave_quantum: np.ndarray
    """The slave's encoder quantum per joint [rad], (3,)."""
    high_rms: np.ndarray
    """RMS of e above :data:`TEXTURE_SPLIT_HZ` per joint [rad], (3,)."""
    teeth_per_s: float
    """Falls of e3 by more than :data:`SAWTOOTH_DROP` in :data:`SAWTOOTH_WINDOW` steps, per
    second of the run [1/s]."""
    teeth_in_reference: float
    """Share of those falls that theta_ref3 makes (rather than the slave rising) [1]."""


def error_texture(result: RunResult) -> ErrorTexture:
    """Measure :class:`ErrorTexture` on the first simulation of a run.

    theta_ref is the slave's inverse kinematics of the master's *sensed* tip, so it moves
    only when one of the master's encoders changes its count; the sizes of those moves
    beside the encoders' quanta show whether a texture is the encoders' counts.
    """
    tr, sc = result.trace, result.scene
    n = tr.steps_done
    h = float(sc.model.opt.timestep)
    ref, sl = first_sim(tr.theta_ref)[:n], first_sim(tr.theta_slave)[:n]
    e = ref - sl
    d = np.abs(np.diff(ref, axis=0))
    moved = d > 0.0
    jump = np.array([np.median(d[moved[:, j], j]) if moved[:, j].any() else 0.0
                     for j in range(3)])
    # An 8th-order Butterworth high-pass run forward and back (no phase shift); runs too
    # short for its start-up transient have no band to measure.
    sos = butter(8, TEXTURE_SPLIT_HZ, btype="highpass", fs=1.0 / h, output="sos")
    high = (np.sqrt((sosfiltfilt(sos, e - e.mean(axis=0), axis=0) ** 2).mean(axis=0))
            if n > 100 else np.zeros(3))
    w = SAWTOOTH_WINDOW
    fall = e[w:, 2] - e[:-w, 2]
    starts: list[int] = []
    for i in np.flatnonzero(fall < -SAWTOOTH_DROP):
        if not starts or i - starts[-1] > 3 * w:  # one tooth, counted once
            starts.append(int(i))
    idx = np.array(starts, dtype=int)
    by_ref = (ref[idx + w, 2] - ref[idx, 2]) if idx.size else np.zeros(0)
    by_all = fall[idx] if idx.size else np.zeros(0)
    share = float(np.mean(np.abs(by_ref) > 0.5 * np.abs(by_all))) if idx.size else 0.0
    cfg = result.config
    return ErrorTexture(
        ref_change_fraction=float(moved.any(axis=1).mean()) if n > 1 else 0.0,
        ref_jump=jump,
        master_quantum=encoder_quantum(sc.master.params, cfg.sensing.for_device(sc.master.params)),
        slave_quantum=encoder_quantum(sc.slave.params, cfg.sensing.for_device(sc.slave.params)),
        high_rms=high,
        teeth_per_s=len(starts) / (n * h) if n else 0.0,
        teeth_in_reference=share,
    )


def texture_caption(x: ErrorTexture) -> str:
    """The error figures' texture in words, from :func:`error_texture`."""
    mrad = lambda v: "/".join(f"{1e3 * a:.3g}" for a in v)  # noqa: E731
    if not x.master_quantum.any():
        return (f"Above {TEXTURE_SPLIT_HZ:g} Hz e has RMS {mrad(x.high_rms)} mrad (θ1/θ2/θ3); "
                "the sensing is ideal, so no encoder counts are in it.")
    return (
        f"**The fine band on every trace comes with the encoders:** θ_ref is the slave's "
        f"inverse kinematics of the master's *sensed* tip, so it moves only when a master "
        f"encoder count changes ({100 * x.ref_change_fraction:.0f} % of the 1 ms steps), in "
        f"steps of a median {mrad(x.ref_jump)} mrad (θ1/θ2/θ3; a count of the master is "
        f"{mrad(x.master_quantum[:1])} mrad of its own angles); above {TEXTURE_SPLIT_HZ:g} Hz, "
        f"the velocity filter's cut-off, e has RMS {mrad(x.high_rms)} mrad, below the slave's "
        f"own encoder quanta ({mrad(x.slave_quantum)} mrad). **The sawtooth of e3** "
        f"({x.teeth_per_s:.1f} falls of more than {1e3 * SAWTOOTH_DROP:g} mrad within "
        f"{SAWTOOTH_WINDOW} ms per second) is made by the reference in "
        f"{100 * x.teeth_in_reference:.0f} % of the falls: θ_ref3 falls and the slave then "
        "follows. With ideal sensing the band shrinks and the teeth are rarer "
        "(`python scripts/measure_error_texture.py` measures both)."
    )


def coefficient_change(coefficients: np.ndarray) -> str:
    """The filters' start values and how far each coefficient moves over the run, in
    words, from ``coefficients`` (n, 3, 4) [a1, a2, b1, b2] per filter; a run in which
    none moves at all says why (the dead zone of :mod:`telehaptic_mj.control.rls`)."""
    start = coefficients[0]
    moved = np.abs(coefficients - start).max(axis=0)  # (3, 4)
    # Each move against its kind's size: a1, a2 against their own start, b1, b2 against
    # the larger b of the filter (b2 may start at 0).
    b_size = np.abs(start[:, 2:]).max(axis=1, keepdims=True)
    scale = np.concatenate([np.abs(start[:, :2]), np.repeat(b_size, 2, axis=1)], axis=1)
    rel = moved / np.where(scale > 0, scale, 1.0)
    rows = []
    for j in range(3):
        a1, a2, b1, b2 = start[j]
        rows.append(f"filter {j + 1} starts at [{a1:.4g}, {a2:.4g}, {1e6 * b1:.3g}, "
                    f"{1e6 * b2:.3g}]")
    if not moved.any():
        verdict = ("and no coefficient changes at all over the run (the figure's lines are "
                   "flat at zero): every update is blocked by the filters' dead zone, the "
                   "a-priori error staying within it (Peterson and Narendra's bounded-error "
                   "update), so the correction acts on the prior model alone")
    elif rel.max() < 1e-3:
        verdict = ("and no coefficient moves by more than 0.1 % of its start value over the "
                   f"run (at most {100 * rel.max():.2g} %): the filters hold their prior; the "
                   "figure shows the moves on their own scale")
    else:
        verdict = ("and the largest move of a coefficient over the run is "
                   f"{100 * rel.max():.3g} % of its start value")
    return "Measured (b in µrad/(N m)): " + "; ".join(rows) + f"; {verdict}."


# --- the figure list -----------------------------------------------------------------------


@dataclass(frozen=True)
class FigureSpec:
    """One PNG of the report."""

    filename: str
    label: str
    """What it reproduces, e.g. "Figure 5.4"."""
    section: str
    """The report.md section it belongs to."""
    caption: str
    """Markdown, what the figure shows and what we found."""
    draw: Callable[[], Figure]


def _fmt_time(x: float | None, never: str = "never") -> str:
    return never if x is None else f"{x:.2f} s"


def _vec(v: Sequence[float], digits: int = 4) -> str:
    return "(" + ", ".join(f"{x:.{digits}g}" for x in v) + ")"


def _open_loop_caption(name: str, s: dict[str, Any]) -> str:
    """What analysis computed for one open-loop run, in words."""
    t_end = s["t_end"]
    parted = s["divergence_time_0.01rad"]
    turns = f"{s['theta2_turns_closed_form']:.1f} / {s['theta2_turns_mujoco']:.1f}"
    agree = "to the end" if parted is None else f"until {_fmt_time(parted)}"
    common = (f"Constant τ = {_vec(s['tau'], 3)} N m from θ(0) = {_vec(s['theta0'], 3)} rad, "
              f"θ̇(0) = {_vec(s['dtheta0'], 3)} rad/s, {t_end:g} s; left the closed form "
              "(`closedform`, C32 with its sign corrected), right the MuJoCo model. "
              f"The models agree within 0.01 rad {agree}"
              f"; θ2 turns {turns} times (closed form / MuJoCo).")
    if s["t_end_closed_form"] < t_end:
        common += (f" The closed form stopped at {s['t_end_closed_form']:.2f} s (its step-size "
                   "budget).")
    if name == "undamped":
        drift = s.get("energy_drift_mujoco_J")
        return ("Thesis: the response is unbounded and unstable, not converging to the "
                f"equilibria. Ours: the same; the run is chaotic. {common} Energy is conserved "
                f"to {s['energy_drift_closed_form_J']:.1g} J by the closed form and to "
                f"{drift:.2g} J by MuJoCo's 1 ms step.")
    ts_cf, ts_mj = s["settling_time_closed_form"], s["settling_time_mujoco"]
    target = s["target_theta23"]
    settle = (f"(θ2, θ3) come within {openloop.SETTLE_TOL:g} rad of the steady pose "
              f"{_vec(target) if target else 'n/a'} rad (dashed; θ1 drifts at τ1/K1, its "
              f"centrifugal torque shifts the static equilibrium): "
              f"{_fmt_time(ts_cf, 'never')} (closed form), {_fmt_time(ts_mj, 'never')} (MuJoCo).")
    runaway = min(abs(s["theta2_turns_closed_form"]), abs(s["theta2_turns_mujoco"])) >= 1.0
    if s["settled_closed_form"] and s["settled_mujoco"]:
        verdict = "converges in both models"
    elif runaway:
        verdict = ("does **not** converge in either model: θ2 keeps turning, a self-sustained "
                   f"rotation of τ2 against the weak K2 (τ2/K2 = "
                   f"{s['tau'][1] / s['damping'][1]:g} rad/s)")
    else:
        verdict = f"has not settled within the {t_end:g} s run"
    if name == "damped":
        return (f"Thesis: the damped device converges to its equilibrium. Ours, from (3.128): "
                f"it {verdict}. {common} {settle}")
    return (f"Not in the thesis: the damped device from rest 0.2 rad off the stable "
            f"equilibrium, showing that the equilibrium does attract nearby states. {common} "
            f"{settle}")


def figure_specs(data: ReportData) -> list[FigureSpec]:
    """Every figure of the report, in the order report.md shows them.

    Which run each figure is drawn from:

    * 3.10, 3.11 — :func:`telehaptic_mj.devices.openloop.run_open_loop` of the thesis's undamped
      (3.123) and damped (3.128) runs, closed form and MuJoCo side by side; a third figure, the
      damped run from near the stable equilibrium, shows what does converge;
    * 4.18 — the RLS coefficients of the closed-form nonlinear replay of case 3
      (:func:`telehaptic_mj.studies.plants.replay`, Section 4.12's plant: the thesis drew 4.18
      from its
      Chapter 4 model of Figure 4.8); 5.6-5.8 — the same filters in the MuJoCo run of case 3;
    * 4.19-4.21 and 4.22-4.24 — the linear and nonlinear replays of case 3, per joint: master
      (reference), slave and error, as the thesis's panels (a)-(c);
    * 5.2-5.4, 5.9-5.10, 5.12-5.13 — the MuJoCo runs of cases 2, 3 and 4;
    * 5.14 — relative tracking error per joint and case, RMS(e)/RMS(theta_ref)
      (:mod:`telehaptic_mj.engine.metrics`), beside the thesis's reductions (Section 5.3).

    The master is a PHANToM Desktop and the slave a PHANToM 1.5 (:mod:`telehaptic_mj.world.scene`),
    so their joint angles differ; errors are e = theta_ref - theta_slave, theta_ref being the
    slave's inverse kinematics of the master's tip, as everywhere in the project.
    """
    specs: list[FigureSpec] = []
    ol = data.open_loop
    th13 = r"$\theta_1..\theta_3$"
    ol_titles = {
        "undamped": ("fig3_10.png", "Figure 3.10",
                     f"Figure 3.10 — open loop, undamped, initial state (3.123): {th13}"),
        "damped": ("fig3_11.png", "Figure 3.11",
                   f"Figure 3.11 — open loop with damping, initial state (3.128): {th13}"),
        "damped_near_equilibrium": (
            "fig3_11_near_equilibrium.png", "Figure 3.11 (supplement)",
            "Supplement to Figure 3.11 — damped, from rest 0.2 rad off the stable equilibrium"),
    }
    for name, res in ol.items():
        filename, label, title = ol_titles[name]
        specs.append(FigureSpec(
            filename, label, "chapter3", _open_loop_caption(name, data.chapter3["open_loop"][name]),
            lambda res=res, title=title: figure_open_loop(res, title)))

    o = data.outcomes
    c3 = o["3"]
    nl = data.replays["nonlinear"]
    if nl.rls_coefficients is not None:
        specs.append(FigureSpec(
            "fig4_18.png", "Figure 4.18", "chapter4",
            "The three second-order filters H(z) = (b1 + b2 z⁻¹)/(1 + a1 z⁻¹ + a2 z⁻²) "
            "(inputs: torques; desired signal: the joint error) over the run of the "
            "closed-form nonlinear slave replaying case 3 (Section 4.12's plant, the model "
            "of the thesis's Figure 4.8). The filters start from the Chapter 3 model of each "
            "joint, [a1, a2, b1, b2] = [−2, 1, −h²/2M, −h²/2M], so a1, a2 stay near −2, 1 "
            "and b1, b2 are ~1e-5 rad/(N m). "
            + coefficient_change(first_sim(nl.rls_coefficients)),
            lambda: figure_rls(nl.time, first_sim(nl.rls_coefficients),
                               "Figure 4.18 — RLS filter coefficients, closed-form nonlinear "
                               "slave, case 3")))
    for plant, numbers in PLANT_FIGURES.items():
        rp = data.replays[plant]
        rel = relative_tracking_error(rp.theta_ref, rp.theta_slave)[0]
        word = "linearised" if plant == "linear" else "nonlinear"
        for j, num in enumerate(numbers):
            specs.append(FigureSpec(
                f"fig4_{num}.png", f"Figure 4.{num}", "chapter4",
                f"The {word} closed-form slave (Section 4.{11 if plant == 'linear' else 12}) "
                f"with the same controller and RLS filters, replaying case 3's master path "
                f"and environment force: θ{j + 1}. Relative tracking error "
                f"{100 * rel[j]:.3g} % (thesis: {THESIS_MODEL_CLAIMS[plant]}).",
                lambda rp=rp, j=j, num=num, word=word: figure_model_joint(
                    rp, j, f"Figure 4.{num} — {word} model, case 3: master and slave "
                           f"{theta_label(j)}")))

    def joints(key: str, which: str) -> Callable[[], Figure]:
        outc = o[key]
        tr = outc.result.trace
        t = tr.time
        head = case_title(key) + failed_note(outc)
        if which == "master":
            name = outc.result.scene.master.params.name
            return lambda: figure_joints(t, first_sim(tr.theta_master), f"{num_of[key, which]} — "
                                         f"{head}: master ({name}) joint angles")
        if which == "slave":
            name = outc.result.scene.slave.params.name
            return lambda: figure_joints(
                t, first_sim(tr.theta_slave), f"{num_of[key, which]} — {head}: slave ({name}) "
                "joint angles", reference=first_sim(tr.theta_ref),
                reference_label="reference (slave IK of the master tip)", label="slave")
        return lambda: figure_joints(
            t, first_sim(tr.theta_ref) - first_sim(tr.theta_slave),
            f"{num_of[key, which]} — {head}: tracking errors "
            r"$e = \theta_\mathrm{ref} - \theta_\mathrm{slave}$", symbol="e")

    num_of = {("2", "master"): "Figure 5.2", ("2", "slave"): "Figure 5.3",
              ("2", "error"): "Figure 5.4", ("3", "slave"): "Figure 5.9",
              ("3", "error"): "Figure 5.10", ("4", "slave"): "Figure 5.12",
              ("4", "error"): "Figure 5.13"}
    files = {("2", "master"): "fig5_2.png", ("2", "slave"): "fig5_3.png",
             ("2", "error"): "fig5_4.png", ("3", "slave"): "fig5_9.png",
             ("3", "error"): "fig5_10.png", ("4", "slave"): "fig5_12.png",
             ("4", "error"): "fig5_13.png"}

    master_name = o["2"].result.scene.master.params.name
    slave_name = o["2"].result.scene.slave.params.name

    def case_caption(key: str, which: str) -> str:
        cs = data.cases["cases"][key]
        rel = cs["relative_tracking_error"]
        rel_s = ", ".join("n/a" if r is None else f"{100 * r:.3g} %" for r in rel)
        fail = "" if cs["failure"] is None else f" **The run failed: {cs['failure']}.**"
        if which == "master":
            return ("The trainer's device tracing the curve of 39 spheres (Figure 5.1). The "
                    f"master is a {master_name}, the slave a {slave_name}, so the slave's "
                    "reference is its own inverse kinematics of the master's tip, not these "
                    f"angles.{fail}")
        if which == "slave":
            return (f"The slave's joint angles (wide, solid) and its reference (dashed, on top: "
                    f"they coincide to within a few mrad, Figure {num_of[key, 'error'][7:]}), "
                    f"{case_title(key)}. Relative tracking error θ1..θ3: {rel_s} "
                    f"(thesis: {THESIS_CASE_CLAIMS[key]}).{fail}")
        texture = f" {texture_caption(error_texture(o[key].result))}" if key in ("3", "4") else ""
        return (f"e = θ_ref − θ_slave (5.4), {case_title(key)}. RMS tip error "
                f"{number(cs['rms_tip_error_mm'], '.3g')} mm, maximum "
                f"{number(cs['max_tip_error_mm'], '.3g')} mm; "
                f"relative tracking error θ1..θ3: {rel_s} (thesis: {THESIS_CASE_CLAIMS[key]})."
                f"{texture}{fail}")

    for key, which in (("2", "master"), ("2", "slave"), ("2", "error")):
        specs.append(FigureSpec(files[key, which], num_of[key, which], "case2",
                                case_caption(key, which), joints(key, which)))
    tr3 = c3.result.trace
    if tr3.rls_coefficients is not None:
        specs.append(FigureSpec(
            "fig5_6-8.png", "Figures 5.6–5.8", "case3",
            "The three filters' coefficients in the MuJoCo run of case 3 (the thesis gives one "
            "figure per filter; here one row each). Compare Figure 4.18, the same filters on "
            "the closed-form plant. " + coefficient_change(first_sim(tr3.rls_coefficients)),
            lambda: figure_rls(tr3.time, first_sim(tr3.rls_coefficients),
                               "Figures 5.6–5.8 — RLS filter coefficients, MuJoCo, "
                               + case_title("3") + failed_note(c3))))
    for key, which in (("3", "slave"), ("3", "error")):
        specs.append(FigureSpec(files[key, which], num_of[key, which], "case3",
                                case_caption(key, which), joints(key, which)))
    for key, which in (("4", "slave"), ("4", "error")):
        specs.append(FigureSpec(files[key, which], num_of[key, which], "case4",
                                case_caption(key, which), joints(key, which)))
    red = data.cases["reductions"]

    def mean_red(name: str) -> str:
        v = red.get(name, {}).get("mean_relative_tracking_error")
        return "n/a" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"

    specs.append(FigureSpec(
        "fig5_14.png", "Figure 5.14", "results",
        "Relative tracking error RMS(θ_ref − θ_slave)/RMS(θ_ref) per joint (the thesis's "
        "pointwise (5.5) blows up where θ crosses zero) for cases 2-4, log scale. The thesis "
        "prints no absolute values, only reductions: hatched bars apply them to our case 2 "
        "(case 3 at 40 %, case 4 at 40 % × 80 % of it); panel (d) sets the reductions side by "
        f"side. Ours, mean over joints: case 3 vs 2 {mean_red('3_vs_2')} (thesis ~60 %), case 4 "
        f"vs 3 {mean_red('4_vs_3')} (thesis ~20 %).",
        lambda: figure_relative_errors(data.cases["cases"],
                                       "Figure 5.14 — relative tracking error per joint and "
                                       "case")))
    if data.zwidth:
        specs.append(FigureSpec(
            "zwidth.png", "Z-width atlas", "zwidth",
            "Which virtual walls each device renders passively, stably or not (a coarse grid; "
            "`telehaptic zwidth` draws the full one). " + atlas.caption(data.zwidth),
            lambda: atlas.atlas_figure(data.zwidth)))
    if data.study is not None:
        st = data.study
        red = st["reductions_percent"]
        ours = "; ".join(f"{g}: tube {shorter_or_longer(red[g]['tube'])}, field "
                         f"{shorter_or_longer(red[g]['field'])}" for g in red)
        t1, t2 = st["thesis_reductions_percent"]
        specs.append(FigureSpec(
            "fig5_15.png", "Figure 5.15", "study",
            f"{_study_population(st)} Left: the mean time to complete ± its spread over "
            "users per group and condition (a user not done is counted at the limit); "
            "right: how much shorter the mean time is than on the spheres alone, ours beside "
            f"the thesis's (its tube against its spheres, {t1:g} % and {t2:g} % for its two "
            f"groups; it prints no absolute times). Ours, against the spheres: {ours}.",
            lambda: figure_study(st["summary"], red, tuple(st["thesis_reductions_percent"]))))
    return specs


def _study_population(st: dict[str, Any]) -> str:
    """Who the report's study ran, in words."""
    n = st["users_per_group"]
    seeds = ", ".join(f"{v[0]}-{v[-1]}" if len(v) > 1 else f"{v[0]}"
                      for v in st["seeds"].values())
    return (f"The simulated study of Section 5.4 (`studies/study.py`) with {n} "
            f"user{'s' * (n != 1)} "
            f"per group (seeds {seeds}), "
            f"censored at {st['time_limit_s']:g} s, on the thesis's cubic: a small population "
            "that keeps the report fast, and every study number here is from it "
            "(`telehaptic study --users 8` runs the thesis's 3 + 5 per group).")


# --- writing -------------------------------------------------------------------------------

SECTIONS = (
    ("chapter3", "Chapter 3 — the open-loop device (Sections 3.9-3.11)"),
    ("chapter4", "Chapter 4 — the RLS filters on the closed-form models (Sections 4.10-4.12)"),
    ("case2", "Chapter 5, case 2 — spheres, no compensation (Section 5.2.2)"),
    ("case3", "Chapter 5, case 3 — spheres with the RLS filters (Section 5.2.3)"),
    ("case4", "Chapter 5, case 4 — the tube of tori with the RLS filters (Section 5.2.4)"),
    ("results", "Chapter 5 — error minimisation results (Section 5.3)"),
    ("zwidth", "Beyond the thesis — the Z-width atlas (Colgate & Schenkel 1997)"),
    ("study", "Section 5.4 — the user study with simulated trainees (Figure 5.15)"),
)


def render_markdown(data: ReportData, specs: Sequence[FigureSpec]) -> str:
    """report.md: the figures with captions, section by section, and the tables."""
    s = data.settings
    scene = data.outcomes["2"].result.scene
    ol_len = ("each run's own length (10 s, the thesis's; 30 s from near the equilibrium)"
              if s.open_loop_duration is None else f"{s.open_loop_duration:g} s")
    out = [
        "# The thesis's figures, from our runs",
        "",
        f"telehaptic-mj {__version__}. Cases {', '.join(CASE_KEYS)}: {s.duration:g} s each "
        f"at trainer speed {s.speed:g} (the thesis's: 12 s, speed 1, one pass over the "
        f"curve), trainee seed {s.seed}, thesis's curves (39 spheres, 60 tori); "
        f"master {scene.master.params.name}, slave {scene.slave.params.name}; open-loop runs "
        f"({PHANTOM_15.name}): {ol_len}. Errors are "
        "e = θ_ref − θ_slave, θ_ref being the slave's inverse kinematics of the master's tip; "
        "relative tracking errors are RMS(e)/RMS(θ_ref) per joint. The numbers are in "
        "[report.json](report.json).",
        "",
    ]
    tables = {
        "chapter3": [("Chapter 3: thesis (as printed) vs ours",
                      markdown_table(("quantity", "thesis (printed)", "ours", "note"),
                                     chapter3_rows(data)))],
        "chapter4": [("Closed-form replays of case 3 vs MuJoCo",
                      markdown_table(MODEL_HEADER, model_rows(data)))],
        "case3": [("Final filter coefficients (MuJoCo)",
                   markdown_table(RLS_HEADER, rls_rows(data)))],
        "results": [("The cases (MuJoCo; 3ff: case 3 with a non-adaptive feed-forward of the "
                     "measured environment torque instead of RLS)",
                     markdown_table(CASE_HEADER, case_rows(data))),
                    ("Reductions of the relative tracking error, thesis vs ours",
                     markdown_table(REDUCTION_HEADER, reduction_rows(data)))],
    }
    if data.study is not None:
        tables["study"] = [(f"The simulated study, {data.study['users_per_group']} users per "
                            "group (mean ± std over users), thesis vs ours",
                            markdown_table(STUDY_HEADER, study_rows(data)))]
    for key, heading in SECTIONS:
        if key == "study" and data.study is None:
            continue
        out += [f"## {heading}", ""]
        for spec in (sp for sp in specs if sp.section == key):
            out += [f"![{spec.label}]({spec.filename})", "", f"*{spec.label}.* {spec.caption} "
                    f"(Vector: [{Path(spec.filename).with_suffix('.pdf').name}]"
                    f"({Path(spec.filename).with_suffix('.pdf').name}).)",
                    ""]
        for title, table in tables.get(key, []):
            out += [f"### {title}", "", table, ""]
    return "\n".join(out)


def _json_data(data: ReportData) -> dict[str, Any]:
    return {
        "telehaptic_mj": __version__,
        "settings": dataclasses.asdict(data.settings),
        "chapter3": data.chapter3,
        "cases": data.cases,
        "models": {
            plant: {"relative_tracking_error":
                    relative_tracking_error(rp.theta_ref, rp.theta_slave)[0].tolist()}
            for plant, rp in data.replays.items()
        },
        "timings_s": data.timings,
        **({"zwidth": atlas.atlas_json(data.zwidth)} if data.zwidth else {}),
        **({"study": data.study} if data.study is not None else {}),
    }


def write_report(out_dir: str | Path, data: ReportData, progress: Progress | None = None
                 ) -> list[Path]:
    """Draw and write every figure, then report.json, then report.md; return the paths.

    report.json holds the numbers, report.md the figures, captions and tables; it is written
    last, so report.md never links a file that is not there.

    Each file goes through a temporary name and a rename (:mod:`telehaptic_mj.io`), and
    report.md is written only once every figure it links is in place: if drawing fails,
    the previous report.md (if any) is left as it was.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tick = progress or (lambda label, done, total: None)
    specs = figure_specs(data)
    start = time.perf_counter()
    paths = []
    with styled():
        for i, spec in enumerate(specs):
            tick(padded("figures"), i, len(specs))
            fig = spec.draw()
            paths.append(atomic_write_bytes(out / spec.filename, png_bytes(fig)))
            paths.append(atomic_write_bytes((out / spec.filename).with_suffix(".pdf"),
                                            pdf_bytes(fig)))
    tick(padded("figures"), len(specs), len(specs))
    data.timings["figures"] = time.perf_counter() - start
    paths.append(atomic_write_json(out / "report.json", _json_data(data)))
    text = render_markdown(data, specs)
    paths.append(atomic_write_bytes(out / "report.md", text.encode("utf-8")))
    return paths


