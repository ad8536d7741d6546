"""How fast the 1 kHz loop runs, against the same physics stepped bare (no printing here).

* :func:`run_benchmark` — one benchmark run of a case: the loop, the bare physics, the
  batch wrapper and a recording timed (a :class:`BenchResult`, its :class:`Check` against
  the targets :data:`TARGET_REALTIME`, :data:`TARGET_REALTIME_RECORDING`,
  :data:`TARGET_LOOP_OVER_BARE`);
* :func:`time_bare`, :func:`time_batch`, :func:`check_replay`, :func:`time_recording` —
  its parts, over the inputs :func:`replay_inputs` gives;
* :func:`profile_loop` — a cProfile of :meth:`TelehapticLoop.run`;
* :func:`machine_info` — what the numbers depend on.

Everything is single-threaded: one simulation, stepped on the calling thread.
"""

from __future__ import annotations

import cProfile
import os
import platform
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from telehaptic_mj.backend.cbatch import (
    MJ_STEP,
    MJB_STEP,
    CBatch,
    address_of,
    batch_replay_kernel,
    data_replay_kernel,
)
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.loop import TelehapticLoop
from telehaptic_mj.engine.metrics import case_metrics, summarize, touching
from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.experiments.cases import CASES, case_config
from telehaptic_mj.outputs.recording import record_run

TARGET_REALTIME = 60.0
"""Real-time factor the loop must reach without recording (single core, quiet machine)."""
TARGET_REALTIME_RECORDING = 10.0
"""Real-time factor with a recording written."""
TARGET_LOOP_OVER_BARE = 1.5
"""Most the loop may cost, as a multiple of the bare stepping."""
TARGET_STARTUP_S = 0.5
"""[s] Most ``telehaptic run --case 3`` may take to its first physics step (warm install)."""
TARGET_BATCH_FRACTION = 0.8
"""Least share of the bare batched stepping rate a batch of the loop must reach."""
REPEATS = 3
"""Each timing is the shortest of this many alternated runs of the loop and of its bare
reference (on a shared machine the least disturbed run is the one that measures the code)."""
BATCH_THREADS = 2
"""Threads of the batched measurements (the machine's cores)."""


@dataclass
class Check:
    """A measured number beside its target."""

    name: str
    value: float | None
    target: float
    at_least: bool
    """True: value >= target passes; False: value <= target passes."""
    note: str = ""

    @property
    def status(self) -> str:
        if self.value is None:
            return "N/A"
        ok = self.value >= self.target if self.at_least else self.value <= self.target
        return "PASS" if ok else "MISS"


@dataclass
class BatchBench:
    """``n_sim`` simulations of one case in one batch on ``nthread`` threads, beside the same
    scene stepped bare in a batch of as many on as many threads, replaying the loop's
    inputs of every simulation (so with the same contacts; checked)."""

    n_sim: int
    nthread: int
    steps: int
    timestep_s: float
    loop_s: float
    """Wall time of the loop over all steps (its first step's time scaled in)."""
    bare_s: float
    """Wall time of the bare batched stepping (``mjb_step`` from compiled code), over the
    same steps."""
    replay_max_qpos_error: float
    """Largest |qpos_bare - qpos_loop| at the last step [rad] over the simulations."""

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second, summed over the simulations."""
        return self.n_sim * self.steps * self.timestep_s / self.loop_s

    @property
    def bare_realtime_factor(self) -> float:
        return self.n_sim * self.steps * self.timestep_s / self.bare_s

    @property
    def fraction_of_bare(self) -> float:
        """The loop's aggregate rate as a share of the bare batched rate."""
        return self.bare_s / self.loop_s

    def check(self) -> Check:
        return Check(f"batch_{self.n_sim}_fraction_of_bare", self.fraction_of_bare,
                     TARGET_BATCH_FRACTION, True)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for name in ("realtime_factor", "bare_realtime_factor", "fraction_of_bare"):
            out[name] = getattr(self, name)
        return out


