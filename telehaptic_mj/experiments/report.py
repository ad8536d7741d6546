"""What ``telehaptic report`` runs: the thesis's figures' runs, from our own simulations.

* :class:`ReportSettings` — what :func:`compute` runs;
* :func:`compute` — the Chapter 3 open-loop runs, the cases, the closed-form replays of case 3,
  the Z-width atlas and the simulated user study, as :class:`ReportData`
  (:mod:`telehaptic_mj.outputs.report` draws and writes them).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from telehaptic_mj.devices import analysis, openloop
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.errors import OptionError
from telehaptic_mj.experiments.cases import THESIS_CASES, curve_pair
from telehaptic_mj.experiments.experiment import CaseOutcome, report_dict, run_cases
from telehaptic_mj.studies import study
from telehaptic_mj.studies.plants import PLANTS, ReplayTrace, replay
from telehaptic_mj.studies.zwidth import ZWidthResult, ZWidthSettings, axis_values, run_zwidth

CASE_KEYS = (*THESIS_CASES, "3ff")
"""The cases the report runs: the thesis's four and the non-adaptive comparison."""

REPORT_K = (10.0, 50000.0, 24)
"""The report's coarse grid of K [N/m]: MIN, MAX, N evenly in log."""
REPORT_B = (0.0, 1.2, 7)
"""The report's coarse grid of B [N s/m]: MIN, MAX, N evenly."""


def zwidth_results(progress: Any = None) -> list[ZWidthResult]:
    """Both devices on the report's coarse grid, realistic sensing, the defaults otherwise;
    ``progress(done, total)`` over the two devices' samples."""
    out = []
    for i, key in enumerate(("phantom15", "desktop")):
        s = ZWidthSettings(device=key, stiffness=axis_values(*REPORT_K, True),
                           damping=axis_values(*REPORT_B, False))
        tick = None if progress is None else (
            lambda d, t, i=i: progress(i * t + d, 2 * t))
        out.append(run_zwidth(s, progress=tick))
    return out


