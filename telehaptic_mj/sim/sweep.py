"""Parameter sweeps: a grid of case runs in parallel processes, one table of metrics.

* :func:`make_spec` — a checked :class:`telehaptic_mj.sim.grid.SweepSpec`: every point's
  run configuration is built once before the first run, so a bad grid costs no simulation;
* :func:`point_config` — the :class:`telehaptic_mj.sim.config.RunConfig` of one point;
* :func:`run_point` — one run (one simulation, ``nthread = 1``) as a flat row: the point
  (index, case, seed, parameters), ``status`` ("ok", "failed", or "suspect": finite but
  physically implausible, :mod:`telehaptic_mj.sim.plausibility`), ``error`` (the
  failure's or the suspicion's one-line reason, empty when ok), its wall time and its metrics
  (:func:`telehaptic_mj.sim.metrics.case_metrics` + ``summarize``); a point that goes
  unstable or raises is a failed row and the sweep goes on;
* :func:`run_sweep` — every point, on ``jobs`` processes.

With ``jobs > 1`` the points run in a :class:`concurrent.futures.ProcessPoolExecutor` of
``spawn``-ed workers, each importing the package once and then running points one after
another: spawn rather than fork, because the parent already runs library threads
(OpenBLAS) that a fork would copy in whatever state they are in. ``jobs = 1`` runs in the
calling process.
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from telehaptic_mj.errors import OptionError, TelehapticError
from telehaptic_mj.sim.cases import CASES, case_config, curves_for
from telehaptic_mj.sim.config import RunConfig
from telehaptic_mj.sim.experiment import suspect_reason
from telehaptic_mj.sim.grid import MAX_POINTS, PARAMS, SweepPoint, SweepSpec, flatten
from telehaptic_mj.sim.loop import simulate
from telehaptic_mj.sim.metrics import case_metrics, summarize
from telehaptic_mj.world.curve_files import load_curve
from telehaptic_mj.world.curves import Curve


def make_spec(
    cases: Sequence[str],
    params: Iterable[tuple[str, tuple[float, ...]]],
    seeds: Sequence[int],
    duration: float,
    curve_path: str | os.PathLike[str] | None = None,
    speed: float = 1.0,
) -> SweepSpec:
    """A checked :class:`SweepSpec`: known cases, no parameter twice, a sane grid size;
    every point's run configuration is built once here, so nothing fails later for a
    reason that could be known now (raises :class:`OptionError`, or a curve file's
    :class:`CurveFileError`)."""
    for key in cases:
        if key not in CASES:
            raise OptionError(f"--case {key}: unknown case; choose from {', '.join(CASES)}")
    if len(set(cases)) != len(cases):
        raise OptionError(f"--case: a case appears twice in {','.join(cases)}")
    params = tuple(params)
    names = [n for n, _ in params]
    for name in names:
        if names.count(name) > 1:
            raise OptionError(f"--param {name}: given twice; list all its values in one --param")
    if not seeds:
        raise OptionError("--seeds: at least one seed is needed")
    if len(set(seeds)) != len(seeds):
        raise OptionError(f"--seeds: a seed appears twice in {list(seeds)}")
    n = len(cases) * len(seeds) * math.prod(len(v) for _, v in params)
    if n > MAX_POINTS:
        raise OptionError(f"the grid has {n} points; at most {MAX_POINTS} in one sweep")
    spec = SweepSpec(
        tuple(cases),
        params,
        tuple(seeds),
        duration,
        None if curve_path is None else str(curve_path),
        speed,
    )
    curves = _curves(spec.curve_path, spec.cases)
    for point in spec.points():
        try:
            point_config(point, curves, duration, speed)
        except OptionError as exc:
            raise OptionError(f"{point.label()}: {exc}") from None
    return spec


@functools.lru_cache(maxsize=16)
def _curves(
    curve_path: str | None, cases: tuple[str, ...] = tuple(CASES)
) -> tuple[Curve | None, Curve | None]:
    """The (spheres, tube) the sweep's ``cases`` use (only those), loaded once per process
    (:func:`telehaptic_mj.sim.cases.curves_for`); a case the curve does not allow is an
    :class:`OptionError`."""
    curves, skipped = curves_for(cases, None if curve_path is None else load_curve(curve_path))
    for key, why in skipped.items():
        raise OptionError(f"--case {key} on --curve {curve_path}: {why}")
    return curves


def point_config(
    point: SweepPoint, curves: tuple[Curve, Curve], duration: float, speed: float = 1.0
) -> RunConfig:
    """The :class:`RunConfig` of one point: ``duration`` [s] and the trainer's ``speed``
    (x the thesis's), then the point's parameters."""
    config = case_config(
        point.case, curves, duration=duration, speed=speed, seeds=(point.seed,), nthread=1
    )
    for name, value in point.params:
        config = PARAMS[name].apply(config, value)
    return config


def run_point(
    point: SweepPoint, duration: float, curve_path: str | None, speed: float = 1.0
) -> dict[str, Any]:
    """Run one point and return its row; never raises for a failing run (module docstring)."""
    row: dict[str, Any] = {"index": point.index, "case": point.case, "seed": point.seed}
    row.update(dict(point.params))
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {}
    try:
        config = point_config(point, _curves(curve_path, (point.case,)), duration, speed)
        result = simulate(config)
        metrics = flatten(summarize(case_metrics(result)))
        failure = result.failure
        suspect = suspect_reason(result)
        row["status"] = "failed" if failure is not None else "suspect" if suspect else "ok"
        row["error"] = str(failure) if failure is not None else suspect or ""
        row["steps"] = result.trace.steps_done
    except TelehapticError as exc:
        row.update(status="failed", error=str(exc), steps=0)
    except Exception as exc:  # noqa: BLE001 - one bad point must not stop the sweep
        message = " ".join(str(exc).split())  # one line in the table
        row.update(status="failed", error=f"{type(exc).__name__}: {message}", steps=0)
    row["wall_s"] = time.perf_counter() - t0
    row.update(metrics)
    return row


def run_sweep(
    spec: SweepSpec,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
    start_method: str = "spawn",
) -> list[dict[str, Any]]:
    """Run every point of ``spec`` on ``jobs`` processes; rows in grid order.

    ``progress(done, total)`` is called as points finish. With ``jobs > 1`` and the
    ``spawn`` start method, a script calling this must guard its entry point with
    ``if __name__ == "__main__":`` (the workers import the main module).
    """
    points = spec.points()
    total = len(points)
    rows: list[dict[str, Any] | None] = [None] * total
    if progress is not None:
        progress(0, total)
    if jobs <= 1:
        for k, point in enumerate(points):
            rows[point.index] = run_point(point, spec.duration, spec.curve_path, spec.speed)
            if progress is not None:
                progress(k + 1, total)
        return rows  # type: ignore[return-value]
    context = multiprocessing.get_context(start_method)
    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=jobs, mp_context=context, initializer=_worker_init
    )
    try:
        futures = {
            pool.submit(run_point, p, spec.duration, spec.curve_path, spec.speed): p
            for p in points
        }
        for done, future in enumerate(concurrent.futures.as_completed(futures), start=1):
            point = futures[future]
            try:
                rows[point.index] = future.result()
            except concurrent.futures.process.BrokenProcessPool:
                # A worker died (killed, out of memory): the pool cannot run the rest.
                for f, p in futures.items():
                    if rows[p.index] is None:
                        rows[p.index] = _lost(p, "worker process died before finishing")
                        f.cancel()
                break
            if progress is not None:
                progress(done, total)
    except BaseException:
        # Ctrl-C (or any error here): stop now. The workers ignore SIGINT (their points
        # would otherwise fail one by one while the pool hands them the next), so end
        # them; shutdown alone would wait for the points they are running.
        workers = getattr(pool, "_processes", None) or {}  # no public API before 3.14
        for proc in list(workers.values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return rows  # type: ignore[return-value]


def _worker_init() -> None:
    """In each worker: leave Ctrl-C to the parent, which ends the workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _lost(point: SweepPoint, why: str) -> dict[str, Any]:
    row: dict[str, Any] = {"index": point.index, "case": point.case, "seed": point.seed}
    row.update(dict(point.params))
    row.update(status="failed", error=why, steps=0, wall_s=0.0)
    return row


