"""The hands' plans made chunk by chunk as a run goes: the same numbers, bit for bit, as
a plan of the whole run drawn up front (written out here), and memory that does not grow
with the run's length."""

from __future__ import annotations

import dataclasses
import gc
import tracemalloc

import numpy as np
import pytest

from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.engine import loop as loop_module
from telehaptic_mj.engine.actors import _across, build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.world import hands, trainee
from telehaptic_mj.world.curves import _CHUNK as CURVE_CHUNK
from telehaptic_mj.world.hands import PLAN_CHUNK

SEEDS = (0, 7)
DURATION = 40.0
"""[s] 40,000 steps: two whole chunks of the plan and a part of one."""


def _whole_trainer(c, n: int, h: float) -> tuple[np.ndarray, ...]:
    """The trainer's intent, velocity and tangent of every step in one evaluation."""
    curve = c.curve if c.curve is not None else c.path_curve
    prog, rate, _ = c.plan().progress(np.arange(n) * h)
    pts, tan = curve.point_and_tangent_at(prog * curve.length)
    offset = curve.ride_offset(TIP_RADIUS)
    if offset > 0.0:
        pts = pts + (offset - c.press_depth) * np.asarray(curve.touch_normal, dtype=float)
    return pts, tan * (rate * curve.length)[:, None], tan