@dataclass
class BenchResult:
    """One benchmark run. Times in seconds, per-step costs in microseconds per 1 ms step."""

    case: str
    title: str
    duration_s: float
    steps: int
    timestep_s: float
    setup_s: float
    """Building the loop: scene composition and compilation, the hands' plans, filters."""
    loop_s: float
    metrics_s: float
    """case_metrics + summarize of the run (what ``telehaptic run`` does next)."""
    bare_s: float
    batch_s: float
    replay_max_qpos_error: float
    """Largest |qpos_bare - qpos_loop| over the run [rad]: 0 means the bare run retraced
    the loop exactly, so it made the same contacts."""
    loop_contact_fraction: float
    """Share of steps in which the master tip touches the curve, in the loop."""
    bare_contact_fraction: float
    """The same, from the bare run's own contacts (the master tip's, with a positive
    normal force)."""
    contact_steps_agree: float
    """Share of steps at which the bare run's contact state equals the loop's one step
    later (the loop measures a step's contact torque at the next step); 1 = the same
    contacts at every step."""
    failure: str | None
    recording_s: float | None = None
    recording_bytes: int | None = None
    recording_note: str = ""
    startup_s: float | None = None
    """Median wall time from starting ``telehaptic run --case 3`` to its first physics step
    (:func:`time_startup`), None when not measured."""
    startup_runs_s: list[float] = field(default_factory=list)
    batches: list[BatchBench] = field(default_factory=list)
    machine: dict[str, Any] = field(default_factory=dict)

    @property
    def simulated_s(self) -> float:
        return self.steps * self.timestep_s

    @property
    def loop_us_per_step(self) -> float:
        return 1e6 * self.loop_s / self.steps

    @property
    def bare_us_per_step(self) -> float:
        return 1e6 * self.bare_s / self.steps

    @property
    def batch_us_per_step(self) -> float:
        return 1e6 * self.batch_s / self.steps

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second of the loop (no recording)."""
        return self.simulated_s / self.loop_s

    @property
    def bare_realtime_factor(self) -> float:
        return self.simulated_s / self.bare_s

    @property
    def realtime_factor_recording(self) -> float | None:
        """Simulated seconds per wall second of loop + recording, None without one."""
        if self.recording_s is None:
            return None
        return self.simulated_s / (self.loop_s + self.recording_s)

    @property
    def loop_over_bare(self) -> float:
        return self.loop_s / self.bare_s

    def checks(self) -> list[Check]:
        return [
            Check("startup_s", self.startup_s, TARGET_STARTUP_S, False,
                  "" if self.startup_s is not None else "start-up not measured"),
            Check("realtime_factor", self.realtime_factor, TARGET_REALTIME, True),
            Check(
                "realtime_factor_recording",
                self.realtime_factor_recording,
                TARGET_REALTIME_RECORDING,
                True,
                self.recording_note,
            ),
            Check("loop_over_bare", self.loop_over_bare, TARGET_LOOP_OVER_BARE, False),
        ] + [b.check() for b in self.batches]

    def to_dict(self) -> dict[str, Any]:
        """Every field and derived number, JSON-ready."""
        out = asdict(self)
        for name in (
            "simulated_s",
            "loop_us_per_step",
            "bare_us_per_step",
            "batch_us_per_step",
            "realtime_factor",
            "bare_realtime_factor",
            "realtime_factor_recording",
            "loop_over_bare",
        ):
            out[name] = getattr(self, name)
        out["batches"] = [b.to_dict() for b in self.batches]
        out["targets"] = {
            c.name: {
                "value": c.value,
                "target": c.target,
                "at_least": c.at_least,
                "status": c.status,
                "note": c.note,
            }
            for c in self.checks()
        }
        return out


def machine_info() -> dict[str, Any]:
    """What the numbers depend on: CPU, load, versions."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "platform": platform.platform(),
        "processor": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15min": list(load),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def replay_inputs(result: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """The inputs the loop applied at each step of simulation 0.

    Returns ``ctrl`` (n_steps, nu) [N m] and ``hand`` (n_steps, 2, 3) [N]: the trainer's
    force on the master hand body and the trainee's on the slave's.
    """
    sc, tr = result.scene, result.trace
    n = tr.steps_done
    ctrl = np.zeros((n, sc.model.nu))
    ctrl[:, sc.master.actuators] = tr.tau_master[:n, 0]
    ctrl[:, sc.slave.actuators] = tr.tau_slave[:n, 0]
    hand = np.stack([tr.force_trainer[:n, 0], tr.force_trainee[:n, 0]], axis=1)
    return np.ascontiguousarray(ctrl), np.ascontiguousarray(hand)


def _initial_data(model: mujoco.MjModel, qpos0: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos0
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    return data


def _hand_ids(model: mujoco.MjModel) -> tuple[int, int]:
    return model.body("master/hand").id, model.body("slave/hand").id


def time_bare(
    model: mujoco.MjModel, qpos0: np.ndarray, ctrl: np.ndarray, hand: np.ndarray
) -> float:
    """Wall time [s] of ``mj_step`` over the replayed inputs (:func:`run_benchmark`), stepped
    from compiled code as the loop is (:func:`~telehaptic_mj.backend.cbatch.data_replay_kernel`):
    nothing but the input copies beside the physics."""
    hands = np.array(_hand_ids(model))
    warm = _initial_data(model, qpos0)  # the kernel's first call loads it (not timed)
    data_replay_kernel(MJ_STEP, address_of(model), address_of(warm), ctrl[:1], hand[:1], warm.ctrl,
                       warm.xfrc_applied, hands)
    data = _initial_data(model, qpos0)
    t0 = time.perf_counter()
    data_replay_kernel(MJ_STEP, address_of(model), address_of(data), ctrl, hand, data.ctrl,
                       data.xfrc_applied, hands)
    return time.perf_counter() - t0


def _replay_batch(model: mujoco.MjModel, qpos0: np.ndarray, ctrl: np.ndarray,
                  hand: np.ndarray, nthread: int) -> tuple[float, np.ndarray]:
    """Wall time [s] of the replay of ``ctrl`` (n_steps, nsim, nu) and ``hand``
    (n_steps, nsim, 2, 3) through ``mjb_step`` (stage mjSTAGE_VEL) on a batch of nsim
    simulations from ``qpos0`` (nsim, nq), stepped from compiled code as the loop steps it;
    and the final ``qpos`` (nsim, nq)."""
    hands = np.array(_hand_ids(model))
    stage = mujoco.mjtStage.mjSTAGE_VEL.value
    batch = CBatch(model, ctrl.shape[1], nthread)
    qpos = batch.bind("qpos")
    qpos[:] = qpos0
    batch.bind("qvel")[:] = 0.0
    batch.forward(stage)
    args = (batch.bind("ctrl"), batch.bind("xfrc_applied"), hands)
    warm = CBatch(model, 1, 1)  # the kernel's first call loads it (not timed)
    batch_replay_kernel(MJB_STEP, warm.address, stage, ctrl[:1, :1], hand[:1, :1],
                        warm.bind("ctrl"), warm.bind("xfrc_applied"), hands)
    t0 = time.perf_counter()
    batch_replay_kernel(MJB_STEP, batch.address, stage, ctrl, hand, *args)
    return time.perf_counter() - t0, qpos.copy()


def time_batch(
    model: mujoco.MjModel, qpos0: np.ndarray, ctrl: np.ndarray, hand: np.ndarray
) -> float:
    """Wall time [s] of the replay through ``mjb_step`` on a batch of one, as the loop
    steps it."""
    wall, _ = _replay_batch(model, qpos0[None], ctrl[:, None], hand[:, None], 0)
    return wall


def check_replay(
    result: RunResult, ctrl: np.ndarray, hand: np.ndarray
) -> tuple[float, np.ndarray]:
    """Untimed replay: (largest |qpos - loop qpos| [rad], whether the master tip pushes on
    the curve at each step (n_steps,) bool: a contact with a positive normal force)."""
    sc, tr = result.scene, result.trace
    model = sc.model
    data = _initial_data(model, tr.qpos[0, 0])
    hm, hs = _hand_ids(model)
    tip_geom = sc.master.tip_geom
    force = np.zeros(6)
    worst = 0.0
    pushing = np.zeros(ctrl.shape[0], dtype=bool)
    for i in range(ctrl.shape[0]):
        worst = max(worst, float(np.abs(data.qpos - tr.qpos[i, 0]).max()))
        data.ctrl[:] = ctrl[i]
        data.xfrc_applied[hm, :3] = hand[i, 0]
        data.xfrc_applied[hs, :3] = hand[i, 1]
        mujoco.mj_step(model, data)
        # After mj_step the contact list and forces are those of the step just taken; the
        # loop reads their torques at the next step. A contact in the list may carry no
        # force (a tip leaving the surface faster than the spring pushes): not touching.
        for k in range(data.ncon):
            c = data.contact[k]
            if tip_geom in (c.geom1, c.geom2):
                mujoco.mj_contactForce(model, data, k, force)
                if force[0] > 0.0:
                    pushing[i] = True
                    break
    return worst, pushing


def time_recording(result: RunResult, case_key: str, folder: Path) -> tuple[float, int]:
    """Wall time [s] and size [bytes] of :func:`record_run` writing ``result``."""
    path = folder / f"bench_case{case_key}.rrd"
    t0 = time.perf_counter()
    written = record_run(result, path, case_key)
    wall = time.perf_counter() - t0
    out = Path(written) if isinstance(written, (str, os.PathLike)) else path
    return wall, out.stat().st_size if out.exists() else 0


_FIRST_STEP_CHILD = """\
import os, sys
import telehaptic_mj.cli.progress as progress

