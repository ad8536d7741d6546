"""The figures of the report, drawn with matplotlib's object API on the Agg canvas (no
pyplot, no global backend switch).

* :data:`STYLE` and the colours — the one look of every figure;
* :func:`figure_open_loop` (Figures 3.10, 3.11), :func:`figure_rls` (4.18, 5.6-5.8),
  :func:`figure_joints` (5.2-5.4, 5.9-5.13), :func:`figure_model_joint` (4.19-4.24),
  :func:`figure_relative_errors` (5.14), :func:`figure_tip_errors` (the cases side by side);
* :func:`png_bytes`, :func:`pdf_bytes` — a figure as PNG (200 dpi) and as PDF (vector).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import ScalarFormatter

from telehaptic_mj.devices import openloop
from telehaptic_mj.engine.metrics import reduction, tip_error
from telehaptic_mj.experiments.cases import CASES
from telehaptic_mj.experiments.experiment import CaseOutcome
from telehaptic_mj.studies.plants import ReplayTrace

THESIS_REDUCTIONS = {"3_vs_2": 0.60, "4_vs_3": 0.20}
"""Section 5.3: case 3 cuts the relative tracking error by "almost 60 %" against case 2,
case 4 by "20 % more" against case 3. The thesis prints no absolute values."""
DPI = 200
"""[dpi] The PNGs' resolution, print quality (an 8 in wide figure is 1600 px)."""
SCREEN_DPI = 110
"""[dpi] The figures' scale while they are laid out (fonts keep their size in points)."""
STYLE: dict[str, Any] = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "figure.titlesize": 11.0,
    "figure.titleweight": "bold",
    "legend.fontsize": 8.0,
    "legend.framealpha": 0.85,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "figure.dpi": SCREEN_DPI,
    "savefig.dpi": DPI,
    "axes.formatter.useoffset": False,
    "axes.formatter.limits": (-4, 5),
}
"""The one style of every figure (matplotlib rcParams, applied per figure)."""
JOINT_COLORS = ("#1f5fa8", "#c8452c", "#2e8b3a")
"""theta1, theta2, theta3."""
MODEL_COLORS = {"closed form": "#1f5fa8", "MuJoCo": "#c8452c"}
REFERENCE = {"color": "0.35", "linestyle": "--", "linewidth": 1.0}
"""Reference lines (the master's trajectory, a target pose)."""
REFERENCE_ON_TOP = {"color": "0.05", "linestyle": (0, (4, 3)), "linewidth": 0.9, "zorder": 3}
"""A reference that the response lies on: dashed, dark and thin, drawn above the response
(:data:`RESPONSE_UNDER`), so both stay visible where they coincide."""
RESPONSE_UNDER = {"linewidth": 2.2, "alpha": 0.85, "zorder": 2}
"""A response drawn under its reference: wide enough to show round the dashes."""
COEFFICIENT_COLORS = {"b1": "#7b3294", "b2": "#e08214"}
"""b1 and b2 of the RLS filters: colours no joint uses (the rows are filters of joints)."""
THESIS_BAR = {"facecolor": "white", "edgecolor": "0.3", "hatch": "///", "linewidth": 0.8}
"""Bars that show the thesis's numbers."""
_SUB = "\u2081\u2082\u2083"  # subscripts 1-3 for plain-text labels


# --- style and units -----------------------------------------------------------------------


