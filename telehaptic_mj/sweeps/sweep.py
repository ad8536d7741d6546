"""Parameter sweeps: a grid of case runs, batched, on processes or a cluster; one table.

* :func:`make_spec` — a checked :class:`telehaptic_mj.sweeps.grid.SweepSpec`: every point's
  run configuration is built once before the first run, so a bad grid costs no simulation;
* :func:`point_config` — the :class:`telehaptic_mj.engine.config.RunConfig` of one point;
* :func:`plan_batches` — the points grouped into batches of one scene (:data:`ROW_PARAMS`);
* :func:`run_batch` — one batch as one ``mujoco.batch`` run, a row per point;
* :func:`make_row` — a point's row: the point, the sweep's run settings, ``status``,
  ``error``, ``steps``, ``wall_s`` and the metrics;
* :func:`run_sweep` — every batch on ``jobs`` processes (or a cluster backend,
  :mod:`telehaptic_mj.sweeps.cluster`), keeping the rows already finished;
* :func:`resume_rows` — the finished rows of an interrupted sweep's table, checked to
  belong to the same sweep;
* :func:`bare_batch_rate` — the same scene stepped bare in one batch, for comparison.
"""

from __future__ import annotations

import concurrent.futures
import csv
import functools
import hashlib
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.engine.metrics import case_metrics, summarize
from telehaptic_mj.errors import OptionError, TelehapticError
from telehaptic_mj.experiments.cases import CASES, case_config, curves_for
from telehaptic_mj.experiments.experiment import suspect_reason
from telehaptic_mj.sweeps.grid import MAX_POINTS, PARAMS, SweepPoint, SweepSpec, flatten
from telehaptic_mj.world.curve_files import load_curve
from telehaptic_mj.world.curves import Curve

ROW_PARAMS = frozenset(
    {"kp_scale", "kd_scale", "lam", "rho", "budget", "push_force", "push_rate", "wander_std",
     "trainee_k", "trainee_b"}
)
"""The sweep parameters whose values may differ between the rows of one batch (they set
only :data:`telehaptic_mj.engine.config.ROW_FIELDS`). The others — the contact's K and B and
the trainee's mass (the compiled model), the trainer's speed (its plan), the sensing —
start a batch of their own per value."""
MAX_BATCH = 16
"""Most simulations in one batch: enough to amortise the loop's per-step Python calls."""
LOG_BUDGET = 256e6
"""[bytes] Most one batch's log may hold (the loop keeps every step of every row)."""
STATUS_INCOMPLETE = "incomplete"
"""The status of a point an interrupted sweep did not finish (``--resume`` runs it)."""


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
    (:func:`telehaptic_mj.experiments.cases.curves_for`); a case the curve does not allow is an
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


# --- the table's rows ---------------------------------------------------------------------------


def curve_digest(curve_path: str | None) -> str:
    """The first 16 hex digits of the curve file's SHA-256 ("" for the thesis's curve): a
    resumed sweep must run on the same curve, not only on a file of the same name."""
    if curve_path is None:
        return ""
    try:
        return hashlib.sha256(Path(curve_path).read_bytes()).hexdigest()[:16]
    except OSError:
        return ""


def settings_columns(spec: SweepSpec, digest: str) -> dict[str, Any]:
    """The run settings every row carries, so that a table says what it is of: the
    trainer's speed (unless swept), the duration [s], the curve file and its
    :func:`curve_digest`."""
    out: dict[str, Any] = {}
    if all(name != "speed" for name, _ in spec.params):
        out["speed"] = spec.speed
    out["duration_s"] = spec.duration
    out["curve"] = spec.curve_path or ""
    out["curve_sha256"] = digest
    return out