def first_step(self, *args):
    sys.stdout.write("first step\\n")
    sys.stdout.flush()
    os._exit(0)

progress.Progress.update = first_step
from telehaptic_mj.cli import main
main(["run", "--case", {case!r}, "--quiet", "--no-probe"])
os._exit(1)
"""
"""Runs ``telehaptic run --case K`` (the command's own code path) and ends the process at
the loop's first progress report, which the loop makes right after its first step."""


def time_startup(case: str = "3", repeats: int = 3) -> list[float]:
    """Wall times [s] from starting a fresh Python process on ``telehaptic run --case``
    ``case`` to the end of its first physics step, ``repeats`` times after one untimed run
    (which warms the file cache and, on a fresh install, numba's kernel cache).

    Raises ``RuntimeError`` when the child process ends without reaching a step."""
    code = _FIRST_STEP_CHILD.format(case=case)
    times = []
    for k in range(repeats + 1):
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        line = proc.stdout.readline() if proc.stdout is not None else ""
        wall = time.perf_counter() - t0
        _, err = proc.communicate()
        if line.strip() != "first step":
            last = err.strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"start-up measurement: the run did not step ({last[0]})")
        if k > 0:
            times.append(wall)
    return times


def time_batch_loop(
    case: str, duration: float, n_sim: int, nthread: int = BATCH_THREADS, **overrides: Any
) -> BatchBench:
    """``n_sim`` seeds of ``case`` in one batch of the loop, then the same scene stepped bare
    in one batch of ``n_sim`` on ``nthread`` threads (``mjb_step`` from compiled code, as the
    loop steps it), replaying every simulation's inputs from the same initial states (side
    by side, in this order)."""
    config = case_config(case, duration=duration, seeds=tuple(range(n_sim)), nthread=nthread,
                         **overrides)
    walls, bares = [], []
    for _ in range(REPEATS):
        actors = build_actors(config)
        result = TelehapticLoop(actors).run()
        walls.append(result.wall_time)
        bares.append(_bare_batch_of(result, actors, n_sim, nthread))
    n = result.trace.steps_done
    bare, worst = min(b[0] for b in bares), max(b[1] for b in bares)
    loop_s = min(walls) * n / max(n - 1, 1)
    return BatchBench(n_sim=n_sim, nthread=nthread, steps=n, timestep_s=actors.h,
                      loop_s=loop_s, bare_s=bare, replay_max_qpos_error=worst)


