"""The link as two processes over loopback UDP: the handshake, the packet counts, the slave
following (bit for bit as the lockstep run in one process), a refused mismatch, and a
master killed mid-run."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.lockstep import run_lockstep

EXE = [sys.executable, "-m", "telehaptic_mj", "link"]


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pair(tmp: Path, slave_opts: list[str], master_opts: list[str], **kw):
    port = _port()
    slave = subprocess.Popen(
        EXE + ["slave", "--listen", str(port), "--json", str(tmp / "slave.json"), "--trace",
               str(tmp / "slave.npz")] + slave_opts,
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, **kw)
    master = subprocess.Popen(
        EXE + ["master", "--peer", f"127.0.0.1:{port}", "--json", str(tmp / "master.json")]
        + master_opts, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, **kw)
    return slave, master


def test_two_processes_over_loopback_follow_bit_for_bit_as_one_process(tmp_path: Path) -> None:
    # A long peer timeout: on a loaded machine a side may stall for seconds, and this test
    # is about the exchange, not about losing a peer.
    opts = ["--coupling", "tdpa", "--duration", "0.8", "--delay", "40", "--jitter", "0.2",
            "--loss", "0.05", "--burst", "4", "--peer-timeout", "60"]
    slave, master = _pair(tmp_path, opts, opts)
    out_m, err_m = master.communicate(timeout=300)
    out_s, err_s = slave.communicate(timeout=300)
    assert (master.returncode, slave.returncode) == (0, 0), err_m + err_s
    rep_s = json.loads((tmp_path / "slave.json").read_text())
    rep_m = json.loads((tmp_path / "master.json").read_text())
    assert rep_s["steps_done"] == rep_m["steps_done"] == 800
    assert rep_s["sent"] == rep_m["sent"] == 800
    # The same run in one process, through the same seeded channel both ways.
    ch = ChannelModel(delay=40 / 2e3, jitter=0.2, loss=0.05, burst=4.0)
    ref = run_lockstep(case_config("3", duration=0.8, seeds=(0,), compensation="none"),
                       LinkSettings(coupling="tdpa", playout=ch.delay * 1.2), ch, ch)
    tr = np.load(tmp_path / "slave.npz")
    assert np.array_equal(tr["tip"], ref.trace.tip_slave[:, 0])
    assert np.array_equal(tr["tau"], ref.trace.tau_slave[:, 0])
    # The packet counts: what the channel let through, as in one process.
    for key, want in ref.counts_slave[0].as_dict().items():
        if key not in ("hello", "ticks", "bye"):
            assert rep_s["counts"][key] == want, key
    assert 700 < rep_s["counts"]["accepted"] < 800  # 5 % lost
    # The ticks came over the stream: fewer than the steps (a side runs ahead of its peer
    # by up to the one-way delay), none counted as dropped.
    assert 0 < rep_s["counts"]["ticks"] < 800 and rep_s["counts"]["hello"] >= 1
    # The slave follows: within 3 mm of the master (0.8 s, the trainer just starting).
    err = np.linalg.norm(ref.trace.tip_master[:, 0] - tr["tip"], axis=-1)
    assert err.max() < 3e-3


def test_a_mismatched_configuration_is_refused_in_one_line(tmp_path: Path) -> None:
    slave, master = _pair(tmp_path, ["--coupling", "tdpa", "--duration", "0.5"],
                          ["--coupling", "wave", "--duration", "0.5"])
    _, err_m = master.communicate(timeout=300)
    _, err_s = slave.communicate(timeout=300)
    assert master.returncode == 2 and slave.returncode == 2
    for err in (err_m, err_s):
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "handshake refused" in lines[0], err
        # It names the option that differs, and only that one.
        assert "'s --coupling differs from this side's" in lines[0], err
        assert "--duration" not in lines[0], err
    assert not (tmp_path / "slave.json").exists()


def test_killing_the_master_ramps_the_slave_down_and_it_exits_cleanly(tmp_path: Path) -> None:
    # Once the slave says the link is up (the master's first packet, 150 ms in), the run
    # is under way; then the master is killed.
    opts = ["--duration", "30", "--delay", "300", "--peer-timeout", "3"]
    slave, master = _pair(tmp_path, opts + ["--ramp", "100", "--silence", "100"], opts)
    try:
        deadline = time.monotonic() + 300
        lines = []
        while time.monotonic() < deadline:
            line = slave.stderr.readline()
            lines.append(line)
            if "link up" in line or not line:
                break
        assert any("link up" in ln for ln in lines), lines
        time.sleep(1.0)
        os.kill(master.pid, signal.SIGKILL)
        out, err = slave.communicate(timeout=120)
    finally:
        for p in (master, slave):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert slave.returncode == 3, err
    last = [ln for ln in err.splitlines() if ln.strip()][-1]
    assert "the master went silent" in last and "ramped to zero over 100 ms" in last
    rep = json.loads((tmp_path / "slave.json").read_text())  # complete, parseable
    lost = rep["peer_lost_at"]
    assert lost is not None and rep["steps_done"] < 30000
    ramp = np.load(tmp_path / "slave.npz")["ramp"]
    # The ramp: whole force until the silence (100 ms without a packet), then down to
    # zero by no more than 1 ms / 100 ms a step, at zero by the end. The slave is at most
    # a step behind the master in lockstep, so it is lost at about the master's last step,
    # whose packets it would have played 150 ms later: silence 100 ms after the last one
    # played, zero 100 ms after that.
    assert ramp[-1] == 0.0
    assert np.abs(np.diff(ramp)).max() <= 1e-3 / 0.1 + 1e-12
    assert np.all(ramp[:lost] == 1.0)  # before the first packet the link is not silent
    down = np.flatnonzero(ramp < 1.0)
    first = down[down > lost][0]
    zero = np.flatnonzero(ramp == 0.0)
    assert zero[zero > first][0] - first <= 100 + 1
    assert first - lost <= 150 + 100 + 1
    # Nothing half-written beside the outputs.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["slave.json", "slave.npz"]