def angle_unit(values: np.ndarray | Sequence[float]) -> tuple[float, str]:
    """(scale, unit) that shows angles [rad] as numbers between ~0.5 and ~500.

    rad from 0.5 rad up, mrad from 0.5 mrad, µrad below; non-finite values are ignored.
    One call per figure, so every panel of a figure shares its unit.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    peak = float(np.abs(v).max()) if v.size else 0.0
    if peak >= 0.5:
        return 1.0, "rad"
    if peak >= 0.5e-3:
        return 1e3, "mrad"
    return 1e6, "\u00b5rad"


def new_figure(width: float, height: float) -> Figure:
    """A figure on the Agg canvas in :data:`STYLE` (call inside :func:`styled`)."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def styled() -> Any:
    """Context in which figures are created and saved with :data:`STYLE`."""
    return matplotlib.rc_context(STYLE)


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG, at :data:`DPI`."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def pdf_bytes(fig: Figure) -> bytes:
    """The figure as PDF (vector; no creation date, so the same figure gives the same bytes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="pdf", metadata={"CreationDate": None})
    return buf.getvalue()


def theta_label(j: int) -> str:
    return rf"$\theta_{j + 1}$"


def first_sim(a: np.ndarray) -> np.ndarray:
    """The first simulation of a (n_steps, n_sim, ...) array."""
    return a[:, 0]


def case_title(key: str) -> str:
    return f"case {key} ({CASES[key].title})"


def failed_note(outcome: CaseOutcome) -> str:
    f = outcome.result.failure
    return "" if f is None else f" — FAILED: {f}"


# --- figure builders -----------------------------------------------------------------------


def figure_open_loop(res: openloop.OpenLoopResult, title: str) -> Figure:
    """theta1..3 against time, closed form (left) and MuJoCo (right), one row per joint.

    Rows share their y-axis so the two models compare at a glance; a dotted line marks
    where they part by 0.01 rad, a dashed one the pose a damped run should settle at.
    """
    fig = new_figure(10.0, 7.0)
    axes = fig.subplots(3, 2, sharex=True, sharey="row", squeeze=False)
    parted = res.divergence_time()
    runs = (("closed form", res.t_cf, res.theta_cf), ("MuJoCo", res.t, res.theta_mj))
    for col, (name, t, th) in enumerate(runs):
        for j in range(3):
            ax = axes[j, col]
            ax.plot(t, th[:, j], color=MODEL_COLORS[name], label=name)
            if res.target is not None and j > 0:
                ax.axhline(res.target[j - 1], **REFERENCE, label="steady pose (computed)")
            if parted is not None:
                ax.axvline(parted, color="0.5", linestyle=":", linewidth=1.0,
                           label=f"models part by 0.01 rad ({parted:.2f} s)")
            if col == 0:
                ax.set_ylabel(f"{theta_label(j)} [rad]")
        axes[0, col].set_title(name)
        axes[-1, col].set_xlabel("time [s]")
        if t[-1] < res.t[-1]:
            axes[0, col].set_title(f"{name} (stopped at {t[-1]:.2f} s: step-size limit)")
    for ax in axes[0]:
        ax.legend(loc="best")
    if res.target is not None:
        for ax in axes[1]:
            ax.legend(handles=ax.get_lines()[1:2], loc="best")
    axes[0, 0].set_xlim(0.0, float(res.t[-1]))
    fig.suptitle(title)
    return fig


def figure_rls(t: np.ndarray, coefficients: np.ndarray, title: str) -> Figure:
    """The filters' coefficients [a1, a2, b1, b2] against time, ``coefficients`` (n, 3, 4),
    drawn as their deviation from the prior (the start values, stated in each row's
    label), each panel on its own scale: the coefficients move by parts in 1e3 or less of
    their size, which drawn as values are flat lines.

    One row per filter (joint); a1 and a2 (dimensionless) on their own axes, b1 and b2
    together in µrad/(N m). A filter that does not move at all says so in its panels.
    """
    fig = new_figure(11.0, 7.5)
    axes = fig.subplots(3, 3, sharex=True, squeeze=False)
    for j in range(3):
        c = coefficients[:, j]
        d = c - c[0]
        a1, a2, b1, b2 = c[0]
        axes[j, 0].plot(t, d[:, 0], color=JOINT_COLORS[j])
        axes[j, 0].set_ylabel(f"filter {j + 1} ({theta_label(j)})\n"
                              f"$a_1 - ({a1:.4g})$ [1]")
        axes[j, 1].plot(t, d[:, 1], color=JOINT_COLORS[j])
        axes[j, 1].set_ylabel(f"$a_2 - ({a2:.4g})$ [1]")
        axes[j, 2].plot(t, 1e6 * d[:, 2], color=COEFFICIENT_COLORS["b1"],
                        label=f"$b_1 - ({1e6 * b1:.3g})$")
        axes[j, 2].plot(t, 1e6 * d[:, 3], color=COEFFICIENT_COLORS["b2"], linestyle="--",
                        label=f"$b_2 - ({1e6 * b2:.3g})$")
        axes[j, 2].set_ylabel("[\u00b5rad/(N m)]")
        axes[j, 2].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
        if not np.any(d):
            for ax in axes[j]:
                ax.text(0.5, 0.5, "no change from the prior", transform=ax.transAxes,
                        ha="center", va="center", color="0.35")
        for ax in axes[j, :2]:
            fmt = ScalarFormatter(useOffset=False)
            fmt.set_powerlimits((-3, 3))
            ax.yaxis.set_major_formatter(fmt)
    axes[0, 0].set_title("$a_1$ (denominator) − prior")
    axes[0, 1].set_title("$a_2$ (denominator) − prior")
    axes[0, 2].set_title("$b_1$, $b_2$ (numerator) − prior")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(title)
    return fig


def figure_joints(
    t: np.ndarray,
    theta: np.ndarray,
    title: str,
    symbol: str = r"\theta",
    reference: np.ndarray | None = None,
    reference_label: str = "",
    label: str = "",
) -> Figure:
    """Three stacked panels of (n, 3) angles [rad] against time, in one unit chosen for
    the figure; ``reference`` (n, 3) is drawn dashed on top of the angles (which are drawn
    wide beneath it), so it stays visible where they coincide."""
    scale, unit = angle_unit(theta if reference is None else np.concatenate([theta, reference]))
    fig = new_figure(8.0, 6.5)
    axes = fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        if reference is not None:
            ax.plot(t, scale * theta[:, j], color=JOINT_COLORS[j], label=label or None,
                    **RESPONSE_UNDER)
            ax.plot(t, scale * reference[:, j], **REFERENCE_ON_TOP, label=reference_label)
        else:
            ax.plot(t, scale * theta[:, j], color=JOINT_COLORS[j], label=label or None)
        ax.set_ylabel(f"${symbol}_{j + 1}$ [{unit}]")
        if reference is not None and j == 0:
            ax.legend(loc="best")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(title)
    return fig


def figure_model_joint(rp: ReplayTrace, j: int, title: str) -> Figure:
    """One joint of a replay as the thesis's panels: (a) master trajectory (the reference),
    (b) the model slave's with the reference dashed on top (they coincide to the eye),
    (c) their difference, on its own scale."""
    t = rp.time
    ref, sl = first_sim(rp.theta_ref)[:, j], first_sim(rp.theta_slave)[:, j]
    err = ref - sl
    s_ang, u_ang = angle_unit(np.concatenate([ref, sl]))
    s_err, u_err = angle_unit(err)
    fig = new_figure(8.0, 6.5)
    axes = fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0]
    axes[0].plot(t, s_ang * ref, color="0.25")
    axes[0].set_ylabel(f"{theta_label(j)} master [{u_ang}]")
    axes[0].set_title("(a) master trajectory (reference)", loc="left")
    axes[1].plot(t, s_ang * sl, color=JOINT_COLORS[j], label="slave", **RESPONSE_UNDER)
    axes[1].plot(t, s_ang * ref, **REFERENCE_ON_TOP, label="reference (a)")
    axes[1].set_ylabel(f"{theta_label(j)} slave [{u_ang}]")
    axes[1].set_title("(b) slave trajectory, reference dashed on top", loc="left")
    axes[1].legend(loc="best")
    axes[2].plot(t, s_err * err, color=JOINT_COLORS[j])
    axes[2].set_ylabel(f"$e_{j + 1}$ [{u_err}]")
    axes[2].set_title(f"(c) error $e_{j + 1}$ = master − slave", loc="left")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(title)
    return fig


def relative_errors(summary: dict[str, Any]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in summary["relative_tracking_error"]])


def joint_reductions(cases: dict[str, Any], after: str, before: str) -> np.ndarray:
    """1 - e_after / e_before of the relative tracking error per joint and their mean,
    shape (4,) [1] (the mean's is of the joint means, as ``telehaptic run`` reports)."""
    a, b = relative_errors(cases[after]), relative_errors(cases[before])
    per_joint = [reduction(float(b[j]), float(a[j])) for j in range(3)]
    return np.array([*per_joint, reduction(float(b.mean()), float(a.mean()))])


def _bar_label(ax: Any, x: float, v: float, text: str) -> None:
    ax.annotate(text, (x, v), ha="center", va="bottom", fontsize=7, xytext=(0, 1),
                textcoords="offset points")


def figure_relative_errors(cases: dict[str, Any], title: str) -> Figure:
    """Relative tracking error per joint for cases 2-4 (log scale; ours solid in the joint's
    colour, the thesis's reductions applied to our case 2 hatched), and the reductions."""
    keys = ("2", "3", "4")
    rel = {k: 100.0 * relative_errors(cases[k]) for k in keys}
    implied = {"3": 1.0 - THESIS_REDUCTIONS["3_vs_2"]}
    implied["4"] = implied["3"] * (1.0 - THESIS_REDUCTIONS["4_vs_3"])
    fig = new_figure(14.0, 5.0)
    axes = fig.subplots(1, 4, squeeze=False, width_ratios=(1.0, 1.0, 1.0, 1.35))[0]
    width = 0.38
    for j in range(3):
        ax = axes[j]
        shown = []
        for i, k in enumerate(keys):
            v = rel[k][j]
            x = i - width / 2 if k in implied else i
            if np.isfinite(v) and v > 0:
                ax.bar(x, v, width, color=JOINT_COLORS[j])
                _bar_label(ax, x, v, f"{v:.3g}")
                shown.append(v)
            w = rel["2"][j] * implied[k] if k in implied else np.nan
            if np.isfinite(w) and w > 0:
                ax.bar(i + width / 2, w, width, **THESIS_BAR)
                _bar_label(ax, i + width / 2, w, f"{w:.3g}")
                shown.append(w)
        ax.set_yscale("log")
        if shown:
            # Room below the smallest bar (log bars start at the axis) and above for labels.
            ax.set_ylim(min(shown) / 4.0, max(shown) * 4.0)
        ax.set_xticks(range(len(keys)), [f"case {k}" for k in keys])
        ax.set_ylabel(f"relative tracking error of {theta_label(j)} [%]")
        ax.set_title(f"({'abc'[j]}) {theta_label(j)}")
        ax.grid(axis="x", visible=False)
    ax = axes[3]
    groups = (("3", "2"), ("4", "3"))
    w = 0.16
    for g, (after, before) in enumerate(groups):
        thesis = 100.0 * THESIS_REDUCTIONS[f"{after}_vs_{before}"]
        ax.bar(g - 2 * w, thesis, w, **THESIS_BAR)
        _bar_label(ax, g - 2 * w, thesis, f"~{thesis:.0f}")
        ours = 100.0 * joint_reductions(cases, after, before)
        for i, v in enumerate(ours):
            x = g + (i - 1) * w
            if np.isfinite(v):
                ax.bar(x, v, w, color=JOINT_COLORS[i] if i < 3 else "0.2")
                _bar_label(ax, x, max(v, 0.0), f"{v:.0f}")
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    ax.set_xticks(range(len(groups)), [f"case {a} vs {b}" for a, b in groups])
    ax.set_ylabel("reduction of the relative tracking error [%]")
    ax.set_title("(d) reductions, 1 − after/before")
    ax.grid(axis="x", visible=False)
    ax.set_ylim(min(0.0, ax.get_ylim()[0]), 110.0)
    handles = [Patch(color=JOINT_COLORS[j], label=f"ours, {theta_label(j)}") for j in range(3)]
    handles += [Patch(color="0.2", label="ours, mean over joints"),
                Patch(**THESIS_BAR, label="thesis (Section 5.3); in (a)-(c) its reductions "
                                          "applied to our case 2")]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles))
    fig.suptitle(title)
    return fig