def _bare_batch_of(result: RunResult, actors: Any, n_sim: int, nthread: int
                   ) -> tuple[float, float]:
    """The bare batched replay of a batched run's inputs: (wall time [s] over all steps,
    largest |qpos - the loop's| at the end [rad])."""
    tr, model = result.trace, actors.scene.model
    n = tr.steps_done
    ctrl = np.zeros((n, n_sim, model.nu))
    ctrl[:, :, actors.scene.master.actuators] = tr.tau_master[:n]
    ctrl[:, :, actors.scene.slave.actuators] = tr.tau_slave[:n]
    # n - 1 steps, so the state after them is the loop's last logged row (checked below).
    hand = np.stack([tr.force_trainer[: n - 1], tr.force_trainee[: n - 1]], axis=2)
    wall, qpos = _replay_batch(model, tr.qpos[0], ctrl[: n - 1], hand, nthread)
    return wall * n / max(n - 1, 1), float(np.abs(qpos - tr.qpos[n - 1]).max())


def run_benchmark(
    case: str = "3",
    duration: float = 12.0,
    recording: bool = True,
    startup: bool = True,
    batches: tuple[int, ...] = (),
    **overrides: Any,
) -> BenchResult:
    """Benchmark one case; ``overrides`` replace RunConfig fields.

    One benchmark run of a case (case 3 by default, 12 s) measures, on this machine:

    * the **loop**: :meth:`TelehapticLoop.run` as ``telehaptic run`` calls it (no progress
      callback), its wall time from :attr:`RunResult.wall_time` (the stepping loop only; scene
      compilation and the hands' precomputed plans are timed apart as ``setup``);
    * the **bare** physics: the same compiled model (``result.scene.model``), the same initial
      state (the loop's first logged ``qpos``, at rest), stepped with ``mujoco.mj_step`` only,
      while at each step the controls and hand forces the loop applied at that step are copied
      into ``ctrl`` and ``xfrc_applied``. Replaying the loop's own inputs is what makes the
      contacts "the same": MuJoCo is deterministic, so the bare run retraces the loop's
      trajectory (checked, untimed: :attr:`BenchResult.replay_max_qpos_error` is the largest
      deviation from the loop's logged ``qpos``, 0 when bit-identical) and pushes on the curve
      at the same steps (:attr:`BenchResult.contact_steps_agree`). Holding
      the devices in contact with constant inputs instead would step a different, easier
      trajectory (resting contacts warm-start the solver); replaying the ``qpos`` trajectory
      would time state resets, not steps. The bare loop is compiled, as the loop is, and does
      nothing but copy the inputs, so the ratio loop/bare is what the controllers, filters,
      hands, logging and the watchdog cost;
    * the same replay through ``mjb_step(stage=mjSTAGE_VEL)`` on a batch of one, which is how
      the loop steps the physics: the difference to ``mj_step`` is the batch's own cost;
    * with a recording: the loop's wall time plus
      :func:`telehaptic_mj.outputs.recording.record_run` writing the run's ``.rrd``;
    * ``startup``: the time from starting ``telehaptic run --case 3`` to its first step
      (:func:`time_startup`, the median of three fresh processes);
    * for each N of ``batches``: N seeds in one batch on :data:`BATCH_THREADS` threads beside
      the bare batched stepping of the same scene (:func:`time_batch_loop`).

    The replayed inputs are the trace's applied torques (``tau_master``, ``tau_slave``) and
    hand forces. Each timing is the shortest of :data:`REPEATS` alternated runs of the loop
    and of its bare reference.
    """
    machine = machine_info()
    # Start-up first, before this process's own work loads the machine's caches for it.
    startup_runs = time_startup("3") if startup else []
    walls, bares, batched = [], [], []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        actors = build_actors(case_config(case, duration=duration, **overrides))
        setup = time.perf_counter() - t0
        result = TelehapticLoop(actors).run()
        walls.append(result.wall_time)
        ctrl, hand = replay_inputs(result)
        qpos0 = result.trace.qpos[0, 0]
        bares.append(time_bare(actors.scene.model, qpos0, ctrl, hand))
        batched.append(time_batch(actors.scene.model, qpos0, ctrl, hand))
    bare, batch = min(bares), min(batched)
    t0 = time.perf_counter()
    summarize(case_metrics(result))
    metrics_s = time.perf_counter() - t0

    worst, pushing = check_replay(result, ctrl, hand)
    loop_touch = touching(result.trace.tau_env_master[:, 0:1])[:, 0]

    bench = BenchResult(
        case=case,
        title=CASES[case].title,
        duration_s=duration,
        steps=result.trace.steps_done,
        timestep_s=actors.h,
        setup_s=setup,
        # wall_time leaves out the loop's first step (numba compiles the kernels there the
        # first time a process runs); scaled to all steps to compare with the bare runs.
        loop_s=min(walls) * result.trace.steps_done / max(result.trace.steps_done - 1, 1),
        metrics_s=metrics_s,
        bare_s=bare,
        batch_s=batch,
        replay_max_qpos_error=worst,
        loop_contact_fraction=float(loop_touch.mean()),
        bare_contact_fraction=float(pushing.mean()),
        contact_steps_agree=float((pushing[:-1] == loop_touch[1:]).mean()),
        failure=None if result.failure is None else str(result.failure),
        startup_s=statistics.median(startup_runs) if startup_runs else None,
        startup_runs_s=startup_runs,
        machine=machine,
    )
    for n_sim in batches:
        bench.batches.append(time_batch_loop(case, duration, n_sim, **overrides))
    if not recording:
        bench.recording_note = "recording not measured (--no-recording)"
    else:
        with tempfile.TemporaryDirectory(prefix="telehaptic-bench-") as folder:
            bench.recording_s, bench.recording_bytes = time_recording(result, case, Path(folder))
    return bench


