"""What a run logged and returns: the log row's layout, :class:`Trace`, :class:`RunResult`."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.errors import SimulationUnstable
from telehaptic_mj.world.scene import Scene


@dataclass
class Trace:
    """Everything the loop logged, per step and simulation (SI units).

    Arrays have shape (n_steps, n_sim, ...); ``qpos`` is (n_steps, n_sim, nq) for replay.
    Row i holds the state at t = i h and the commands applied over [t, t + h]; the
    environment torques ``tau_env_*`` of row i are those of the step that ended at t (the
    loop reads them then; row 0 is zero).
    """

    time: np.ndarray
    theta_master: np.ndarray
    theta_ref: np.ndarray
    theta_slave: np.ndarray
    theta_master_sensed: np.ndarray
    """The master's angles as its controller saw them at step i (quantised, delayed)."""
    theta_slave_sensed: np.ndarray
    """The slave's angles as its controller saw them at step i."""
    tip_master: np.ndarray
    tip_slave: np.ndarray
    tau_slave_cmd: np.ndarray
    """The slave's torque command before saturation and the DAC's rounding [N m]."""
    tau_slave: np.ndarray
    """The slave's torque applied over [t, t + h] [N m]."""
    tau_master: np.ndarray
    """The master's torque (its gravity compensation) applied over [t, t + h] [N m]."""
    tau_comp: np.ndarray
    tau_env_slave: np.ndarray
    tau_env_master: np.ndarray
    force_trainer: np.ndarray
    force_trainee: np.ndarray
    rls_coefficients: np.ndarray | None
    qpos: np.ndarray
    steps_done: int
    """Rows in the arrays."""
    every: int = 1
    """Row i is step ``every * i`` (1: every step; a bounded-memory run keeps fewer)."""
    proxy_master: np.ndarray | None = None
    """Where the master's servo put its proxy at step i, (n_steps, n_sim, 3) [m]
    (:mod:`telehaptic_mj.world.proxy`); None when the objects are contacts."""
    proxy_slave: np.ndarray | None = None
    """The slave's proxy [m]."""
    f_object_master: np.ndarray | None = None
    """The objects' force the master's servo rendered over [t, t + h], (n_steps, n_sim, 3)
    [N], before saturation; None when the objects are contacts."""
    f_object_slave: np.ndarray | None = None
    """The slave's [N]."""

    def truncated(self, n: int) -> Trace:
        """The first ``n`` steps (after an unstable run stopped early)."""
        kw = {
            k: (v[:n] if isinstance(v, np.ndarray) else v)
            for k, v in self.__dict__.items()
            if k != "steps_done"
        }
        return Trace(**kw, steps_done=n)

    def row(self, sim: int, n: int) -> Trace:
        """Simulation ``sim``'s first ``n`` steps, as a trace of one simulation (views)."""
        kw = {
            k: (v[:n] if k == "time" else v[:n, sim : sim + 1])
            for k, v in self.__dict__.items()
            if k not in ("steps_done", "every") and v is not None
        }
        kw.setdefault("rls_coefficients", None)
        return Trace(**kw, steps_done=n, every=self.every)

    @property
    def servo_rendered(self) -> bool:
        """Whether the objects were rendered by the servos (the trace has their proxies)."""
        return self.proxy_slave is not None


_NOT_SERIES = frozenset({"time", "rls_coefficients", "qpos", "steps_done", "every"})
_SERVO_SERIES = frozenset({"proxy_master", "proxy_slave", "f_object_master", "f_object_slave"})
"""The series a trace holds only when the servos render the objects."""
RLS_COEFFICIENTS = 12
"""Numbers per step in ``rls_coefficients``: 3 filters x [a1, a2, b1, b2]."""


def bytes_per_step(nq: int, rls: bool = True, servo: bool = False) -> int:
    """[B] What one step of one simulation takes in a :class:`Trace` (float64): every
    (n_steps, n_sim, 3) series (the proxies' and the objects' forces only when ``servo``),
    the RLS coefficients when the case has filters, and ``qpos`` (``nq``); the time, shared
    by the simulations, adds 8 B a step."""
    skip = _NOT_SERIES if servo else _NOT_SERIES | _SERVO_SERIES
    n3 = sum(1 for f in fields(Trace) if f.name not in skip)
    return 8 * (3 * n3 + (RLS_COEFFICIENTS if rls else 0) + nq)


