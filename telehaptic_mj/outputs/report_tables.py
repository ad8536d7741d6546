"""report.md's tables: each a header and rows drawn from
:class:`telehaptic_mj.experiments.report.ReportData`, and :func:`markdown_table`, which lays
them out."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from telehaptic_mj.devices import analysis
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.metrics import relative_tracking_error
from telehaptic_mj.experiments.report import ReportData
from telehaptic_mj.outputs.figures import (
    THESIS_REDUCTIONS,
    case_title,
    joint_reductions,
    relative_errors,
)
from telehaptic_mj.outputs.text import number, percent, shorter_or_longer
from telehaptic_mj.studies.plants import PLANTS

THESIS_CASE_CLAIMS = {
    "1": "almost zero tracking error (5.2.1)",
    "2": "very large tracking errors (Fig. 5.4)",
    "3": "~60 % below case 2 (5.3)",
    "4": "~20 % below case 3 (5.3)",
    "3ff": "not in the thesis",
}
THESIS_MODEL_CLAIMS = {
    "linear": "almost zero error (4.11, 4.13)",
    "nonlinear": "small, acceptable errors (4.12, 4.13)",
}

def _cell(text: Any) -> str:
    """A markdown table cell: pipes escaped, no line breaks."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def chapter3_rows(data: ReportData) -> list[tuple[str, str, str, str]]:
    """:func:`telehaptic_mj.devices.analysis.chapter3_table` of the report's data."""
    return analysis.chapter3_table(PHANTOM_15, data.chapter3)


def case_rows(data: ReportData) -> list[list[str]]:
    """Per case: relative error per joint and mean [%], tip error [mm], contact [%],
    largest |tau| / limit, and what the thesis says."""
    rows = []
    for key, c in data.cases["cases"].items():
        rel = c["relative_tracking_error"]
        vals = [np.nan if r is None else r for r in rel]
        status = "" if c["status"] == "ok" else f" ({c['status'].upper()})"
        rows.append([
            key, c["title"] + status, *(percent(r) for r in vals), percent(float(np.mean(vals))),
            number(c["rms_tip_error_mm"], ".3g"), number(c["max_tip_error_mm"], ".3g"),
            f"{percent(c['contact_fraction'])} / {percent(c['slave_contact_fraction'])}",
            number(c["max_torque_ratio"], ".2f"), THESIS_CASE_CLAIMS.get(key, "-"),
        ])
    return rows


CASE_HEADER = ("case", "", "rel. error θ1 [%]", "θ2 [%]", "θ3 [%]", "mean [%]",
               "RMS tip error [mm]", "max tip error [mm]", "contact master / slave [%]",
               "max abs(τ)/limit", "thesis")


def reduction_rows(data: ReportData) -> list[list[str]]:
    """Per comparison: the thesis's reduction, ours of the mean relative error, per joint,
    and of the RMS tip error."""
    t32, t43 = THESIS_REDUCTIONS["3_vs_2"], THESIS_REDUCTIONS["4_vs_3"]
    thesis = {"3_vs_2": f"~{100 * t32:.0f} %", "4_vs_3": f"~{100 * t43:.0f} %",
              "4_vs_2": f"~{100 * (1 - (1 - t32) * (1 - t43)):.0f} % (implied)"}
    rows = []
    cases = data.cases["cases"]
    for name, r in data.cases["reductions"].items():
        after, before = name.split("_vs_")
        per = joint_reductions(cases, after, before)
        rows.append([f"case {after} vs case {before}", thesis.get(name, "-"),
                     percent(r["mean_relative_tracking_error"], ".1f") + " %",
                     ", ".join(percent(v, ".1f") for v in per[:3]),
                     percent(r["rms_tip_error"], ".1f") + " %"])
    return rows


REDUCTION_HEADER = ("reduction 1 − after/before", "thesis (relative error)",
                    "ours: mean rel. error", "ours: θ1, θ2, θ3 [%]", "ours: RMS tip error")


def model_rows(data: ReportData) -> list[list[str]]:
    """Relative tracking error of the two closed-form replays of case 3 beside MuJoCo's
    cases 2 and 3."""
    rows = []
    cases = data.cases["cases"]
    base = relative_errors(cases["2"])
    for plant in PLANTS:
        rp = data.replays[plant]
        rel = relative_tracking_error(rp.theta_ref, rp.theta_slave)[0]
        rows.append([f"{plant} closed-form slave, case 3", *(percent(v) for v in rel),
                     percent(float(rel.mean() / base.mean())) + " %",
                     THESIS_MODEL_CLAIMS[plant]])
    for key in ("3", "2"):
        rel = relative_errors(cases[key])
        rows.append([f"MuJoCo, {case_title(key)}", *(percent(v) for v in rel),
                     percent(float(rel.mean() / base.mean())) + " %", "-"])
    return rows


MODEL_HEADER = ("slave", "rel. error θ1 [%]", "θ2 [%]", "θ3 [%]", "mean, of case 2's",
                "thesis")


def rls_rows(data: ReportData) -> list[list[str]]:
    """Final [a1, a2, b1, b2] of each filter in cases 3 and 4 (MuJoCo)."""
    rows = []
    for key in ("3", "4"):
        coef = data.cases["cases"][key].get("rls_coefficients")
        if coef is None:
            continue
        for j, (a1, a2, b1, b2) in enumerate(coef["per_joint"]):
            rows.append([f"case {key}", f"filter {j + 1} (θ{j + 1})", f"{a1:.6f}", f"{a2:.6f}",
                         f"{1e6 * b1:.4g}", f"{1e6 * b2:.4g}"])
    return rows


RLS_HEADER = ("run", "filter", "a1", "a2", "b1 [µrad/(N m)]", "b2 [µrad/(N m)]")





def _pm(s: dict[str, float], key: str, fmt: str) -> str:
    return f"{s[key + '_mean']:{fmt}} ± {s[key + '_std']:{fmt}}"


def study_rows(data: ReportData) -> list[list[str]]:
    """Per group and condition of the simulated study: completion, time, losses, time
    lost, RMS deviation, DTW shape error (mean ± std over users), the time against the
    spheres, and the thesis's (its tube against its spheres, Figure 5.15)."""
    if data.study is None:
        return []
    st = data.study
    thesis = st["thesis_reductions_percent"]
    both = " / ".join(f"{t:g} %" for t in thesis)
    rows = []
    for group, by_cond in st["summary"].items():
        for cond, s in by_cond.items():
            red = st["reductions_percent"][group].get(cond)
            ours = "" if red is None else shorter_or_longer(red)
            rows.append([group, cond, f"{100 * s['completed']:.0f} %", _pm(s, "time", ".1f"),
                         _pm(s, "losses", ".1f"), _pm(s, "loss_time", ".1f"),
                         _pm(s, "rms_deviation", ".2f"), _pm(s, "dtw", ".2f"), ours,
                         f"{both} shorter (its two groups)" if cond == "tube" else "-"])
    return rows


STUDY_HEADER = ("group", "condition", "completed", "time [s]", "losses", "time lost [s]",
                "RMS deviation [mm]", "DTW [mm]", "ours: time vs spheres",
                "thesis: time vs spheres")
