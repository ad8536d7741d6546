"""The link's delay sweep over several seeds: each seed as it would run alone, its own
channel, bit-identical across runs, and a row that is the mean and the worst seed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.sweep import delay_sweep

EXE = [sys.executable, "-m", "telehaptic_mj"]


def _strip_wall(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        r = {k: v for k, v in r.items() if k != "wall_s"}
        r["per_seed"] = [{k: v for k, v in p.items() if k != "wall_s"} for p in r["per_seed"]]
        out.append(r)
    return out


def test_multi_seed_sweep_is_bit_identical_and_each_seed_runs_as_alone() -> None:
    cfg = case_config("3", duration=0.6, compensation="none", seeds=(0, 1, 2))
    kw = dict(couplings=("tdpa",), round_trips=(0.1,), felt=False)
    a, b = (_strip_wall(delay_sweep(cfg, **kw)) for _ in range(2))
    assert a == b  # every figure, to the last bit (== on floats)
    (row,) = a
    assert row["seeds"] == [0, 1, 2]
    # Seed 1 of the batch is seed 1 alone: nothing crosses between a batch's simulations.
    (alone,) = _strip_wall(delay_sweep(case_config("3", duration=0.6, compensation="none",
                                                   seeds=(1,)), **kw))
    assert alone["per_seed"][0] == row["per_seed"][1]
    # Each seed draws its own channel: the losses differ (5 % in bursts of 4 over 600
    # packets: about 30 lost, the same count for all three seeds would be a shared draw).
    accepted = [p["packets_accepted"] for p in row["per_seed"]]
    assert len(set(accepted)) == 3, accepted


def test_a_rows_figures_are_the_mean_and_the_worst_of_its_seeds() -> None:
    cfg = case_config("3", duration=0.5, compensation="none", seeds=(0, 1))
    (row,) = delay_sweep(cfg, ("position",), (0.2,))
    per = row["per_seed"]
    for key in ("tracking_rms_mm", "drift_max_mm", "energy_min_J", "felt_mean_n_per_mm"):
        assert row[key] == np.mean([p[key] for p in per]), key
    assert row["tracking_rms_mm_worst"] == max(p["tracking_rms_mm"] for p in per)
    assert row["drift_max_mm_worst"] == max(p["drift_max_mm"] for p in per)
    assert row["energy_min_J_worst"] == min(p["energy_min_J"] for p in per)
    assert row["felt_min_n_per_mm"] == min(p["felt_min_n_per_mm"] for p in per)
    assert row["stable"] == all(p["stable"] for p in per)
    # The seeds differ (trainee and channel), so the mean is not any one seed's.
    assert per[0]["tracking_rms_mm"] != per[1]["tracking_rms_mm"]


def test_seed_range_on_the_command_line_keeps_each_seeds_figures(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    p = subprocess.run(EXE + ["link", "sweep", "--seeds", "0..2", "--duration", "0.2",
                              "--delays", "0", "--couplings", "position", "--no-felt",
                              "--json", str(out)], capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    data = json.loads(out.read_text())
    assert data["seeds"] == [0, 1, 2]
    (row,) = data["rows"]
    assert [s["seed"] for s in row["per_seed"]] == [0, 1, 2]
    assert row["stable"] and "tracking_rms_mm_worst" in row
    bad = subprocess.run(EXE + ["link", "sweep", "--seeds", "2..0"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "--seeds" in bad.stderr.strip().splitlines()[-1]