@dataclass
class ProfileEntry:
    """One function of a profile; times in microseconds per loop step."""

    function: str
    calls: int
    own_us: float
    """Time in the function itself (cProfile's tottime), per step."""
    cumulative_us: float
    """Time in the function and what it calls, per step."""


def profile_loop(
    case: str = "3", duration: float = 4.0, top: int = 15, **overrides: Any
) -> tuple[float, list[ProfileEntry]]:
    """cProfile of :meth:`TelehapticLoop.run`: (profiled us per step, top entries by own
    time). The profiler's per-call overhead inflates Python call costs, so use its ranking,
    not its absolute times."""
    loop = TelehapticLoop(build_actors(case_config(case, duration=duration, **overrides)))
    prof = cProfile.Profile()
    prof.enable()
    result = loop.run()
    prof.disable()
    steps = max(result.trace.steps_done, 1)
    stats = pstats.Stats(prof)
    rows = []
    for (filename, line, name), (_, ncalls, tottime, cumtime, _) in stats.stats.items():
        where = _short_path(filename)
        label = f"{where}:{line}({name})" if line else name
        rows.append(ProfileEntry(label, ncalls, 1e6 * tottime / steps, 1e6 * cumtime / steps))
    rows.sort(key=lambda r: r.own_us, reverse=True)
    total = sum(r.own_us for r in rows)
    return total, rows[:top]


def _short_path(filename: str) -> str:
    """A profile's file name without the install prefix: telehaptic_mj/x.py, numpy/..."""
    for marker in ("telehaptic_mj", "site-packages/"):
        k = filename.find(marker)
        if k >= 0:
            return filename[k + (len(marker) if marker.endswith("/") else 0) :]
    return filename
