"""`telehaptic run --case K --link udp`: the same run as `telehaptic link run`, and `run`
without --link left as it was."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from telehaptic_mj.cli import build_parser

EXE = [sys.executable, "-m", "telehaptic_mj"]
CHANNEL = ["--coupling", "tdpa", "--jitter", "0.2", "--loss", "0.05", "--burst", "4",
           "--duration", "0.4"]
# What a lockstep run over UDP fixes: the wall clock, the handshake's retries and the
# achieved rate are not (tests/test_link_udp.py checks the rest bit for bit).
SAME = ("steps_done", "sent", "events", "failure", "peer_lost_at", "reference_error_rms_mm")


def _sides(path: Path) -> dict:
    d = json.loads(path.read_text())
    return {role: {k: d[role].get(k) for k in SAME} | {"accepted": d[role]["counts"]["accepted"]}
            for role in ("master", "slave")}


def test_run_with_link_udp_is_link_run(tmp_path: Path) -> None:
    a, b = tmp_path / "run.json", tmp_path / "link.json"
    p = subprocess.run(EXE + ["run", "--case", "3", "--link", "udp", "--link-delay", "100",
                              "--json", str(a)] + CHANNEL, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    # run --link runs the case as it is, its compensation included (link run's default is
    # none, as link sweep's).
    q = subprocess.run(EXE + ["link", "run", "--case", "3", "--delay", "100", "--compensation",
                              "case", "--json", str(b)] + CHANNEL, capture_output=True,
                       text=True, timeout=300)
    assert q.returncode == 0, q.stderr
    ra, rb = _sides(a), _sides(b)
    assert ra == rb
    # The channel did act: 5 % of the packets were lost.
    assert ra["slave"]["accepted"] < ra["slave"]["sent"]


@pytest.mark.parametrize("extra, needle", [
    (["--delay", "3"], "--delay"),
    (["--seed", "1", "--seed", "2"], "one seed"),
    (["--rrd", "x.rrd"], "--rrd"),
    (["--coupling", "wave", "--predict", "model"], "--predict"),
])
def test_run_link_refuses_what_the_link_does_not_take(extra: list[str], needle: str) -> None:
    p = subprocess.run(EXE + ["run", "--case", "3", "--link", "udp"] + extra,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines and needle in lines[-1] and "Traceback" not in p.stderr


def test_run_without_link_parses_as_before() -> None:
    # The link's options live beside run's own: the sensing's --delay and the link's
    # round trip are two destinations, and a run without --link has every run option at
    # its own default.
    parser = build_parser()
    args = parser.parse_args(["run", "--case", "3", "--delay", "2"])
    assert args.delay == 2.0 and args.link is None and args.link_delay == 0.0
    args = parser.parse_args(["run", "--case", "3", "--link", "udp", "--link-delay", "500"])
    assert args.delay == 0.0 and args.link_delay == 500.0


def test_run_without_link_gives_the_in_process_cases_report(tmp_path: Path) -> None:
    # run's JSON for a case is report_dict(run_cases(...)) with the options it parsed:
    # the --link branch leaves that path alone (the numbers to the bit).
    from telehaptic_mj.cli.run import _overrides
    from telehaptic_mj.experiments.cases import curves_for
    from telehaptic_mj.experiments.experiment import report_dict, run_cases

    out = tmp_path / "r.json"
    argv = ["run", "--case", "1", "--duration", "0.3", "--no-probe", "--quiet"]
    p = subprocess.run(EXE + argv + ["--json", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    args = build_parser().parse_args(argv)
    curves, _ = curves_for(("1",))
    rep = report_dict(run_cases(("1",), curves, probe=False, bounded=True, **_overrides(args)))
    got = json.loads(out.read_text())["cases"]["1"]
    want = json.loads(json.dumps(rep["cases"]["1"]))
    for key in ("rms_tip_error_mm", "max_tip_error_mm", "rms_joint_error_rad",
                "saturated_fraction"):
        assert got[key] == want[key], key
