"""Honest progress: a bar on a terminal, occasional lines elsewhere, a compile announced
before it starts, and a large run's estimate before its first step."""

from __future__ import annotations

import io

import numpy as np
import pytest

from telehaptic_mj.cli import main, progress
from telehaptic_mj.engine.trace import bytes_per_step


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_progress_is_an_occasional_line(monkeypatch) -> None:
    clock = [0.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    out = io.StringIO()
    bar = progress.Progress(stream=out)
    for i in range(1001):  # 1000 updates over 50 s
        clock[0] = 0.05 * i
        bar.update("cases", i, 1000)
    bar.update("figures", 0, 5)
    bar.update("figures", 5, 5)
    bar.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[0].startswith("cases: 0 %") and lines[-3].startswith("cases: 100 %")
    # The start, one line each 15 s (15, 30, 45 s) and the end; then the next stage's two.
    assert len(lines) == 1 + 3 + 1 + 2 and lines[-1].startswith("figures: 100 %")


def test_on_a_terminal_progress_is_one_redrawn_bar() -> None:
    out = _Terminal()
    bar = progress.Progress(stream=out)
    bar.update("cases", 1, 2)
    bar.update("cases", 2, 2)
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("100.0%\n") and text.count("\n") == 1


def test_quiet_progress_writes_nothing() -> None:
    out = _Terminal()
    bar = progress.Progress(enabled=False, stream=out)
    bar.update("cases", 1, 2)
    bar.close()
    assert out.getvalue() == ""


def test_a_compile_is_announced_before_it_starts(monkeypatch) -> None:
    from telehaptic_mj.experiments import ahead

    out = io.StringIO()
    seen: list[str] = []
    monkeypatch.setattr(ahead, "kernels_to_compile", lambda: ["loop"])
    monkeypatch.setattr(ahead, "compile_ahead", lambda: seen.append(out.getvalue()))
    progress.compile_first("sweep", stream=out)
    assert seen and seen[0].startswith("telehaptic sweep: compiling the 1 kHz loop")


def test_the_trace_size_per_step_is_what_a_run_holds() -> None:
    from telehaptic_mj.experiments.experiment import run_cases

    tr = run_cases(["3"], duration=0.05, seeds=(0, 1))[0].result.trace
    held = sum(v.nbytes for v in vars(tr).values() if isinstance(v, np.ndarray))
    n_sim = tr.tip_slave.shape[1]
    assert held == (8 + bytes_per_step(tr.qpos.shape[2]) * n_sim) * tr.steps_done


def test_a_large_run_says_its_estimate_before_it_starts(tmp_path, monkeypatch, capsys) -> None:
    from telehaptic_mj.experiments import experiment

    started: list[str] = []

    def stop(*args, **kwargs):
        started.append(capsys.readouterr().err)
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment, "run_cases", stop)
    code = main(["run", "--all", "--duration", "1800", "--no-probe", "--quiet",
                 "--trace", str(tmp_path / "t.npz")])
    assert code == 130 and started
    line = next(x for x in started[0].splitlines() if "a large run" in x)
    # Every case of --all x 1.8e6 steps x (the trace's and the file's bytes per step).
    from telehaptic_mj.cli.options import all_cases

    n_cases = len(all_cases())
    assert "GB of memory" in line and f" h ({n_cases} simulations of 1800 s" in line


@pytest.mark.parametrize(("held", "seconds", "said"), [(1e9, 100.0, False), (3e9, 1.0, True),
                                                       (0.0, 3000.0, True)])
def test_only_a_large_run_is_warned_about(held: float, seconds: float, said: bool) -> None:
    out = io.StringIO()
    assert progress.warn_if_large("run", seconds, 1, held, stream=out) is said
    assert bool(out.getvalue()) is said