def make_row(
    point: SweepPoint,
    settings: dict[str, Any],
    status: str,
    error: str = "",
    steps: int = 0,
    wall_s: float = 0.0,
    metrics: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A point's row, the one place rows are made: index, case, seed, the parameters, the
    run settings (:func:`settings_columns`), ``status`` ("ok", "failed",
    "suspect": finite but physically implausible, :mod:`telehaptic_mj.experiments.plausibility`, or
    :data:`STATUS_INCOMPLETE`), ``error`` (one line; empty when ok), ``steps``, ``wall_s``
    and the metrics."""
    row: dict[str, Any] = {"index": point.index, "case": point.case, "seed": point.seed}
    row.update(dict(point.params))
    row.update(settings)
    row.update(status=status, error=" ".join(error.split()), steps=steps, wall_s=wall_s)
    row.update(metrics or {})
    return row


# --- batches ------------------------------------------------------------------------------------


def batch_key(point: SweepPoint) -> tuple[Any, ...]:
    """What the points of one batch share: the case and every parameter not in
    :data:`ROW_PARAMS`."""
    return (point.case,) + tuple((k, v) for k, v in point.params if k not in ROW_PARAMS)


def rows_per_batch(duration: float, timestep: float = 0.001) -> int:
    """Most rows one batch of ``duration`` [s] may hold: :data:`MAX_BATCH`, fewer when the
    log would pass :data:`LOG_BUDGET` (about 100 float64 values per step and row)."""
    per_row = 100 * 8 * duration / timestep
    return int(max(1, min(MAX_BATCH, LOG_BUDGET // per_row)))


def plan_batches(
    points: Sequence[SweepPoint], workers: int, duration: float
) -> list[tuple[SweepPoint, ...]]:
    """The points in batches of one scene (:func:`batch_key`), in grid order: each group
    split into batches of at most :func:`rows_per_batch` rows, and small enough that
    ``workers`` have one batch each when the grid allows."""
    groups: dict[tuple[Any, ...], list[SweepPoint]] = {}
    for p in points:
        groups.setdefault(batch_key(p), []).append(p)
    size = max(1, min(rows_per_batch(duration), math.ceil(len(points) / max(workers, 1))))
    out = []
    for members in groups.values():
        for start in range(0, len(members), size):
            out.append(tuple(members[start : start + size]))
    out.sort(key=lambda b: b[0].index)
    return out


def run_batch(
    points: Sequence[SweepPoint],
    duration: float,
    curve_path: str | None,
    speed: float = 1.0,
    settings: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Run one batch (points of one :func:`batch_key`) as one ``mujoco.batch`` run, one
    simulation per point on one thread, and return a row per point (``settings``: the
    sweep's :func:`settings_columns`); never raises for a failing run: a simulation that
    goes unstable is a failed row and its batch-mates run on
    (``TelehapticLoop.run(keep_going=True)``)."""
    # The loop is imported here: a worker that only plans imports no simulation stack.
    from telehaptic_mj.engine.actors import build_actors
    from telehaptic_mj.engine.loop import TelehapticLoop

    settings = settings or {}
    t0 = time.perf_counter()
    try:
        cases = tuple(dict.fromkeys(p.case for p in points))
        configs = [point_config(p, _curves(curve_path, cases), duration, speed) for p in points]
        result = TelehapticLoop(build_actors(configs[0], rows=configs)).run(keep_going=True)
        rows = []
        for k, point in enumerate(points):
            one = result.row(k)
            metrics = flatten(summarize(case_metrics(one)))
            failure = one.failure
            suspect = suspect_reason(one)
            status = "failed" if failure is not None else "suspect" if suspect else "ok"
            why = str(failure) if failure is not None else suspect or ""
            rows.append(make_row(point, settings, status, why, one.trace.steps_done, 0.0,
                                 metrics))
        # Each row's share of the batch's wall time (the batch's runs overlap).
        wall = (time.perf_counter() - t0) / len(points)
        for row in rows:
            row["wall_s"] = wall
        return rows
    except TelehapticError as exc:
        why = str(exc)
    except Exception as exc:  # noqa: BLE001 - one bad batch must not stop the sweep
        why = f"{type(exc).__name__}: {exc}"
    wall = (time.perf_counter() - t0) / max(len(points), 1)
    return [make_row(p, settings, "failed", why, 0, wall) for p in points]


# --- running ------------------------------------------------------------------------------------


class Backend(Protocol):
    """Where batches run: :class:`ProcessBackend` here, or a cluster's
    (:class:`telehaptic_mj.sweeps.cluster.RayBackend`)."""

    workers: int
    """How many batches run at once (for :func:`plan_batches`)."""

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """Yield (task index, ``fn(*task)`` or the exception that ended it) as tasks finish."""
        ...

    def stop(self) -> None:
        """End the running tasks now (Ctrl-C) and release the workers."""
        ...


class InlineBackend:
    """The batches one after another in this process."""

    workers = 1

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        for k, task in enumerate(tasks):
            yield k, fn(*task)

    def stop(self) -> None:
        pass


class ProcessBackend:
    """The batches on ``jobs`` ``spawn``-ed worker processes, each importing the package
    once: spawn rather than fork, because the parent already runs library threads
    (OpenBLAS) that a fork would copy in whatever state they are in. A script that uses it
    must guard its entry point with ``if __name__ == "__main__":``."""

    def __init__(self, jobs: int, start_method: str = "spawn") -> None:
        self.workers = jobs
        self.pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=jobs, mp_context=multiprocessing.get_context(start_method),
            initializer=_worker_init,
        )

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        futures = {self.pool.submit(fn, *task): k for k, task in enumerate(tasks)}
        given: set[int] = set()
        for future in concurrent.futures.as_completed(futures):
            try:
                out = future.result()
            except concurrent.futures.process.BrokenProcessPool as exc:
                # A worker died (killed, out of memory): the pool cannot run the rest;
                # what finished is kept, the rest is reported lost.
                for f, k in futures.items():
                    if k in given:
                        continue
                    f.cancel()
                    ok = f.done() and not f.cancelled() and f.exception() is None
                    yield k, f.result() if ok else exc
                return
            given.add(futures[future])
            yield futures[future], out
        self.pool.shutdown(wait=True)

    def stop(self) -> None:
        # The workers ignore SIGINT (their batches would otherwise fail one by one while
        # the pool hands them the next), so end them; shutdown alone would wait for them.
        workers = getattr(self.pool, "_processes", None) or {}  # no public API before 3.14
        for proc in list(workers.values()):
            proc.terminate()
        self.pool.shutdown(wait=False, cancel_futures=True)