CASE_COLORS = {"1": "0.45", "2": "#c8452c", "3": "#1f5fa8", "4": "#2e8b3a", "3ff": "#7b3294"}
"""One colour per case in :func:`figure_tip_errors` (others: matplotlib's cycle)."""


def figure_tip_errors(outcomes: Sequence[CaseOutcome], title: str) -> Figure:
    """The tip error |tip_master - tip_slave| [mm] of each case against time (one line per
    case, first simulation), with each case's RMS in its legend entry."""
    fig = new_figure(9.0, 4.2)
    ax = fig.subplots()
    peak = 0.0
    for o in outcomes:
        tr = o.result.trace
        n = tr.steps_done
        err = 1e3 * tip_error(first_sim(tr.tip_master[:n]), first_sim(tr.tip_slave[:n]))
        rms = float(np.sqrt(np.mean(err**2))) if n else float("nan")
        peak = max(peak, float(np.nanmax(err, initial=0.0)))
        ax.plot(tr.time[:n], err, color=CASE_COLORS.get(o.key), linewidth=1.0,
                label=f"{case_title(o.key)}: RMS {rms:.3g} mm{failed_note(o)}")
    ax.set_ylim(0.0, 1.4 * peak if peak > 0 else 1.0)  # room for the legend above the lines
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip error |tip$_m$ − tip$_s$| [mm]")
    ax.legend(loc="upper left", ncols=2)
    fig.suptitle(title)
    return fig