def _whole_trainee(rng, n: int, h: float, b, across: np.ndarray) -> tuple[np.ndarray, ...]:
    """One seed's wander and pushes drawn for the whole run at once: the noise of every
    step, the wander's start, then the pushes' starts, signs and peaks."""
    a = np.exp(-h / b.wander_time)
    noise = rng.standard_normal((n, 1, 3)) * (b.wander_std * np.sqrt(1 - a * a))
    w = rng.standard_normal((1, 3)) * b.wander_std
    wander = np.empty((n, 1, 3))
    for i in range(n):
        w = a * w + noise[i]
        wander[i] = w
    push = np.zeros((n, 1, 3))
    width = int(round(b.push_time / h))
    pulse = 0.5 * (1.0 - np.cos(2.0 * np.pi * np.arange(width) / (width - 1)))
    n_push = min(int(round(b.push_rate * n * h)), n // width)
    starts = np.sort(rng.integers(0, n - n_push * width + 1, size=n_push))
    for start in starts + width * np.arange(n_push):
        sign = rng.choice((-1.0, 1.0))
        peak = b.push_force * rng.uniform(0.75, 1.0)
        stop = min(start + width, n)
        push[start:stop, 0] += (sign * peak * pulse[: stop - start])[:, None] * across[start:stop]
    return wander, push


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_numpy_draws_split_in_two_give_the_numbers_and_state_of_one_draw() -> None:
    # What the chunked wander relies on: standard_normal of (n, 1, 3) drawn as n1 + n2 rows.
    for n1 in (1, 999, PLAN_CHUNK):
        one, two = np.random.default_rng(3), np.random.default_rng(3)
        whole = one.standard_normal((30_000, 1, 3))
        parts = np.concatenate([two.standard_normal((n1, 1, 3)),
                                two.standard_normal((30_000 - n1, 1, 3))])
        assert _same_bits(whole, parts)
        assert one.bit_generator.state == two.bit_generator.state


def test_the_plan_chunk_keeps_the_curves_inversion_batches() -> None:
    assert PLAN_CHUNK % CURVE_CHUNK == 0


@pytest.mark.parametrize("case", ["3", "3field"])
def test_chunked_plans_equal_a_whole_run_draw_bit_for_bit(case: str) -> None:
    c = case_config(case, duration=DURATION, seeds=SEEDS)
    actors = build_actors(c)
    n, h = actors.n_steps, actors.h
    assert n > 2 * PLAN_CHUNK and n % PLAN_CHUNK  # whole chunks and a part of one
    target, vel, tan = _whole_trainer(c, n, h)
    across = _across(c.curve, tan)
    want = [_whole_trainee(np.random.default_rng(s), n, h, c.behaviour, across) for s in SEEDS]
    wander = np.concatenate([w for w, _ in want], axis=1)
    push = np.concatenate([p for _, p in want], axis=1)
    assert np.count_nonzero(push) > 0
    # The chunks as the loop takes them, in order.
    got = [], [], [], []
    for c0 in range(0, n, PLAN_CHUNK):
        _, pts, v, _, _ = actors.trainer.chunk(c0)
        _, w, p = actors.trainee.chunk(c0)
        for out, x in zip(got, (pts, v, w, p), strict=True):
            out.append(x.copy())
    for name, x, y in zip(("target", "target_vel", "wander", "push"), got,
                          (target, vel, wander, push), strict=True):
        assert _same_bits(np.concatenate(x), y), name
    # The whole-run views, and a second pass from the start (a second run).
    assert _same_bits(actors.trainer.target, target)
    assert _same_bits(actors.trainee.wander, wander)
    assert _same_bits(actors.trainee.chunk(0)[1], wander[:PLAN_CHUNK])


def test_a_free_space_trainee_goes_along_passively() -> None:
    c = case_config("3", duration=2.0)
    free = build_actors(dataclasses.replace(c, curve=None, path_curve=c.curve))
    assert not free.trainee.wander.any() and not free.trainee.push.any()


def _peak(run) -> int:
    # Garbage left by earlier work (cycles not yet collected) is freed during a run at the
    # collector's whim and moves the peak by tens of kB: collect it first, so the peak is
    # the run's own.
    gc.collect()
    tracemalloc.start()
    try:
        run()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_the_hands_memory_does_not_grow_with_the_run() -> None:
    # The actors of a 100 s and a 300 s run, every chunk of both hands made in order (what
    # the loop asks for): a plan drawn up front would hold 104 B a step (20.8 MB more for
    # the longer run); chunk by chunk the peak is the same but for the push list (a start
    # and an amplitude per push, 16 B every 4 s) and allocator noise. Bound: 1 B a step.
    def hands_of(duration: float) -> None:
        actors = build_actors(case_config("3", duration=duration))
        for c0 in range(0, actors.n_steps, PLAN_CHUNK):
            actors.trainer.chunk(c0)
            actors.trainee.chunk(c0)

    hands_of(1.0)  # imports and caches outside the measurement
    growth = (_peak(lambda: hands_of(300.0)) - _peak(lambda: hands_of(100.0))) / 200_000
    assert growth < 1.0, f"{growth:.2f} B per step"


def test_a_bounded_run_grows_by_its_decimated_trace_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    # A whole bounded run, its actors included, 5 s and 15 s, with small chunks so the
    # fixed buffers (the log chunk, a plan chunk) do not hide the growth. It keeps every
    # 10th row of its trace in float32: 79 columns, 31.6 B a step, 31.6 kB a simulated
    # second; plans held whole would add 104 kB a second. Bound: 50 kB a second.
    monkeypatch.setattr(loop_module, "CHUNK_STEPS", 700)
    monkeypatch.setattr(hands, "PLAN_CHUNK", 1024)
    monkeypatch.setattr(trainee, "PLAN_CHUNK", 1024)

    def run(duration: float) -> None:
        loop = loop_module.TelehapticLoop(build_actors(case_config("3", duration=duration)))
        result = loop.run(bounded=True)
        # The small chunks were the run's: its log streamed (a 5 s run, under the default
        # chunk, would not) and both hands' last plan chunks start on 1,024 steps.
        last = loop.actors.n_steps - 1
        assert result.metrics is not None
        assert loop.actors.trainer.chunk(last)[0] == loop.actors.trainee.chunk(last)[0] == (
            last // 1024 * 1024)

    run(1.1)  # kernels and imports outside the measurement
    per_second = (_peak(lambda: run(15.0)) - _peak(lambda: run(5.0))) / 10.0
    assert per_second < 50_000, f"{per_second:.0f} B per simulated second"