def _worker_init() -> None:
    """In each worker: leave Ctrl-C to the parent, which ends the workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: ``rows`` holds every point's row, the unfinished ones with
    status :data:`STATUS_INCOMPLETE`."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        super().__init__("sweep interrupted")
        self.rows = rows


def _fill(
    spec: SweepSpec, rows: list[dict[str, Any] | None], settings: dict[str, Any]
) -> list[dict[str, Any]]:
    """``rows`` with each missing point as an incomplete row."""
    return [
        r if r is not None else make_row(
            p, settings, STATUS_INCOMPLETE, "not run: the sweep was interrupted")
        for p, r in zip(spec.points(), rows, strict=True)
    ]


def run_sweep(
    spec: SweepSpec,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
    start_method: str = "spawn",
    backend: Backend | None = None,
    finished: dict[int, dict[str, Any]] | None = None,
    checkpoint: Callable[[list[dict[str, Any]]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every point of ``spec`` not in ``finished`` (rows by index, kept as they are),
    in batches (:func:`plan_batches`) on ``backend`` (None: this process for ``jobs`` 1,
    else :class:`ProcessBackend`); rows in grid order.

    ``progress(done, total)`` is called as batches finish, ``checkpoint(rows)`` with the
    whole table so far (unfinished points as incomplete rows). Ctrl-C raises
    :class:`SweepInterrupted` carrying that table.
    """
    points = spec.points()
    total = len(points)
    settings = settings_columns(spec, curve_digest(spec.curve_path))
    rows: list[dict[str, Any] | None] = [None] * total
    for k, row in (finished or {}).items():
        rows[k] = row
    todo = [p for p in points if rows[p.index] is None]
    done = total - len(todo)
    if progress is not None:
        progress(done, total)
    if backend is None:
        backend = InlineBackend() if jobs <= 1 else ProcessBackend(jobs, start_method)
    batches = plan_batches(todo, backend.workers, spec.duration)
    tasks = [(b, spec.duration, spec.curve_path, spec.speed, settings) for b in batches]
    try:
        for k, out in backend.run(run_batch, tasks):
            if isinstance(out, BaseException):
                # run_batch catches every error of a run: what comes out is a lost worker
                # (killed, out of memory, its node gone), the same row on every backend.
                why = "worker process died before finishing"
                out = [make_row(p, settings, "failed", why) for p in batches[k]]
            for row in out:
                rows[row["index"]] = row
            done += len(out)
            if progress is not None:
                progress(done, total)
            if checkpoint is not None and done < total:
                checkpoint(_fill(spec, rows, settings))
    except KeyboardInterrupt:
        backend.stop()
        raise SweepInterrupted(_fill(spec, rows, settings)) from None
    except BaseException:
        backend.stop()
        raise
    return rows  # type: ignore[return-value]