@dataclass(frozen=True)
class ReportSettings:
    """What :func:`compute` runs."""

    duration: float = 12.0
    """Length of each case [s] (the thesis's figures: 12 s, one pass at speed 1)."""
    speed: float = 1.0
    """The trainer's speed, x the thesis's (:class:`telehaptic_mj.engine.config.RunConfig`)."""
    seed: int = 0
    """The trainee's seed (one simulation per case)."""
    open_loop_duration: float | None = None
    """Length of every open-loop run [s]; None: each run's own (10 s, the thesis's Figures
    3.10-3.11; 30 s for the run from near the equilibrium)."""
    study_users: int = 2
    """Simulated users per group in the user study (Figure 5.15; 0: none). A small
    population keeps the report fast; ``telehaptic study`` runs the full one."""
    study_time_limit: float = 30.0
    """[s] A study user not done by then is censored (shorter than ``telehaptic study``'s
    90 s: a lost user costs the report this much simulation per condition)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise OptionError(f"duration must be > 0 s, got {self.duration!r}")
        if self.seed < 0:
            raise OptionError(f"seed must be >= 0, got {self.seed}")
        old = self.open_loop_duration
        if old is not None and not (math.isfinite(old) and old > 0):
            raise OptionError(f"open-loop duration must be > 0 s, got {old!r}")
        if self.study_users < 0:
            raise OptionError(f"study users must be >= 0, got {self.study_users}")
        if not (math.isfinite(self.study_time_limit) and self.study_time_limit > 0):
            raise OptionError(f"study time limit must be > 0 s, got {self.study_time_limit!r}")


@dataclass
class ReportData:
    """Everything the figures and tables are drawn from."""

    settings: ReportSettings
    open_loop: dict[str, openloop.OpenLoopResult]
    """By case name: "undamped" (Fig. 3.10), "damped" (Fig. 3.11), "damped_near_equilibrium"."""
    chapter3: dict[str, Any]
    """:func:`telehaptic_mj.devices.analysis.chapter3_json` with the summaries of ``open_loop``."""
    outcomes: dict[str, CaseOutcome]
    cases: dict[str, Any]
    """:func:`telehaptic_mj.experiments.experiment.report_dict` of ``outcomes``."""
    replays: dict[str, ReplayTrace]
    """Case 3 replayed by the "linear" and "nonlinear" closed-form plants."""
    timings: dict[str, float] = field(default_factory=dict)
    """Wall seconds per stage."""
    zwidth: list = field(default_factory=list)
    """The Z-width atlas of both devices (:func:`zwidth_results`)."""
    study: dict[str, Any] | None = None
    """The simulated user study (None: not run): "summary" and "reductions_percent" as
    :func:`telehaptic_mj.studies.study.run_study` and
    :func:`~telehaptic_mj.studies.study.reductions`
    return them, with "users_per_group", "seeds" and "time_limit_s"."""


Progress = Callable[[str, int, int], None]
LABEL_WIDTH = 12  # progress labels padded to one width: the bar redraws one line in place


def padded(text: str) -> str:
    """A progress label padded to :data:`LABEL_WIDTH`."""
    return text.ljust(LABEL_WIDTH)


def compute(settings: ReportSettings | None = None, progress: Progress | None = None) -> ReportData:
    """Run the open-loop analysis, the cases and the replays of case 3.

    What the figures need: the Chapter 3 open-loop runs in the closed form and MuJoCo, the
    cases 1-4 and 3ff, the closed-form linear and nonlinear replays of case 3, the Z-width
    atlas and the simulated user study (``settings.study_users`` per group).

    ``progress(label, done, total)`` is told about each stage (the cases step by step).
    """
    s = settings or ReportSettings()
    tick = progress or (lambda label, done, total: None)
    timings: dict[str, float] = {}
    p = PHANTOM_15

    start = time.perf_counter()
    ol_cases = openloop.thesis_open_loop_cases(p)
    if s.open_loop_duration is not None:
        ol_cases = [dataclasses.replace(c, t_end=s.open_loop_duration) for c in ol_cases]
    open_loop: dict[str, openloop.OpenLoopResult] = {}
    for i, case in enumerate(ol_cases):
        tick(padded("open loop"), i, len(ol_cases))
        open_loop[case.name] = openloop.run_open_loop(p, case)
    tick(padded("open loop"), len(ol_cases), len(ol_cases))
    chapter3 = analysis.chapter3_json(p, simulate=False)
    chapter3["open_loop"] = {name: r.summary() for name, r in open_loop.items()}
    timings["open loop"] = time.perf_counter() - start

    start = time.perf_counter()
    outcomes = run_cases(
        CASE_KEYS,
        curve_pair(),
        progress=lambda label, done, total: tick(padded(label), done, total),
        duration=s.duration,
        speed=s.speed,
        seeds=(s.seed,),
    )
    timings["cases"] = time.perf_counter() - start

    start = time.perf_counter()
    by_key = {o.key: o for o in outcomes}
    replays: dict[str, ReplayTrace] = {}
    for i, plant in enumerate(PLANTS):
        # replay() takes no progress callback: the bar names the stage while it runs.
        tick(padded(f"{plant} model"), i, len(PLANTS))
        replays[plant] = replay(by_key["3"].result, plant)
    tick(padded("models"), len(PLANTS), len(PLANTS))
    timings["replays"] = time.perf_counter() - start

    start = time.perf_counter()
    zwidth = zwidth_results(lambda done, total: tick(padded("Z-width"), done, total))
    timings["zwidth"] = time.perf_counter() - start

    study_data = None
    if s.study_users > 0:
        start = time.perf_counter()
        spheres, tube = curve_pair()
        summary = study.run_study(spheres, tube, s.study_users, seed=0,
                                  time_limit=s.study_time_limit,
                                  progress=lambda done, total: tick(padded("study"), done,
                                                                    total))
        study_data = {
            "users_per_group": s.study_users, "time_limit_s": s.study_time_limit,
            "seeds": {name: [1000 * k + u for u in range(s.study_users)]
                      for k, name in enumerate(summary)},
            "summary": summary, "reductions_percent": study.reductions(summary),
            "thesis_reductions_percent": list(study.THESIS_REDUCTIONS),
        }
        timings["study"] = time.perf_counter() - start
    return ReportData(
        settings=s,
        open_loop=open_loop,
        chapter3=chapter3,
        outcomes=by_key,
        cases=report_dict(outcomes),
        replays=replays,
        timings=timings,
        zwidth=zwidth,
        study=study_data,
    )
