"""Sweeps on a Ray cluster (``telehaptic sweep --cluster local``; the ``cluster`` extra).

Claims: a sweep through a local Ray instance writes the in-process sweep's CSV bit for bit
(timing cells aside), a failed point included, and prints the same summary; Ctrl-C during
it writes the finished points and marks the rest incomplete, exits 130 with one line and
leaves no Ray instance running; without Ray, or with an address that is malformed or
where nothing answers, --cluster is refused with one line.
Each test starts its own local instance (a few seconds on two cores): the grid is small.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from sweep_stubs import InterruptAfterFirst

from telehaptic_mj.cli import main
from telehaptic_mj.sweeps.cluster import ray_available

needs_ray = pytest.mark.skipif(
    not ray_available(), reason="Ray is not installed (pip install '.[cluster]')"
)

TIMING = {"wall_s", "realtime_factor"}

# trainee_mass changes the model: two batches; trainee_b = 500 N s/m on the 10 g hand is
# an explicit damper far past h B / m < 2 and goes unstable in a few steps.
GRID = ["--case", "1", "--param", "trainee_b=6.45,500", "--param", "trainee_mass=0.01,0.554",
        "--duration", "1.1", "--jobs", "2", "--quiet"]


def _call(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _untimed(text: str) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in TIMING}
            for r in csv.DictReader(io.StringIO(text))]


@needs_ray
def test_a_sweep_on_a_local_ray_instance_writes_the_in_process_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    here, there = tmp_path / "here.csv", tmp_path / "ray.csv"
    assert _call(["sweep", *GRID, "--out", str(here)]) == 3
    local = capsys.readouterr()
    assert _call(["sweep", *GRID, "--cluster", "local", "--out", str(there)]) == 3
    remote = capsys.readouterr()
    a, b = here.read_text(), there.read_text()
    assert a.splitlines()[0] == b.splitlines()[0]  # the same columns in the same order
    assert _untimed(a) == _untimed(b)
    assert [r["status"] for r in _untimed(b)] == ["ok", "ok", "failed", "ok"]
    # The same failed-point lines on stderr, one per failed point.
    assert local.err == remote.err and len(remote.err.splitlines()) == 1
    assert "on the cluster (2 CPUs): 3 ok, 1 failed" in remote.out

    import ray

    assert not ray.is_initialized()  # the local instance is stopped after the sweep


@needs_ray
def test_ctrl_c_on_the_cluster_keeps_finished_points_and_stops_the_instance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import ray

    import telehaptic_mj.cli.sweep as cli_sweep

    out = tmp_path / "grid.csv"
    monkeypatch.setattr(cli_sweep, "Progress", InterruptAfterFirst)
    argv = [a for a in GRID if a != "--quiet"]
    assert _call(["sweep", *argv, "--cluster", "local", "--out", str(out)]) == 130
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("telehaptic sweep: interrupted; wrote")
    status = [r["status"] for r in csv.DictReader(io.StringIO(out.read_text()))]
    assert len(status) == 4 and "incomplete" in status and "ok" in status
    assert not ray.is_initialized()


def test_without_ray_the_cluster_option_is_refused_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import telehaptic_mj.sweeps.cluster as cluster

    monkeypatch.setattr(cluster, "ray_available", lambda: False)
    out = tmp_path / "s.csv"
    assert _call(["sweep", *GRID, "--cluster", "local", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "[cluster]" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("address", "words"),
    [("nohost", "HOST:PORT"), ("127.0.0.1:0", "HOST:PORT"), ("127.0.0.1:x", "HOST:PORT"),
     ("127.0.0.1:1", "no Ray head answers")],
)
def test_a_bad_or_silent_cluster_address_is_refused_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str, words: str
) -> None:
    out = tmp_path / "s.csv"
    assert _call(["sweep", *GRID, "--cluster", address, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and words in err and f"--cluster {address}" in err
    assert not out.exists()