@dataclass
class RunResult:
    config: RunConfig
    scene: Scene
    trace: Trace
    wall_time: float
    """Seconds spent in the loop after its first step (the first includes numba's
    compilation the first time a process runs a loop)."""
    failure: SimulationUnstable | None = None
    """The first failure (the earliest step; the lowest simulation at that step)."""
    row_failures: tuple[SimulationUnstable | None, ...] = ()
    """Per simulation, its failure or None (empty: no simulation failed)."""
    row_steps: tuple[int, ...] = ()
    """Per simulation, the steps it ran (empty: every one ran the trace's steps)."""
    rows: tuple[RunConfig, ...] = ()
    """Per simulation, its configuration (:attr:`telehaptic_mj.engine.actors.Actors.rows`)."""
    metrics: dict[str, np.ndarray] | None = None
    """A bounded-memory run's metrics, accumulated as it went
    (:class:`telehaptic_mj.engine.metrics.StreamingMetrics`; ``realtime_factor`` aside); None
    when the trace holds every step (:func:`telehaptic_mj.engine.metrics.case_metrics` computes
    them from it)."""
    steps: int | None = None
    """Steps simulated; None: ``trace.steps_done`` (a trace of every step)."""
    covariance_trace_max: np.ndarray | None = None
    """The largest trace(P) of the compensator's estimator over the run, per simulation and
    joint (n_sim, 3), as the compiled step kept it
    (:meth:`telehaptic_mj.control.compensators.Compensator.covariance_trace_max`); None
    without an estimator."""
    estimator: dict[str, np.ndarray] | None = None
    """What the compensator's estimator did over the run, arrays with a leading simulation
    axis (:meth:`telehaptic_mj.control.compensators.Compensator.activity`); None without one."""

    @property
    def steps_done(self) -> int:
        """Steps simulated (the trace of a bounded-memory run holds fewer rows)."""
        return self.trace.steps_done if self.steps is None else self.steps

    def row(self, sim: int) -> RunResult:
        """Simulation ``sim`` as a result of its own: its configuration, its steps, its
        failure (the batch's wall time)."""
        n = self.row_steps[sim] if self.row_steps else self.trace.steps_done
        fail = self.row_failures[sim] if self.row_failures else None
        config = self.rows[sim] if self.rows else self.config
        p_max = self.covariance_trace_max
        return RunResult(config=config, scene=self.scene, trace=self.trace.row(sim, n),
                         wall_time=self.wall_time, failure=fail, rows=(config,),
                         covariance_trace_max=None if p_max is None else p_max[sim : sim + 1],
                         estimator=None if self.estimator is None else
                         {k: v[sim : sim + 1] for k, v in self.estimator.items()})

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second, per simulation (first step excluded)."""
        n = max(self.steps_done - 1, 1)
        return n * self.scene.model.opt.timestep / max(self.wall_time, 1e-12)



def row_layout(nq: int, history_width: int, proxies: bool = False) -> dict:
    """Column ranges of the loop's log row; ``history_width`` columns of the compensator's
    coefficients (0: none); ``proxies``: the servo-rendered objects' proxies and forces
    (master, slave) after them."""
    widths = [
        ("theta", 6),  # master theta1..3, slave theta1..3
        ("theta_ref", 3),
        ("theta_sensed", 6),  # what the controllers saw: master, slave
        ("tau_cmd", 3),
        ("tau_master", 3),
        ("tips", 6),  # master tip, slave tip
        ("tau_slave", 3),
        ("tau_comp", 3),
        ("tau_env", 6),  # master, slave
        ("force_trainer", 3),
        ("force_trainee", 3),
        ("qpos", nq),
    ]
    if history_width:
        widths.append(("rls", history_width))
    if proxies:
        widths += [("proxy", 6), ("f_object", 6)]  # master, slave
    slices, a = {}, 0
    for key, w in widths:
        slices[key] = (a, a + w)
        a += w
    return {"slices": slices, "width": a}


def trace_from_log(log: np.ndarray, layout: dict, t: np.ndarray) -> Trace:
    """The :class:`Trace` as views into the log (no copies)."""
    sl = layout["slices"]

    def col(key: str, a: int = 0, b: int | None = None) -> np.ndarray:
        lo, hi = sl[key]
        return log[:, :, lo + a : (hi if b is None else lo + b)]

    n_steps, n_sim, _ = log.shape
    return Trace(
        time=t,
        theta_master=col("theta", 0, 3),
        theta_slave=col("theta", 3, 6),
        theta_ref=col("theta_ref"),
        theta_master_sensed=col("theta_sensed", 0, 3),
        theta_slave_sensed=col("theta_sensed", 3, 6),
        tau_slave_cmd=col("tau_cmd"),
        tau_master=col("tau_master"),
        tip_master=col("tips", 0, 3),
        tip_slave=col("tips", 3, 6),
        tau_slave=col("tau_slave"),
        tau_comp=col("tau_comp"),
        tau_env_master=col("tau_env", 0, 3),
        tau_env_slave=col("tau_env", 3, 6),
        force_trainer=col("force_trainer"),
        force_trainee=col("force_trainee"),
        rls_coefficients=col("rls").reshape(n_steps, n_sim, 3, -1) if "rls" in sl else None,
        qpos=col("qpos"),
        steps_done=n_steps,
        **({"proxy_master": col("proxy", 0, 3), "proxy_slave": col("proxy", 3, 6),
            "f_object_master": col("f_object", 0, 3), "f_object_slave": col("f_object", 3, 6)}
           if "proxy" in sl else {}),
    )

