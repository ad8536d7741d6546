"""`telehaptic link`: bad options in one line (exit 2), the sweep's rows and figure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.sweep import delay_sweep, first_unstable

EXE = [sys.executable, "-m", "telehaptic_mj"]


@pytest.mark.parametrize("argv, needle", [
    (["link", "master", "--peer", "nohost"], "HOST:PORT"),
    (["link", "master", "--peer", "127.0.0.1:99999"], "HOST:PORT"),
    (["link", "slave", "--listen", "9000", "--loss", "1.5"], "loss"),
    (["link", "run", "--burst", "0.5"], "--burst"),
    (["link", "sweep", "--delays", "0,abc"], "--delays"),
    (["link", "sweep", "--couplings", "position,telepathy"], "telepathy"),
])
def test_bad_link_options_fail_in_one_line_with_exit_2(argv: list[str], needle: str) -> None:
    p = subprocess.run(EXE + argv, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines and needle in lines[-1] and "Traceback" not in p.stderr


def test_report_refuses_a_file_that_is_not_a_link_sweep(tmp_path: Path) -> None:
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"rows": [{"coupling": "tdpa"}]}))
    p = subprocess.run(EXE + ["report", "--out", str(tmp_path / "r"), "--link-sweep", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--link-sweep" in p.stderr.strip().splitlines()[-1]


def test_sweep_rows_name_each_run_and_the_figure_draws(tmp_path: Path) -> None:
    from telehaptic_mj.outputs.link_figure import write_link_figure

    cfg = case_config("3", duration=0.8, compensation="none")
    rows = delay_sweep(cfg, ("position", "tdpa"), (0.0, 0.2))
    assert [(r["coupling"], r["round_trip_s"]) for r in rows] == [
        ("position", 0.0), ("position", 0.2), ("tdpa", 0.0), ("tdpa", 0.2)]
    for r in rows:
        # The jitter buffer plays out at the longest one-way delay, (rtt / 2) (1 + 0.2).
        assert r["steps_done"] == 800 and r["playout_s"] == pytest.approx(0.6 * r["round_trip_s"])
        # The loop closes through both sides' playout: the round trip times 1 + jitter.
        assert r["loop_delay_s"] == pytest.approx(1.2 * r["round_trip_s"])
    # A longer delay cannot track better against the same-time master (the trainer moves).
    assert rows[1]["tracking_rms_mm"] > rows[0]["tracking_rms_mm"]
    fake = [dict(r, stable=(r["coupling"] != "tdpa" or r["round_trip_s"] == 0.0)) for r in rows]
    assert first_unstable(fake, "tdpa") == 0.2 and first_unstable(fake, "position") is None
    paths = write_link_figure(tmp_path, {"rows": fake, "first_unstable_round_trip_s":
                                         {"tdpa": 0.2, "position": None}})
    png, md = paths
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| tdpa | 200 ms |" in md.read_text()


def test_every_link_command_shares_the_sweeps_defaults() -> None:
    # link run, master and slave run what link sweep's rows were made with, unless told.
    from telehaptic_mj.cli import build_parser

    parser = build_parser()
    keys = ("compensation", "jitter", "loss", "burst")
    sweep = parser.parse_args(["link", "sweep"])
    for argv in (["link", "run"], ["link", "master", "--peer", "127.0.0.1:9"],
                 ["link", "slave", "--listen", "9"]):
        args = parser.parse_args(argv)
        assert {k: getattr(args, k) for k in keys} == {k: getattr(sweep, k) for k in keys}
