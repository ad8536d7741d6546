"""A bounded-memory run: its metrics, accumulated chunk by chunk, equal those of the whole
trace; its decimated trace is the full trace's every 10th row; its memory does not grow
with every step."""

from __future__ import annotations

import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.engine import loop as loop_module
from telehaptic_mj.engine.loop import TelehapticLoop, simulate
from telehaptic_mj.engine.metrics import (
    LIMIT_CYCLE_SMOOTH,
    LIMIT_CYCLE_WINDOW,
    StreamingMetrics,
    case_metrics,
    limit_cycle_time,
)
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.world import hands, trainee

EXACT = ("max_tip_error_mm", "contact_fraction", "slave_contact_fraction", "max_torque_ratio",
         "saturated_fraction", "limit_cycle_s", "max_penetration_mm", "max_tube_escape_mm",
         "max_path_deviation_mm", "rls_coefficients")
"""Maxima, counts and the last row: the same numbers whichever way the rows are grouped."""
SUMMED = ("relative_tracking_error", "rms_joint_error_rad", "rms_tip_error_mm",
          "rms_torque_step_n_m")
"""Means of squares: sums carried over chunks, equal to rounding. 1e-12 relative: a sum of
a few thousand positive terms in another order differs by ~n eps = 1e-13 at most."""


@pytest.fixture
def small_chunks(monkeypatch: pytest.MonkeyPatch) -> int:
    """Chunks of 700 steps, so a 3 s run crosses several chunk boundaries (one not a
    multiple of the decimation)."""
    monkeypatch.setattr(loop_module, "CHUNK_STEPS", 700)
    return 700


@pytest.mark.parametrize("case", ["3", "4"])
def test_bounded_run_has_the_metrics_of_the_whole_trace(small_chunks: int, case: str) -> None:
    config = case_config(case, duration=3.0)
    full = simulate(config)
    bounded = simulate(config, bounded=True)
    assert full.metrics is None and bounded.metrics is not None
    assert bounded.steps_done == full.steps_done == 3000
    want, got = case_metrics(full), case_metrics(bounded)
    assert set(got) == set(want)
    for key in EXACT:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for key in SUMMED:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=0, err_msg=key)
    if case == "4":  # the tube's own metrics are numbers, not nan
        assert np.isfinite(got["max_tube_escape_mm"]).all()


def test_bounded_run_steps_exactly_as_the_full_one_and_keeps_every_10th_row(
    small_chunks: int,
) -> None:
    config = case_config("3", duration=2.5, seeds=(0, 1))
    full = simulate(config).trace
    kept = simulate(config, bounded=True).trace
    assert kept.every == loop_module.TRACE_EVERY == 10
    np.testing.assert_array_equal(kept.time, full.time[::10])
    # Kept in single precision: the full trace's rows rounded to float32.
    for name in ("tip_master", "tip_slave", "theta_slave", "tau_slave", "qpos"):
        np.testing.assert_array_equal(getattr(kept, name),
                                      getattr(full, name)[::10].astype(np.float32))


def test_a_short_bounded_run_keeps_its_whole_trace() -> None:
    # A run within one chunk is the plain run: the same trace, the metrics from it.
    config = case_config("2", duration=0.5)
    result = simulate(config, bounded=True)
    assert result.metrics is None and result.trace.every == 1
    assert result.trace.steps_done == 500


def test_limit_cycle_found_across_chunk_boundaries_at_the_whole_series_time() -> None:
    h = 1e-3
    rng = np.random.default_rng(0)
    n = 5000
    limit = np.array([1.0, 1.0, 1.0])
    tau = 0.01 * rng.standard_normal((n, 2, 3))
    # Simulation 1 chatters between the limits from step 2345 on: bang-bang every step.
    tau[2345:, 1, 2] = np.where(np.arange(n - 2345) % 2 == 0, 1.0, -1.0)
    want = limit_cycle_time(tau, limit, h)
    assert np.isnan(want[0]) and np.isfinite(want[1])
    for chunk in (97, 700, 2345, 4999):
        acc = StreamingMetrics(None, limit, h, 2)
        for start in range(0, n, chunk):
            rows = tau[start : start + chunk]
            acc._limit_cycle(rows)
            acc.n += rows.shape[0]
        np.testing.assert_array_equal(acc.cycle, want, err_msg=f"chunks of {chunk}")
    # The window sizes the streaming code overlaps by.
    assert acc.w == round(LIMIT_CYCLE_WINDOW / h) and acc.k == round(LIMIT_CYCLE_SMOOTH / h)


def test_bounded_memory_grows_far_slower_than_the_trace(
    small_chunks: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Peak traced allocation while running, for 2 s and 6 s: a full trace grows by ~0.8 kB
    # per step (the log row and the metrics' temporaries); the bounded run by its kept rows
    # (~32 B per step). The hands make their plans in the run, a chunk at a time: chunks
    # of 1,024 steps, so a plan chunk (and the curve's inversion temporaries, ~1.8 kB a
    # step of a chunk) is the same size in both runs, as in a long run.
    monkeypatch.setattr(hands, "PLAN_CHUNK", 1024)
    monkeypatch.setattr(trainee, "PLAN_CHUNK", 1024)

    def peak(duration: float, bounded: bool) -> int:
        loop = TelehapticLoop(loop_module.build_actors(case_config("3", duration=duration)))
        tracemalloc.start()
        try:
            result = loop.run(bounded=bounded)
            case_metrics(result)
            peak_bytes = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        # The hands made their plans in the small chunks: the last starts on 1,024.
        last = loop.actors.n_steps - 1
        assert loop.actors.trainer.chunk(last)[0] == loop.actors.trainee.chunk(last)[0]
        assert loop.actors.trainee.chunk(last)[0] == last // 1024 * 1024 > 0
        return peak_bytes

    growth_full = (peak(6.0, False) - peak(2.0, False)) / 4000
    growth_bounded = (peak(6.0, True) - peak(2.0, True)) / 4000
    # Bytes per step. The full log alone is 632 B a step (79 columns); the peaks also
    # hold the metrics' temporaries, so the difference is compared with margin: the check can
    # tell the two apart.
    assert growth_full > 400, f"{growth_full:.0f} B per step"
    assert growth_bounded < 150, f"{growth_bounded:.0f} B per step"
    assert growth_full > 3 * growth_bounded


def test_a_fresh_install_lists_the_loop_as_left_to_compile(tmp_path: Path) -> None:
    import subprocess
    import sys

    # A fresh build folder (a fresh install): the loop's step, the IK and the trainee's
    # wander are still to compile (tests/test_aot.py builds them and checks that none is
    # left).
    code = ("from telehaptic_mj.experiments.ahead import kernels_to_compile\n"
            "print('\\n'.join(kernels_to_compile()))\n")
    env = {**os.environ, "TELEHAPTIC_AOT_DIR": str(tmp_path / "aot")}
    fresh = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, check=True).stdout.split()
    assert fresh == ["telehaptic_mj.engine.drive._drive",
                     "telehaptic_mj.devices.closedform._ik_kernel",
                     "telehaptic_mj.world.trainee.wander_kernel"]