# --- resuming -----------------------------------------------------------------------------------


def _same_value(cell: str, value: Any) -> bool:
    if isinstance(value, str):
        return cell == value
    try:
        return float(cell) == float(value)
    except ValueError:
        return False


def resume_rows(spec: SweepSpec, path: str | os.PathLike[str]) -> dict[int, dict[str, str]]:
    """The finished rows (any status but :data:`STATUS_INCOMPLETE`) of the table at
    ``path``, by index, as text cells. Raises :class:`OptionError` (one line) unless the
    table is of this sweep: the same points (cases, parameters and their values, seeds,
    in grid order), duration, trainer speed and curve (its path and contents)."""
    where = f"--resume {path}"
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            reader = csv.DictReader(fh)
            table = list(reader)
            header = reader.fieldnames or []
    except FileNotFoundError:
        raise OptionError(f"{where}: no such file; nothing to resume") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise OptionError(f"{where}: cannot read the table ({exc})") from None
    names = [n for n, _ in spec.params]
    settings = settings_columns(spec, curve_digest(spec.curve_path))
    needed = ["index", "case", "seed", *names, *settings, "status"]
    missing = [c for c in needed if c not in header]
    if missing:
        raise OptionError(f"{where}: not a table of this sweep (no column {missing[0]})")
    extra = [c for c in header if c in PARAMS and c not in names and c not in settings]
    if extra:
        raise OptionError(f"{where}: the table sweeps {extra[0]}, which this sweep does not")
    points = spec.points()
    if len(table) != len(points):
        raise OptionError(
            f"{where}: the table has {len(table)} points, this sweep {len(points)}")
    out: dict[int, dict[str, str]] = {}
    for point, row in zip(points, table, strict=True):
        expect = {"index": point.index, "case": point.case, "seed": point.seed,
                  **dict(point.params), **settings}
        for column, value in expect.items():
            if not _same_value(row[column], value):
                raise OptionError(
                    f"{where}: row {point.index} has {column} = {row[column]!r}, this "
                    f"sweep {value!r}: the table is of another sweep")
        if row["status"] != STATUS_INCOMPLETE:
            out[point.index] = dict(row)
    return out


# --- the bare rate ------------------------------------------------------------------------------


def bare_batch_rate(
    spec: SweepSpec, n_sim: int, nthread: int, seconds: float = 1.0
) -> tuple[float, float]:
    """(rate, time step [s]): the rate in simulated seconds per wall second of the sweep's
    first point's scene stepped bare:
    ``n_sim`` copies in one ``mujoco.batch`` on ``nthread`` threads, each replaying the
    controls and hand forces the loop applied in a run of ``seconds`` (at most the sweep's
    duration) from the same initial state, so they make the loop's contacts. The only
    Python per step is copying those inputs in."""
    import mujoco
    import mujoco.batch

    from telehaptic_mj.engine.loop import simulate

    point = spec.points()[0]
    duration = min(seconds, spec.duration)
    result = simulate(
        point_config(point, _curves(spec.curve_path, (point.case,)), duration, spec.speed)
    )
    tr, sc = result.trace, result.scene
    model = sc.model
    steps = tr.steps_done
    ctrl = np.zeros((steps, model.nu))
    ctrl[:, sc.master.actuators] = tr.tau_master[:, 0]
    ctrl[:, sc.slave.actuators] = tr.tau_slave[:, 0]
    hand = np.stack([tr.force_trainer[:, 0], tr.force_trainee[:, 0]], axis=1)
    hm, hs = model.body("master/hand").id, model.body("slave/hand").id
    batch = mujoco.batch.Batch(model, n_sim, nthread, persistent=True)
    batch.bind("qpos")[:] = tr.qpos[0, 0]
    batch.bind("qvel")[:] = 0.0
    stage = mujoco.mjtStage.mjSTAGE_VEL.value
    batch.forward(stage=stage)
    b_ctrl, b_xfrc = batch.bind("ctrl"), batch.bind("xfrc_applied")
    t0 = time.perf_counter()
    for i in range(steps):
        b_ctrl[:] = ctrl[i]
        b_xfrc[:, hm, :3] = hand[i, 0]
        b_xfrc[:, hs, :3] = hand[i, 1]
        batch.step(stage=stage)
    wall = time.perf_counter() - t0
    h = float(model.opt.timestep)
    return n_sim * steps * h / max(wall, 1e-12), h
