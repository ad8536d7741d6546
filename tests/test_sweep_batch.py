"""Batched sweeps and sweeps that keep finished work.

Claims: the parameters that may differ within a batch are exactly those that touch only
the per-row fields of a run; points of one scene share a batch and other scenes get their
own; a batch's rows equal the points run one simulation per run bit for bit, an unstable
row included (it stops alone and its batch-mates run on); Ctrl-C (SIGINT) in a sweep
writes the finished points and marks the rest incomplete, exits 130 with one line, and
``--resume`` runs only the rest, giving the table of an uninterrupted sweep; a table of
another sweep is refused. Runs are 1.1 s (valid with holds of 0.5 s at each end).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.engine.config import shared_part
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.sweeps.grid import PARAMS, csv_text, parse_param, write_csv
from telehaptic_mj.sweeps.sweep import (
    ROW_PARAMS,
    STATUS_INCOMPLETE,
    _fill,
    curve_digest,
    make_spec,
    plan_batches,
    run_batch,
    settings_columns,
)

TIMING = {"wall_s", "realtime_factor"}
"""Columns that depend on the machine's speed: every other cell must match."""


def _call(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _read(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def _untimed(text: str) -> str:
    """The CSV with its timing cells blanked (the header and every other cell kept)."""
    rows = list(csv.reader(io.StringIO(text)))
    drop = [k for k, c in enumerate(rows[0]) if c in TIMING]
    for r in rows[1:]:
        for k in drop:
            r[k] = ""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


# --- which parameters share a batch --------------------------------------------------------


def _two_values(name: str) -> tuple[float, float]:
    p = PARAMS[name].range
    lo = p.low if not p.low_open else p.low + 0.25 * (min(p.high, p.low + 1.0) - p.low)
    hi = min(p.high, lo + 1.0)
    if name == "delay":
        lo, hi = 0.0, 1.0
    return lo, hi


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_a_parameter_may_vary_within_a_batch_exactly_when_it_sets_only_per_row_fields(
    name: str,
) -> None:
    base = case_config("3", duration=2.0, nthread=1)
    a, b = (PARAMS[name].apply(base, v) for v in _two_values(name))
    assert (a != b), f"{name}: the two values gave the same configuration"
    assert (shared_part(a) == shared_part(b)) == (name in ROW_PARAMS)


def test_points_of_one_scene_share_a_batch_and_each_scene_has_its_own() -> None:
    spec = make_spec(
        ["2", "3"],
        [parse_param("contact_k=0.3,0.6"), parse_param("kp_scale=0.5,1,2")],
        [0, 1],
        2.0,
    )
    batches = plan_batches(spec.points(), 1, spec.duration)
    # Two cases x two stiffnesses: four scenes, each with its 3 gains x 2 seeds as rows.
    assert [len(b) for b in batches] == [6, 6, 6, 6]
    for b in batches:
        assert len({(p.case, dict(p.params)["contact_k"]) for p in b}) == 1
    assert sorted(p.index for b in batches for p in b) == list(range(24))
    # Two workers: the same scenes, no batch larger than half the grid.
    assert all(len(b) <= 12 for b in plan_batches(spec.points(), 2, spec.duration))


# --- a batch equals its points run alone -------------------------------------------------------

# Case 3 (RLS, in contact) on a 10 g trainee hand: rows differ in seed, gains, RLS
# forgetting, weighting and budget and the trainee's stiffness, damping and pushes.
# trainee_b = 500 N s/m on 10 g is an explicit damper far past h B / m < 2: that row goes
# unstable in a few steps.
ROWS = [
    {"seed": 0},
    {"seed": 1, "kp_scale": 2.0, "kd_scale": 0.5},
    {"seed": 2, "rho": 1e-6, "budget": 0.5, "lam": 0.95},
    {"seed": 0, "trainee_k": 300.0, "push_force": 3.0, "wander_std": 2.0},
    {"seed": 3, "trainee_b": 500.0},
    {"seed": 4, "push_rate": 1.0, "trainee_b": 20.0},
]


NAMES = ("kp_scale", "kd_scale", "lam", "rho", "budget", "trainee_k", "push_force",
         "wander_std", "trainee_b", "push_rate")
DEFAULTS = {"kp_scale": 1.0, "kd_scale": 1.0, "lam": 0.98, "rho": 1e-9, "budget": 0.9,
            "trainee_k": 135.0, "push_force": 1.2, "wander_std": 1.0, "trainee_b": 6.45,
            "push_rate": 0.25}
"""The run's defaults in the parameters' units (``telehaptic sweep --help``'s table)."""


def _batch_points():
    """The sweep of one scene (case 3, a 10 g hand) and a point per entry of ROWS."""
    spec = make_spec(["3"], [parse_param("trainee_mass=0.01")], [0], 1.1)
    base = spec.points()[0]
    points = []
    for k, row in enumerate(ROWS):
        params = base.params + tuple((n, row.get(n, DEFAULTS[n])) for n in NAMES)
        points.append(dataclasses.replace(base, index=k, seed=row["seed"], params=params))
    return spec, points


def test_a_batch_gives_each_row_bit_for_bit_as_its_point_run_alone() -> None:
    spec, points = _batch_points()
    assert len(plan_batches(points, 1, spec.duration)) == 1  # one scene: one batch
    settings = settings_columns(spec, curve_digest(None))
    batched = run_batch(points, spec.duration, None, spec.speed, settings)
    alone = [run_batch([p], spec.duration, None, spec.speed, settings)[0] for p in points]
    # The rows of a batch are independent simulations of one model: MuJoCo steps each
    # MjData alone, and every per-row kernel does the same float operations on a row as on
    # a batch of one, so not one bit may differ (timing columns aside).
    assert _untimed(csv_text(batched)) == _untimed(csv_text(alone))
    status = [r["status"] for r in batched]
    # Row 3's trainee pushes 3 N and wanders twice as far: the slave strays from the curve
    # by more than a sphere's radius, which the run judges suspect (plausibility).
    assert status == ["ok", "ok", "ok", "suspect", "failed", "ok"]
    assert "exceeds the curve's primitive" in batched[3]["error"]
    assert "unstable at step" in batched[4]["error"] and batched[4]["steps"] < 1100
    assert all(r["steps"] == 1100 for k, r in enumerate(batched) if k != 4)
    # The rows really differ (the parameters reach their simulations).
    tips = {r["rms_tip_error_mm"] for k, r in enumerate(batched) if k != 4}
    assert len(tips) == 5


# --- Ctrl-C and --resume ---------------------------------------------------------------------

# delay splits batches: six scenes of two seeds, one batch each on one process.
RESUME_GRID = ["--case", "2", "--param", "delay=0,1,2,3,4,5", "--seeds", "0,1",
               "--duration", "1.1", "--jobs", "1", "--quiet"]


def test_sigint_keeps_finished_points_and_resume_finishes_the_same_table(
    tmp_path: Path,
) -> None:
    whole = tmp_path / "whole.csv"
    assert _call(["sweep", *RESUME_GRID, "--out", str(whole)]) == 0

    out = tmp_path / "part.csv"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "telehaptic_mj", "sweep", *RESUME_GRID, "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    # The table is rewritten as batches finish: interrupt once it holds a finished point.
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if out.exists() and "ok" in {r["status"] for r in _read(out.read_text())}:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert len(err.splitlines()) == 1 and "interrupted" in err and "--resume" in err
    part = _read(out.read_text())
    status = [r["status"] for r in part]
    assert len(part) == 12 and "ok" in status and STATUS_INCOMPLETE in status
    assert set(status) <= {"ok", STATUS_INCOMPLETE}

    assert _call(["sweep", *RESUME_GRID, "--out", str(out), "--resume"]) == 0
    assert _untimed(out.read_text()) == _untimed(whole.read_text())
    # The kept rows are not re-run: their timing cells are the interrupted run's.
    resumed = _read(out.read_text())
    for before, after in zip(part, resumed, strict=True):
        if before["status"] == "ok":
            assert after["wall_s"] == before["wall_s"]


def _incomplete_table(path: Path) -> None:
    """The table of an interrupted sweep (case 2, delay 0 and 1 ms, seeds 0 and 1, 1.1 s)
    that finished nothing."""
    spec = make_spec(["2"], [parse_param("delay=0,1")], [0, 1], 1.1)
    write_csv(_fill(spec, [None] * 4, settings_columns(spec, "")), path)


SAME = ["--case", "2", "--param", "delay=0,1", "--seeds", "0,1", "--duration", "1.1"]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--case", "2", "--param", "delay=0,1", "--seeds", "0,1", "--duration", "1.2"],
         "duration_s"),
        (["--case", "2", "--param", "delay=0,1", "--seeds", "0,2", "--duration", "1.1"],
         "seed"),
        (["--case", "2", "--param", "delay=0,2", "--seeds", "0,1", "--duration", "1.1"],
         "delay"),
        ([*SAME, "--speed", "2"], "speed"),
        (["--case", "3", "--param", "delay=0,1", "--seeds", "0,1", "--duration", "1.1"],
         "case"),
        ([*SAME, "--param", "lam=0.9"], "lam"),
        (["--case", "2", "--param", "delay=0,1,2", "--seeds", "0,1", "--duration", "1.1"],
         "points"),
        (["--case", "2", "--seeds", "0,1", "--duration", "1.1"], "delay"),
    ],
)
def test_resume_refuses_a_table_of_another_sweep_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], words: str
) -> None:
    out = tmp_path / "t.csv"
    _incomplete_table(out)
    before = out.read_text()
    assert _call(["sweep", *argv, "--quiet", "--out", str(out), "--resume"]) == 2
    o, err = capsys.readouterr()
    assert len(err.splitlines()) == 1 and "--resume" in err and words in err, err
    assert o == "" and out.read_text() == before


def test_resume_without_a_table_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "none.csv"
    assert _call(["sweep", "--case", "1", "--quiet", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "nothing to resume" in err


def test_the_help_names_exactly_the_parameters_that_share_a_batch() -> None:
    from telehaptic_mj.cli.sweep import EPILOG

    text = " ".join(EPILOG.split())
    start = text.index("Points that share a scene")
    paragraph = text[start : text.index("may differ within a batch", start)]
    named = {name for name in PARAMS if f" {name}," in paragraph or f" {name} " in paragraph}
    assert named == set(ROW_PARAMS)
