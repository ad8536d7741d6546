"""``telehaptic view --web`` stopped by a signal to its own process stops Rerun's servers
and frees both ports; Rerun's INFO lines stay off unless ``--verbose``."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from procs import processes_naming

from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.outputs import recording, viewer

START_TIMEOUT = 120.0 * max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))
"""[s] How long the servers may take to listen on a loaded machine (as the browser test)."""
FREED_TIMEOUT = 15.0
"""[s] How long the ports may take to be free after the command exits: the viewer gets
5 s to end after SIGTERM before it is killed (viewer.STOP_TIMEOUT), plus margin."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _bindable(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((viewer.BIND, port))
        except OSError:
            return False
        return True


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("view") / "case3.rrd"
    recording.record_run(simulate(case_config("3", duration=0.2)), path, "3", strict=True)
    return path


def _serve(path: Path, *extra: str) -> tuple[subprocess.Popen, int, int]:
    port, grpc = _free_port(), _free_port()
    env = {**os.environ, "BROWSER": "true"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "telehaptic_mj", "view", str(path), "--web", "--port", str(port),
         "--grpc-port", str(grpc), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    end = time.monotonic() + START_TIMEOUT
    while not (_listening(port) and _listening(grpc)):
        assert proc.poll() is None, f"view exited with {proc.returncode} before serving"
        assert time.monotonic() < end, "the servers did not start"
        time.sleep(0.2)
    return proc, port, grpc


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_to_view_alone_stops_the_servers_and_frees_both_ports(
        rrd: Path, sig: int, code: int) -> None:
    proc, port, grpc = _serve(rrd)
    try:
        os.kill(proc.pid, sig)  # the process alone, not its group
        assert proc.wait(timeout=FREED_TIMEOUT) == code
        end = time.monotonic() + FREED_TIMEOUT
        while not (_bindable(port) and _bindable(grpc)) and time.monotonic() < end:
            time.sleep(0.2)
        assert _bindable(port) and _bindable(grpc)
        assert processes_naming(rrd) == []  # no viewer left running on the file
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in processes_naming(rrd):
            os.kill(pid, signal.SIGKILL)
        proc.communicate()


def test_rerun_info_lines_are_off_unless_verbose(rrd: Path) -> None:
    proc, _, _ = _serve(rrd)
    time.sleep(2.0)  # Rerun logs its INFO lines as its servers start
    os.kill(proc.pid, signal.SIGTERM)
    out, err = proc.communicate(timeout=FREED_TIMEOUT)
    assert len(out.splitlines()) == 1 and out.startswith("telehaptic view: serving")
    assert "INFO" not in err and "INFO" not in out
    proc, _, _ = _serve(rrd, "--verbose")
    time.sleep(2.0)
    os.kill(proc.pid, signal.SIGTERM)
    out, err = proc.communicate(timeout=FREED_TIMEOUT)
    assert "INFO" in err + out  # the check above can see them when they are there
