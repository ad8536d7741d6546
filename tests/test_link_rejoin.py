"""A restarted master rejoins a waiting paced slave with a new handshake; the slave's
report records the gap, and the peer timeout is a deadline that only the session's
accepted packets move."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

EXE = [sys.executable, "-m", "telehaptic_mj", "link"]
OPTS = ["--clock", "paced", "--delay", "100", "--peer-timeout", "3"]


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(proc: subprocess.Popen, needle: str, lines: list[str], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            return False
        lines.append(line)
        if needle in line:
            return True
    return False


def test_a_restarted_master_rejoins_the_waiting_slave_and_the_gap_is_recorded(
        tmp_path: Path) -> None:
    port = _port()
    slave = subprocess.Popen(EXE + ["slave", "--listen", str(port), "--duration", "20",
                                    "--json", str(tmp_path / "slave.json")] + OPTS,
                             stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    first = subprocess.Popen(EXE + ["master", "--peer", f"127.0.0.1:{port}", "--duration",
                                    "20"] + OPTS, stderr=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    second = None
    lines: list[str] = []
    try:
        assert _wait_for(slave, "link up", lines, 300), lines
        time.sleep(1.0)
        os.kill(first.pid, signal.SIGKILL)
        first.wait()
        assert _wait_for(slave, "the peer is lost", lines, 60), lines
        # The lost slave keeps its clock; a new master process (a new nonce) says hello.
        second = subprocess.Popen(EXE + ["master", "--peer", f"127.0.0.1:{port}",
                                         "--duration", "20", "--json",
                                         str(tmp_path / "master.json")] + OPTS,
                                  stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert _wait_for(slave, "rejoined with a new handshake", lines, 300), lines
        out, err = slave.communicate(timeout=600)
        second.communicate(timeout=600)
    finally:
        for p in (first, slave, second):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert slave.returncode == 0, "".join(lines) + err
    rep = json.loads((tmp_path / "slave.json").read_text())
    assert rep["peer_lost_at"] is None and len(rep["rejoins"]) == 1
    rejoin = rep["rejoins"][0]
    # Lost after 3 s of silence, rejoined later; the gap runs from the first master's
    # last accepted packet to the new session.
    assert rejoin["rejoined_at"] > rejoin["lost_at"] >= 500
    assert rejoin["gap_steps"] >= rejoin["rejoined_at"] - rejoin["lost_at"]
    master = json.loads((tmp_path / "master.json").read_text())
    assert master["first_step"] >= rejoin["rejoined_at"]  # it joined the slave's run
    assert master["steps_done"] == 20000 - master["first_step"]
    assert rep["counts"]["accepted"] > 0 and rep["counts"]["hello"] >= 2
