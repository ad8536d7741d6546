"""Option parsers and help texts that several ``telehaptic`` commands share.

* argparse types, every one finite and in a stated range with its unit: :func:`real`,
  :func:`in_range` (a run parameter's range, shared with the sweep), :func:`number` and
  :func:`positive` (no upper bound), :func:`integer`,
  :data:`duration`, :data:`speed`, :data:`forgetting_factor`, :data:`seed`, :data:`count`,
  :func:`port`,
  :func:`case_key`, :func:`path` (not empty);
* :data:`DURATION_HELP`, :data:`SPEED_HELP`, :data:`MAX_SIMULATED`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from telehaptic_mj.errors import OptionError
from telehaptic_mj.sweeps.ranges import DURATION, LAMBDA, SPEED, Range
from telehaptic_mj.sweeps.ranges import MAX_SIMULATED as MAX_SIMULATED

DURATION_HELP = ("how long the run lasts [s] (default 12: one pass at speed 1); it does not "
                 "change how fast the trainer moves")
SPEED_HELP = ("how fast the trainer moves, x the thesis's (1: one pass over the curve in "
              "11 s, between 0.5 s rests); longer runs go back and forth, shorter ones stop "
              "part-way (default 1)")


# The simulation's own tables are looked up when an option is parsed, not at import:
# importing the simulation stack (numba, MuJoCo, dm_control) takes ~2 s, which
# `telehaptic --help` does not pay (0.4 s).
def _cases() -> dict[str, Any]:
    from telehaptic_mj.experiments.cases import CASES

    return CASES


def real(kind: str, low: float, high: float, unit: str = "", low_open: bool = False,
         why: str = "") -> Callable[[str], float]:
    """An argparse type: a finite float in ``[low, high]`` (``(low, high]`` if
    ``low_open``); the message names ``kind``, the interval, its ``unit`` and ``why``."""
    bracket = "(" if low_open else "["
    top = f"{high:g}]" if math.isfinite(high) else "inf)"
    interval = f"{bracket}{low:g}, {top} {unit}".rstrip()
    words = f"{'>' if low_open else '>='} {low:g}" + (
        f" and <= {high:g}" if math.isfinite(high) else "")
    tail = f"; {why}" if why else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{kind} must be a number in {interval}, got {text!r}") from None
        inside = value > low if low_open else value >= low
        if not (math.isfinite(value) and inside and value <= high):
            raise argparse.ArgumentTypeError(
                f"{kind} must be in {interval} ({words}{tail}), got {text}")
        return value

    return parse


def number(kind: str, strict: bool, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite float > 0 (``strict``) or >= 0, with no upper bound (for
    an option whose range is not a run parameter's; prefer :func:`real` with a bound)."""
    return real(kind, 0.0, math.inf, unit, low_open=strict)


def positive(kind: str, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite float > 0 (:func:`number`)."""
    return number(kind, strict=True, unit=unit)


def in_range(kind: str, r: Range, factor: float = 1.0, unit: str | None = None
             ) -> Callable[[str], float]:
    """An argparse type for a run parameter: its shared range
    (:mod:`telehaptic_mj.sweeps.ranges`), optionally in another unit (``factor`` x the
    range's unit is ``unit``)."""
    if unit is not None:
        r = r.scaled(factor, unit)
    return real(kind, r.low, r.high, r.unit, r.low_open)


duration = real("duration", DURATION.low, DURATION.high, DURATION.unit, DURATION.low_open,
                why="the trace is held in memory")
"""A run's duration [s]: > 0 and at most :data:`MAX_SIMULATED`."""
speed = in_range("speed", SPEED)
"""The trainer's speed, x the thesis's: > 0 and at most ``hands.MAX_SPEED``."""
forgetting_factor = in_range("lambda", LAMBDA)
"""The RLS forgetting factor lambda in (0, 1]."""


def integer(
    kind: str, low: int, high: int | None = None, unit: str = ""
) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low`` and, if given, <= ``high`` [``unit``];
    ``kind`` names it in the message."""
    name = f"{kind} " if kind else ""
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}must be an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{name}must be >= {low}{suffix}, got {text}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(
                f"{name}must be at most {high}{suffix}, got {text}")
        return value

    return parse


port = integer("port", 1, 65535)
"""An argparse type: a TCP or UDP port, an integer in 1..65535."""

seed = integer("seed", 0)
"""A trainee seed: an integer >= 0."""
count = integer("", 0)
"""An integer >= 0."""


def path(text: str) -> Path:
    """An argparse type: a file path; an empty one is refused (``Path("")`` would be the
    current folder, which then reads as a puzzling ``.: is a directory``)."""
    if text == "":
        raise argparse.ArgumentTypeError("the path is empty; give a file name")
    return Path(text)


def case_key(text: str) -> str:
    """A key of :data:`telehaptic_mj.experiments.cases.CASES`."""
    cases = _cases()
    if text not in cases:
        raise argparse.ArgumentTypeError(
            f"invalid choice: {text!r} (choose from {', '.join(cases)})"
        )
    return text


def case_keys(text: str) -> tuple[str, ...]:
    """``K`` or ``K1,K2,...`` -> the case keys in that order (each checked by :func:`case_key`)."""
    keys = tuple(k.strip() for k in text.split(","))
    if not all(keys):
        raise argparse.ArgumentTypeError(f"an empty case in {text!r} (write e.g. 2,3)")
    return tuple(case_key(k) for k in keys)


def flat_cases(groups: list[tuple[str, ...]] | None) -> tuple[str, ...] | None:
    """Repeated ``--case`` values (each a tuple from :func:`case_keys`) as one tuple, in the
    order given; a case named twice is an :class:`OptionError` (it would run twice)."""
    if groups is None:
        return None
    keys = tuple(k for group in groups for k in group)
    twice = next((k for i, k in enumerate(keys) if k in keys[:i]), None)
    if twice is not None:
        raise OptionError(f"--case: case {twice} is named twice; each case runs once")
    return keys


def all_cases() -> tuple[str, ...]:
    """Every case key, in :data:`telehaptic_mj.experiments.cases.CASES`'s order."""
    return tuple(_cases())
