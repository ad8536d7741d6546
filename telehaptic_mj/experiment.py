"""Running cases and collecting their results: what ``telehaptic run`` does, minus the I/O."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from telehaptic_mj import __version__
from telehaptic_mj.cases import CASES, case_config
from telehaptic_mj.curves import Curve
from telehaptic_mj.loop import RunResult, TelehapticLoop
from telehaptic_mj.metrics import case_metrics, reduction, summarize

# (after, before) pairs whose relative reductions the tables report.
REDUCTIONS = (("3", "2"), ("4", "3"), ("4", "2"), ("3ff", "2"), ("3", "3ff"))


@dataclass
class CaseOutcome:
    key: str
    result: RunResult
    summary: dict[str, Any]

    @property
    def failed(self) -> bool:
        return self.result.failure is not None


def run_cases(
    keys: Sequence[str],
    curves: tuple[Curve, Curve] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    **overrides: Any,
) -> list[CaseOutcome]:
    """Run the cases in order; a case that goes unstable is kept, marked failed."""
    out = []
    for key in keys:
        config = case_config(key, curves, **overrides)
        loop = TelehapticLoop(config)
        cb = None if progress is None else (lambda i, n, k=key: progress(f"case {k}", i, n))
        result = loop.run(cb)
        out.append(CaseOutcome(key, result, summarize(case_metrics(result))))
    return out


def reductions(outcomes: Sequence[CaseOutcome]) -> dict[str, dict[str, float]]:
    """Relative reductions between cases (1 - after/before) of the headline errors."""
    # A failed case's metrics describe a truncated run: no reduction is computed from it.
    by_key = {o.key: o.summary for o in outcomes if not o.failed}
    out = {}
    for after, before in REDUCTIONS:
        if after in by_key and before in by_key:
            a, b = by_key[after], by_key[before]
            out[f"{after}_vs_{before}"] = {
                "mean_relative_tracking_error": reduction(
                    sum(b["relative_tracking_error"]) / 3, sum(a["relative_tracking_error"]) / 3
                ),
                "rms_tip_error": reduction(b["rms_tip_error_mm"], a["rms_tip_error_mm"]),
            }
    return out


def _settings(outcome: CaseOutcome) -> dict[str, Any]:
    c = outcome.result.config
    return {
        "duration_s": c.duration,
        "seeds": list(c.seeds),
        "contact": dataclasses.asdict(c.contact),
        "coupling": dataclasses.asdict(c.gains),
        "rls": dataclasses.asdict(c.rls),
        "trainer": dataclasses.asdict(c.trainer),
        "trainee": dataclasses.asdict(c.trainee),
        "trainee_behaviour": dataclasses.asdict(c.behaviour),
        "press_depth_m": c.press_depth,
    }


def report_dict(outcomes: Sequence[CaseOutcome]) -> dict[str, Any]:
    """The JSON document of ``telehaptic run``."""
    cases = {}
    for o in outcomes:
        r = o.result
        curve = r.config.curve if r.config.curve is not None else r.config.path_curve
        cases[o.key] = {
            "title": CASES[o.key].title,
            "status": "failed" if o.failed else "ok",
            "failure": None if r.failure is None else str(r.failure),
            "curve": None if r.config.curve is None else curve.name,
            "path": curve.name,
            "compensation": r.config.compensation,
            "steps": r.trace.steps_done,
            **o.summary,
        }
    return {
        "telehaptic_mj": __version__,
        "status": "failed" if any(o.failed for o in outcomes) else "ok",
        "settings": _settings(outcomes[0]) if outcomes else {},
        "cases": cases,
        "reductions": reductions(outcomes),
    }
