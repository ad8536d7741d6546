"""The grid of a parameter sweep: what can be swept, the points, the table.

* :data:`PARAMS` — the sweepable parameters (units as on the command line), each with its
  range (:data:`telehaptic_mj.sweeps.ranges.RANGES`) and how it replaces fields of a
  :class:`telehaptic_mj.engine.config.RunConfig`;
* :func:`parse_param` — ``NAME=V1,V2,...`` checked against the range;
* :class:`SweepPoint`, :class:`SweepSpec` — the Cartesian product cases x parameter values
  x seeds;
* :func:`flatten`, :func:`csv_text`, :func:`write_csv` — a run's summary as one flat row
  (per-joint values as ``<name>_th1..th3``, the final RLS coefficients as
  ``rls_th<j>_<a1|a2|b1|b2>``) and the rows as CSV.

Light to import (no simulation stack): ``telehaptic sweep --help`` lists :data:`PARAMS`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from telehaptic_mj.errors import OptionError
from telehaptic_mj.io import atomic_write_bytes
from telehaptic_mj.sweeps.ranges import RANGES, Range
from telehaptic_mj.world.contact import per_mm

MAX_POINTS = 100_000
"""Largest grid one sweep accepts (a typo like 0:1e6 values should not start a week)."""


@dataclass(frozen=True)
class SweepParam:
    """A sweepable parameter: its range (:mod:`telehaptic_mj.sweeps.ranges`, shared with
    ``telehaptic run``'s options), its help, how it applies."""

    range: Range
    help: str
    apply: Callable[[Any, float], Any]
    """(RunConfig, value) -> RunConfig with the value in place."""
    values: tuple[float, ...] = ()
    """The only values it takes (a choice, ``servo``'s 0 and 1); empty: any in range."""

    @property
    def name(self) -> str:
        return self.range.name

    @property
    def unit(self) -> str:
        return self.range.unit

    def check(self, value: float) -> None:
        self.range.check(value, f"--param {self.name}")
        if self.values and value not in self.values:
            raise OptionError(f"--param {self.name}: {value:g} is not one of "
                              f"{', '.join(f'{v:g}' for v in self.values)} "
                              f"({self.range.reason})")

    def range_text(self) -> str:
        return self.range.text()


def _replace(obj: Any, **changes: Any) -> Any:
    return dataclasses.replace(obj, **changes)


def _whole_ms(value: float) -> int:
    if value != int(value):
        raise OptionError(f"--param delay: {value:g} ms is not a whole number of 1 ms steps")
    return int(value)


def _rendering(value: float) -> str:
    """``--param servo``'s value as a :class:`RunConfig` ``render``."""
    if value not in (0.0, 1.0):
        raise OptionError(f"--param servo: {value:g} is neither 0 (contact) nor 1 (servo)")
    return "servo" if value == 1.0 else "contact"


def _scaled(gains: tuple[float, ...], factor: float) -> tuple[float, ...]:
    return tuple(factor * g for g in gains)


PARAMS: dict[str, SweepParam] = {
    p.name: p
    for p in (
        SweepParam(
            RANGES["contact_k"],
            "surface stiffness K",
            lambda c, v: _replace(c, contact=_replace(c.contact, stiffness=per_mm(v))),
        ),
        SweepParam(
            RANGES["contact_b"],
            "surface damping B",
            lambda c, v: _replace(c, contact=_replace(c.contact, damping=per_mm(v))),
        ),
        SweepParam(
            RANGES["lam"],
            "RLS forgetting factor lambda",
            lambda c, v: _replace(c, rls=_replace(c.rls, lam=v)),
        ),
        SweepParam(
            RANGES["rho"],
            "RLS control weighting (smaller: closer to deadbeat)",
            lambda c, v: _replace(c, rls=_replace(c.rls, rho=v)),
        ),
        SweepParam(
            RANGES["kp_scale"],
            "coupling kp, times the default",
            lambda c, v: _replace(c, gains=_replace(c.gains, kp=_scaled(c.gains.kp, v))),
        ),
        SweepParam(
            RANGES["kd_scale"],
            "coupling kd, times the default",
            lambda c, v: _replace(c, gains=_replace(c.gains, kd=_scaled(c.gains.kd, v))),
        ),
        SweepParam(
            RANGES["speed"],
            "the trainer's speed, times the thesis's (one pass in 11 s)",
            lambda c, v: _replace(c, speed=v),
        ),
        SweepParam(
            RANGES["push_force"],
            "peak of the trainee's pushes off the path",
            lambda c, v: _replace(c, behaviour=_replace(c.behaviour, push_force=v)),
        ),
        SweepParam(
            RANGES["push_rate"],
            "how often the trainee pushes",
            lambda c, v: _replace(c, behaviour=_replace(c.behaviour, push_rate=v)),
        ),
        SweepParam(
            RANGES["wander_std"],
            "std of the trainee's wander",
            lambda c, v: _replace(c, behaviour=_replace(c.behaviour, wander_std=1e-3 * v)),
        ),
        SweepParam(
            RANGES["trainee_k"],
            "trainee hand stiffness",
            lambda c, v: _replace(c, trainee=_replace(c.trainee, stiffness=v)),
        ),
        SweepParam(
            RANGES["trainee_b"],
            "trainee hand damping",
            lambda c, v: _replace(c, trainee=_replace(c.trainee, damping=v)),
        ),
        SweepParam(
            RANGES["delay"],
            "extra measurement delay (whole steps) on top of the one sample of computation",
            lambda c, v: _replace(c, sensing=_replace(c.sensing, extra_delay=_whole_ms(v))),
        ),
        SweepParam(
            RANGES["noise"],
            "white joint-angle noise before the encoders",
            lambda c, v: _replace(c, sensing=_replace(c.sensing, noise_std=1e-3 * v)),
        ),
        SweepParam(
            RANGES["velocity_cutoff"],
            "cut-off of the drivers' velocity filter",
            lambda c, v: _replace(c, sensing=_replace(c.sensing, velocity_cutoff=v)),
        ),
        SweepParam(
            RANGES["budget"],
            "share of the device's 1.86 N/mm the RLS-compensated controller may render",
            lambda c, v: _replace(c, rls=_replace(c.rls, budget=v)),
        ),
        SweepParam(
            RANGES["trainee_mass"],
            "trainee hand mass",
            lambda c, v: _replace(c, trainee=_replace(c.trainee, mass=v)),
        ),
        SweepParam(
            RANGES["servo"],
            "how the objects push: 0 MuJoCo contacts, 1 the devices' servos (--render)",
            lambda c, v: _replace(c, render=_rendering(v)),
            values=(0.0, 1.0),
        ),
    )
}


def param_list() -> str:
    """The valid parameter names with their units and ranges, for messages and help."""
    return ", ".join(f"{p.name} {p.range_text()}" for p in PARAMS.values())


def parse_param(text: str) -> tuple[str, tuple[float, ...]]:
    """``name=v1,v2,...`` -> (name, values), each value checked against its range."""
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep:
        raise OptionError(f"--param {text}: expected NAME=V1,V2,...; valid names: {param_list()}")
    if name not in PARAMS:
        raise OptionError(f"--param {name}: unknown parameter; valid names: {param_list()}")
    p = PARAMS[name]
    out = []
    for item in values.split(","):
        item = item.strip()
        try:
            value = float(item)
        except ValueError:
            raise OptionError(
                f"--param {name}: {item!r} is not a number (values are comma-separated, "
                f"in {p.range_text()})"
            ) from None
        p.check(value)
        out.append(value)
    if len(set(out)) != len(out):
        raise OptionError(f"--param {name}: a value appears twice in {values!r}")
    return name, tuple(out)


@dataclass(frozen=True)
class SweepPoint:
    """One run of the grid."""

    index: int
    case: str
    seed: int
    params: tuple[tuple[str, float], ...]
    """(name, value) in the order the parameters were given."""

    def label(self) -> str:
        vals = ", ".join(f"{k}={v:g}" for k, v in self.params)
        return (
            f"point {self.index} (case {self.case}, seed {self.seed}{', ' if vals else ''}{vals})"
        )


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: the grid, the run length [s], the curve file (None: the
    thesis's) and the trainer's speed (x the thesis's; a ``speed`` parameter replaces it)."""

    cases: tuple[str, ...]
    params: tuple[tuple[str, tuple[float, ...]], ...]
    seeds: tuple[int, ...]
    duration: float
    curve_path: str | None = None
    speed: float = 1.0

    def points(self) -> list[SweepPoint]:
        """Cases, then parameters in the given order (last varies fastest), then seeds."""
        names = [n for n, _ in self.params]
        out = []
        grids = itertools.product(self.cases, *(v for _, v in self.params), self.seeds)
        for i, combo in enumerate(grids):
            case, *values, seed = combo
            out.append(SweepPoint(i, case, seed, tuple(zip(names, values, strict=True))))
        return out


def flatten(summary: dict[str, Any]) -> dict[str, Any]:
    """A run's summary as scalar columns (module docstring)."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        if key == "rls_coefficients":
            for j, row in enumerate(value["per_joint"], start=1):
                for name, v in zip(value["order"], row, strict=True):
                    out[f"rls_th{j}_{name}"] = v
        elif isinstance(value, list):
            for j, v in enumerate(value, start=1):
                out[f"{key}_th{j}"] = v
            if key == "relative_tracking_error" and None not in value:
                out["mean_relative_tracking_error"] = sum(value) / len(value)
        else:
            out[key] = value
    return out


def table_columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Every column of ``rows``, in first-seen order (the point's columns first)."""
    seen: dict[str, None] = {}
    for row in rows:
        for key in row:
            seen.setdefault(key, None)
    return list(seen)


def csv_text(rows: Sequence[dict[str, Any]]) -> str:
    """The table as CSV; a missing or non-finite value is an empty cell."""
    columns = table_columns(rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def write_csv(rows: Sequence[dict[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Write the table atomically (:func:`telehaptic_mj.io.atomic_write_bytes`)."""
    return atomic_write_bytes(Path(path), csv_text(rows).encode())
