"""The 1 kHz telehaptic loop: read state -> compute commands -> apply them -> step.

* :class:`TelehapticLoop` — steps the actors of a run, ``n_sim`` simulations of one scene
  through ``mujoco.batch``, in the order of CHAI3D's haptic loop;
* :func:`simulate` — builds the actors of a configuration and runs them;
* :class:`RunResult`, :class:`Trace` — what a run returns and what it logged;
* :class:`Watchdog` — stops a run that goes unstable, naming the step and the quantity.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np
from numba import njit

from telehaptic_mj.control.coupling import saturate_quantise
from telehaptic_mj.control.sensing import SensorChain, torque_quantum
from telehaptic_mj.control.sensing import _sense_kernel as sense_kernel  # fused below
from telehaptic_mj.devices import closedform
from telehaptic_mj.errors import SimulationUnstable
from telehaptic_mj.sim.actors import Actors, build_actors
from telehaptic_mj.sim.config import RunConfig
from telehaptic_mj.sim.metrics import StreamingMetrics
from telehaptic_mj.world.field import FieldRenderer
from telehaptic_mj.world.scene import Scene, last_mujoco_warning

WATCH_EVERY = 10
"""Steps between the watchdog's checks (10 ms: far shorter than a divergence takes to
leave the workspace)."""
MAX_JOINT_SPEED = 50.0
"""[rad/s] A PHANToM joint at 50 rad/s moves its tip at ~10 m/s: only a diverging
integration gets there."""
MAX_PENETRATION = 0.010
"""[m] A tip 10 mm inside a surface (5x the 2 mm design bound) has tunnelled through it."""
CHUNK_STEPS = 10_000
"""Steps of the log a bounded-memory run holds before it adds them to its metrics (10 s);
a run no longer than this keeps its whole trace either way."""
TRACE_EVERY = 10
"""A bounded-memory run keeps every 10th row of its trace (100 Hz at 1 kHz), in single
precision (positions to ~10 nm): enough for the tips' paths, the tip error and
plausibility checks over them; its metrics come from every step in double precision."""


@njit(cache=True)
def _read_kernel(
    qpos: np.ndarray,
    qvel: np.ndarray,
    site_xpos: np.ndarray,
    sensordata: np.ndarray,
    theta_q: np.ndarray,
    theta_v: np.ndarray,
    tips: np.ndarray,
    force_adr: np.ndarray,
    lengths: np.ndarray,
    h: float,
    have_forces: bool,
    theta: np.ndarray,
    dtheta: np.ndarray,
    tip: np.ndarray,
    tip_prev: np.ndarray,
    vtip: np.ndarray,
    f_env: np.ndarray,
    tau_env: np.ndarray,
) -> None:
    """Step 1 of the loop for every simulation: joint angles and rates (n, 6), tips and
    their backward-difference velocities (n, 2, 3), the contact force on each tip
    ``f_env`` (n, 2, 3) [N] (the scene's net contact-force sensors, which report the force
    on the other geom: hence the minus) and its joint torques ``tau_env`` (n, 6) = J^T F
    (:func:`telehaptic_mj.devices.closedform.tip_torque_kernel`; ``lengths`` (2, 2) holds each
    device's l1, l2). ``tip_prev`` becomes ``tip``."""
    for a in range(qpos.shape[0]):
        for k in range(6):
            theta[a, k] = qpos[a, theta_q[k]]
            dtheta[a, k] = qvel[a, theta_v[k]]
        for d in range(2):
            for c in range(3):
                x = site_xpos[a, tips[d], c]
                vtip[a, d, c] = (x - tip_prev[a, d, c]) / h
                tip[a, d, c] = x
                tip_prev[a, d, c] = x
                f_env[a, d, c] = -sensordata[a, force_adr[d] + c] if have_forces else 0.0
    for d in range(2):
        closedform.tip_torque_kernel(lengths[d, 0], lengths[d, 1], theta[:, 3 * d : 3 * d + 3],
                                     f_env[:, d], tau_env[:, 3 * d : 3 * d + 3])


@njit(cache=True)
def _rate_kernel(
    theta_ref: np.ndarray,
    theta_prev: np.ndarray,
    h: float,
    valid: bool,
    alpha: float,
    rate: np.ndarray,
) -> None:
    """The reference rate: the backward difference (theta_ref - theta_prev) / h (0 on the
    first step), through the sensors' first-order low-pass filter
    rate += alpha (difference - rate) when ``alpha`` > 0 (the reference comes from the
    master's quantised encoders); theta_prev <- theta_ref."""
    for a in range(theta_ref.shape[0]):
        for j in range(3):
            raw = (theta_ref[a, j] - theta_prev[a, j]) / h if valid else 0.0
            rate[a, j] = rate[a, j] + alpha * (raw - rate[a, j]) if alpha > 0.0 else raw
            theta_prev[a, j] = theta_ref[a, j]


@njit(cache=True)
def _log_kernel(
    row: np.ndarray,
    out: np.ndarray,
    tau_slave: np.ndarray,
    tau_comp: np.ndarray,
    qpos: np.ndarray,
    rls: np.ndarray,
    tau_cmd: np.ndarray,
    cols: np.ndarray,
) -> None:
    """Fill the row's command, qpos and RLS columns (start columns ``cols``), then copy the
    row to ``out`` (the log's row for this step). ``rls`` is (n_sim, 3, 4) or (0, 3, 4)."""
    n_sim = row.shape[0]
    c_tau, c_comp, c_qpos, c_rls, c_cmd = cols[0], cols[1], cols[2], cols[3], cols[4]
    for a in range(n_sim):
        for j in range(3):
            row[a, c_tau + j] = tau_slave[a, j]
            row[a, c_comp + j] = tau_comp[a, j]
            row[a, c_cmd + j] = tau_cmd[a, j]
        for k in range(qpos.shape[1]):
            row[a, c_qpos + k] = qpos[a, k]
        if rls.shape[0] > 0:
            for j in range(3):
                for k in range(4):
                    row[a, c_rls + 4 * j + k] = rls[a, j, k]
        for k in range(row.shape[1]):
            out[a, k] = row[a, k]


@njit(cache=True)
def _apply_kernel(
    c2: float,
    c3: float,
    limit: np.ndarray,
    quantum: np.ndarray,
    theta: np.ndarray,
    tau_slave: np.ndarray,
    force_trainer: np.ndarray,
    force_trainee: np.ndarray,
    act_master: np.ndarray,
    act_slave: np.ndarray,
    hand_master: int,
    hand_slave: int,
    ctrl: np.ndarray,
    xfrc: np.ndarray,
    tau_master: np.ndarray,
) -> None:
    """Step 3 of the loop: the master's gravity compensation (N2 = c2 cos th2,
    N3 = c3 sin th3 at the master's sensed angles ``theta`` (n_sim, 3), saturated and
    rounded by its DAC) and the slave's torques as ``ctrl``; the hands' forces as
    ``xfrc_applied`` on the hand bodies (their centres of mass are the tips)."""
    for a in range(theta.shape[0]):
        g2, g3 = closedform.gravity_kernel(c2, c3, theta[a, 1], theta[a, 2])
        g = (0.0, g2, g3)
        for j in range(3):
            t = saturate_quantise(g[j], limit[j], quantum[j])
            ctrl[a, act_master[j]] = t
            tau_master[a, j] = t
            ctrl[a, act_slave[j]] = tau_slave[a, j]
            xfrc[a, hand_master, j] = force_trainer[a, j]
            xfrc[a, hand_slave, j] = force_trainee[a, j]


@njit(cache=True)
def _read_sense_kernel(
    step: int,
    qpos: np.ndarray,
    qvel: np.ndarray,
    site_xpos: np.ndarray,
    sensordata: np.ndarray,
    theta_q: np.ndarray,
    theta_v: np.ndarray,
    tips: np.ndarray,
    force_adr: np.ndarray,
    lengths: np.ndarray,
    h: float,
    theta: np.ndarray,
    dtheta: np.ndarray,
    tip: np.ndarray,
    tip_prev: np.ndarray,
    vtip: np.ndarray,
    f_env: np.ndarray,
    tau_env: np.ndarray,
    m_noise: np.ndarray, m_quantum: np.ndarray, m_alpha: float, m_buf: np.ndarray,
    m_vel: np.ndarray, m_prev: np.ndarray, m_theta: np.ndarray, m_dtheta: np.ndarray,
    m_tau_env: np.ndarray,
    s_noise: np.ndarray, s_quantum: np.ndarray, s_alpha: float, s_buf: np.ndarray,
    s_vel: np.ndarray, s_prev: np.ndarray, s_theta: np.ndarray, s_dtheta: np.ndarray,
    s_tau_env: np.ndarray,
) -> None:
    """Step 1 in one call: :func:`_read_kernel`, then the master's and the slave's sensor
    chains (:meth:`telehaptic_mj.control.sensing.SensorChain.read`, ``m_*`` and ``s_*``
    their arrays; the noise arrays (L, n_sim, 3) hold one row per step, or one row of
    zeros)."""
    _read_kernel(qpos, qvel, site_xpos, sensordata, theta_q, theta_v, tips, force_adr, lengths,
                 h, step > 0, theta, dtheta, tip, tip_prev, vtip, f_env, tau_env)
    sense_kernel(step, theta[:, 0:3], dtheta[:, 0:3], tau_env[:, 0:3],
                 m_noise[step if m_noise.shape[0] > 1 else 0], m_quantum, m_alpha, h, m_buf,
                 m_vel, m_prev, m_theta, m_dtheta, m_tau_env)
    sense_kernel(step, theta[:, 3:6], dtheta[:, 3:6], tau_env[:, 3:6],
                 s_noise[step if s_noise.shape[0] > 1 else 0], s_quantum, s_alpha, h, s_buf,
                 s_vel, s_prev, s_theta, s_dtheta, s_tau_env)


@njit(cache=True)
def _reference_kernel(
    ml1: float,
    ml2: float,
    sl1: float,
    sl2: float,
    theta_master: np.ndarray,
    tip_ref: np.ndarray,
    theta_ref: np.ndarray,
    theta_prev: np.ndarray,
    h: float,
    valid: bool,
    alpha: float,
    rate: np.ndarray,
) -> None:
    """The slave's reference in one call: the master tip ``tip_ref`` from its sensed angles
    (FK, lengths ml1, ml2), the slave's angles there (IK, sl1, sl2) and their rate
    (:func:`_rate_kernel`)."""
    closedform.fk_kernel(ml1, ml2, theta_master, tip_ref)
    closedform._ik_kernel(sl1, sl2, tip_ref, theta_ref)  # IKKernel's, fused here
    _rate_kernel(theta_ref, theta_prev, h, valid, alpha, rate)


@njit(cache=True)
def _apply_log_kernel(
    c2: float,
    c3: float,
    limit: np.ndarray,
    quantum: np.ndarray,
    theta: np.ndarray,
    tau_slave: np.ndarray,
    force_trainer: np.ndarray,
    force_trainee: np.ndarray,
    act_master: np.ndarray,
    act_slave: np.ndarray,
    hand_master: int,
    hand_slave: int,
    ctrl: np.ndarray,
    xfrc: np.ndarray,
    tau_master: np.ndarray,
    row: np.ndarray,
    out: np.ndarray,
    tau_comp: np.ndarray,
    qpos: np.ndarray,
    rls: np.ndarray,
    tau_cmd: np.ndarray,
    cols: np.ndarray,
) -> None:
    """Step 3 and the log in one call: :func:`_apply_kernel`, then :func:`_log_kernel`."""
    _apply_kernel(c2, c3, limit, quantum, theta, tau_slave, force_trainer, force_trainee,
                  act_master, act_slave, hand_master, hand_slave, ctrl, xfrc, tau_master)
    _log_kernel(row, out, tau_slave, tau_comp, qpos, rls, tau_cmd, cols)


def _chain_arrays(chain: SensorChain) -> tuple:
    """A sensor chain's arrays in :func:`_read_sense_kernel`'s order."""
    return (chain.noise, chain.quantum, chain.alpha, chain.buf, chain.vel, chain.prev,
            chain.theta, chain.dtheta, chain.tau_env)


def _mujoco_says() -> str:
    """MuJoCo's last warning, quoted for an instability message (or nothing)."""
    msg = last_mujoco_warning()
    return f" (MuJoCo: {msg.strip()})" if msg else ""


class Watchdog:
    """Stops a run that goes unstable, naming the step and the quantity."""

    def __init__(self, curve: object | None) -> None:
        self.curve = curve

    def check(self, step: int, qvel: np.ndarray, tips: np.ndarray) -> SimulationUnstable | None:
        """``qvel`` (n_sim, nv) [rad/s], ``tips`` (n_sim, 2, 3) [m] at ``step``: the first
        simulation's failure (:meth:`check_rows`), or None."""
        failed = self.check_rows(step, qvel, tips)
        return failed[0][1] if failed else None

    def check_rows(
        self, step: int, qvel: np.ndarray, tips: np.ndarray, skip: np.ndarray | None = None
    ) -> list[tuple[int, SimulationUnstable]]:
        """(simulation, failure) of every simulation that is unstable at ``step``, in order,
        each judged on its own state (a non-finite state, then the joint speed, then the
        penetration); ``skip`` (n_sim,) bool: simulations not to judge (already failed)."""
        finite = np.isfinite(qvel).all(axis=1) & np.isfinite(tips).all(axis=(1, 2))
        speed = np.abs(qvel).max(axis=1)
        if self.curve is not None:
            n = tips.shape[0]
            with np.errstate(invalid="ignore"):
                depth = self.curve.penetration(tips.reshape(-1, 3)).reshape(n, -1).max(axis=1)
        else:
            depth = np.zeros(len(speed))
        bad = ~finite | (speed > MAX_JOINT_SPEED) | (depth > MAX_PENETRATION)
        if skip is not None:
            bad &= ~skip
        out = []
        for a in np.flatnonzero(bad):
            if not finite[a]:
                out.append((int(a), SimulationUnstable(
                    step, "state", "is not finite (NaN or inf)" + _mujoco_says())))
            elif speed[a] > MAX_JOINT_SPEED:
                out.append((int(a), SimulationUnstable(
                    step, "joint speed",
                    f"{float(speed[a]):.3g} rad/s exceeds {MAX_JOINT_SPEED:g} rad/s"
                    + _mujoco_says())))
            else:
                out.append((int(a), SimulationUnstable(
                    step, "contact penetration",
                    f"{1e3 * float(depth[a]):.3g} mm exceeds {1e3 * MAX_PENETRATION:g} mm")))
        return out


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
    """Per simulation, its configuration (:attr:`telehaptic_mj.sim.actors.Actors.rows`)."""
    metrics: dict[str, np.ndarray] | None = None
    """A bounded-memory run's metrics, accumulated as it went
    (:class:`telehaptic_mj.sim.metrics.StreamingMetrics`; ``realtime_factor`` aside); None
    when the trace holds every step (:func:`telehaptic_mj.sim.metrics.case_metrics` computes
    them from it)."""
    steps: int | None = None
    """Steps simulated; None: ``trace.steps_done`` (a trace of every step)."""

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
        return RunResult(config=config, scene=self.scene, trace=self.trace.row(sim, n),
                         wall_time=self.wall_time, failure=fail, rows=(config,))

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second, per simulation (first step excluded)."""
        n = max(self.steps_done - 1, 1)
        return n * self.scene.model.opt.timestep / max(self.wall_time, 1e-12)


class TelehapticLoop:
    """Steps the actors of a run (:func:`telehaptic_mj.sim.actors.build_actors` builds
    them) through the 1 kHz loop; :func:`simulate` does both.

    It follows the order of CHAI3D's haptic loop (updateFromDevice, computeInteractionForces,
    applyToDevice). One loop drives ``n_sim`` simulations of one scene through
    ``mujoco.batch`` (one run is ``n_sim = 1``); every array has a leading axis of
    simulations, every buffer is allocated before the first step and no name is looked up
    inside the loop (the watchdog, every 10 steps, allocates a few small arrays).

    Each step ``i`` (time t = i h, h = 1 ms):

    1. read: joint angles and rates of both devices, both tip positions (MuJoCo's state at
       t), the constraint torques of the step that ended at t, projected on the actuated
       joints (tau_env = J^T F of the tips' contacts; the parallelogram's own constraint
       forces project to zero);
    2. compute: the trainer's hand force on the master tip, the trainee's on the slave tip,
       the slave's reference angles (its IK of the master tip) and torques
       (:class:`telehaptic_mj.control.coupling.SlaveController`), the master's gravity compensation;
    3. apply: motor torques as ``ctrl``, hand forces as ``xfrc_applied`` on the hand bodies,
       whose centres of mass sit at the tips (so MuJoCo applies them as tau = J^T F);
    4. step the physics (``mj_step``, then the position and velocity stages at the new state).

    Tip velocities are backward differences of the tip positions (the integrator's own
    q+ = q + h v+ makes them the end-of-step velocities to first order).

    Reading, applying, the IK, the coupling and the RLS step are small compiled (numba)
    kernels over the leading axis of simulations: as numpy calls on arrays of one row their
    interpreter overhead would cost several times MuJoCo's own step (``telehaptic bench``
    measures both).
    """

    def __init__(self, actors: Actors) -> None:
        self.actors = actors

    def run(
        self,
        progress: Callable[[int, int], None] | None = None,
        bounded: bool = False,
        keep_going: bool = False,
    ) -> RunResult:
        """Run every simulation to the end, or until one goes unstable.

        ``keep_going``: a simulation that goes unstable stops alone (it is no longer
        stepped, so its batch-mates step exactly as they would without it) and the others
        go on to the end; :attr:`RunResult.row_failures` and :attr:`RunResult.row_steps`
        say which stopped where.

        ``bounded``: a run longer than :data:`CHUNK_STEPS` adds its log to its metrics every
        :data:`CHUNK_STEPS` steps (:attr:`RunResult.metrics`) and keeps every
        :data:`TRACE_EVERY`-th row of its trace, so its memory no longer grows with every
        step; a shorter one keeps its whole trace as without it. With ``keep_going`` the
        trace is kept whole (a stopped row's later log rows are not its own, and the
        metrics are computed per row from the trace; a sweep bounds its batches' logs)."""
        act = self.actors
        sc, c = act.scene, act.config
        m = sc.model
        n, steps, h = act.n_sim, act.n_steps, act.h
        mdev, sdev = sc.master, sc.slave
        trainer, trainee = act.trainer, act.trainee

        batch = mujoco.batch.Batch(m, n, c.nthread, persistent=True)
        qpos_b = batch.bind("qpos")
        qvel_b = batch.bind("qvel")
        qpos_b[:] = act.initial_qpos()
        qvel_b[:] = 0.0
        batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL.value)
        ctrl = batch.bind("ctrl")
        xfrc = batch.bind("xfrc_applied")
        site_xpos = batch.bind("site_xpos")
        sensordata = batch.bind("sensordata")

        # Index maps, resolved once.
        theta_q = np.concatenate([mdev.theta_qpos, sdev.theta_qpos])  # (6,)
        theta_v = np.concatenate([mdev.theta_dof, sdev.theta_dof])
        tips = np.array([mdev.tip_site, sdev.tip_site])
        hand_m = m.body("master/hand").id
        hand_s = m.body("slave/hand").id
        force_adr = np.array(
            [m.sensor(f"{role}_contact_force").adr[0] for role in ("master", "slave")]
        )
        lengths = np.array([[mdev.params.l1, mdev.params.l2], [sdev.params.l1, sdev.params.l2]])
        act_m, act_s = mdev.actuators, sdev.actuators
        lim_m = mdev.params.torque_limit_array
        dac_m = torque_quantum(mdev.params, act.profiles[0])
        c2m, c3m = closedform.gravity_coefficients(mdev.params)
        sp, mp = sdev.params, mdev.params
        # Every run starts from fresh filters: a second run() must not inherit the first's.
        ctl = act.make_controller()
        width = ctl.compensator.history_width

        # One log row per step: the state and the hands' forces are views into ``row`` that
        # the kernels write in place; _log_kernel adds the commands and copies the row.
        layout = _row_layout(m.nq, width)
        stream = bounded and not keep_going and steps > CHUNK_STEPS
        log = np.empty((CHUNK_STEPS if stream else steps, n, layout["width"]))
        kept = np.empty(((steps + TRACE_EVERY - 1) // TRACE_EVERY if stream else 0, n,
                         layout["width"]), dtype=np.float32)
        acc = (StreamingMetrics(c.curve, sp.torque_limit_array, h, n) if stream else None)
        c0 = 0  # the step of log[0]
        n_kept = 0
        row = np.zeros((n, layout["width"]))
        view = {k: row[:, a:b] for k, (a, b) in layout["slices"].items()}
        th, th_ref, tau_env = view["theta"], view["theta_ref"], view["tau_env"]
        th_sensed, tau_m = view["theta_sensed"], view["tau_master"]
        tip = view["tips"].reshape(n, 2, 3)
        f_m, f_s = view["force_trainer"], view["force_trainee"]
        sense_m, sense_s = act.sensor_chains(th_sensed[:, 0:3], th_sensed[:, 3:6])
        alpha_ref = sense_m.alpha
        chain_m, chain_s = _chain_arrays(sense_m), _chain_arrays(sense_s)
        ml1, ml2 = float(mp.l1), float(mp.l2)
        # Work buffers.
        dth = np.empty((n, 6))
        tip_prev = np.empty((n, 2, 3))
        vtip = np.empty((n, 2, 3))
        tip_ref = np.empty((n, 3))
        f_env = np.zeros((n, 2, 3))
        th_ref_prev = np.empty((n, 3))
        dth_ref = np.zeros((n, 3))
        ik = closedform.IKKernel(sp, n)

        def flush(rows: int) -> None:
            """Add log[:rows] (steps c0 ...) to the metrics and keep its every
            TRACE_EVERY-th row."""
            nonlocal c0, n_kept
            chunk = log[:rows]
            acc.update(_trace_from_log(chunk, layout, (c0 + np.arange(rows)) * h))
            sel = chunk[(-c0) % TRACE_EVERY :: TRACE_EVERY]
            kept[n_kept : n_kept + sel.shape[0]] = sel
            n_kept += sel.shape[0]
            c0 += rows

        np.take(site_xpos, tips, axis=1, out=tip_prev)
        ik(tip_prev[:, 0], th_ref_prev)
        # The log kernel's column starts: commands, correction, qpos, RLS coefficients,
        # the command before saturation.
        sl = layout["slices"]
        cols = np.array(
            [sl["tau_slave"][0], sl["tau_comp"][0], sl["qpos"][0], sl.get("rls", (0, 0))[0],
             sl["tau_cmd"][0]]
        )
        coef = ctl.compensator.coefficients()
        coef = np.zeros((0, 3, 4)) if coef is None else coef
        # The field follows the curve's ride line; in free space (the stiffness probe) that
        # of the path, so the probe measures what the trainee feels near the curve.
        field = None if c.field is None else FieldRenderer(
            c.field, c.curve if c.curve is not None else c.path_curve, sp, n,
            torque_quantum(sp, act.profiles[1]))

        failure: SimulationUnstable | None = None
        row_fail: list[SimulationUnstable | None] = [None] * n
        row_steps = [steps] * n
        stopped = np.zeros(n, dtype=bool)
        live: np.ndarray | None = None  # the simulations still stepped; None: all
        every = max(steps // 100, 1)
        watchdog = Watchdog(c.curve)
        last_mujoco_warning()  # forget warnings from before this run
        stage_vel = mujoco.mjtStage.mjSTAGE_VEL.value
        # Batch.step(stage=...) is this call plus argument checks whose Python cost is a
        # sizeable part of MuJoCo's own step (mujoco is pinned to one release, whose Batch
        # wraps the compiled batch as ``_b``; telehaptic bench times both).
        raw_step = batch._b.step
        t0 = time.perf_counter()
        i = 0
        for i in range(steps):
            # 1. Read, and the sensors.
            _read_sense_kernel(i, qpos_b, qvel_b, site_xpos, sensordata, theta_q, theta_v,
                               tips, force_adr, lengths, h, th, dth, tip, tip_prev, vtip, f_env,
                               tau_env, *chain_m, *chain_s)
            # 2. Compute. The people act on the true state (they are physics); the
            # controllers on the sensed one.
            trainer.force(i, tip[:, 0], vtip[:, 0], f_m)
            trainee.force(i, tip[:, 1], vtip[:, 1], f_env[:, 1], f_s)
            _reference_kernel(ml1, ml2, ik.l1, ik.l2, sense_m.theta, tip_ref, th_ref,
                              th_ref_prev, h, i > 0, alpha_ref, dth_ref)
            tau_s = ctl.command(th_ref, dth_ref, sense_s.theta, sense_s.dtheta, sense_s.tau_env)
            if field is not None:  # the attractive field, rendered by the slave's motors
                field.add_torque(sense_s.theta, sense_s.dtheta, tau_s)
            # 3. Apply (and the master's gravity compensation); log the state at t and the
            # commands applied over [t, t + h].
            _apply_log_kernel(c2m, c3m, lim_m, dac_m, sense_m.theta, tau_s, f_m, f_s, act_m,
                              act_s, hand_m, hand_s, ctrl, xfrc, tau_m, row, log[i - c0],
                              ctl.tau_c, qpos_b, coef, ctl.tau_cmd, cols)
            # 4. Step (``live``: the simulations still stepped; None: all).
            try:
                nfail = raw_step(live, 1, stage_vel)
                if nfail:
                    batch._check(live, nfail)  # raises SimulationError, naming the warning
            except mujoco.batch.SimulationError as exc:  # a MuJoCo warning (bad qacc...)
                failed = [(int(a), SimulationUnstable(i + 1, "MuJoCo state", batch.error(int(a))))
                          for a in exc.ids]
            else:
                failed = (watchdog.check_rows(i + 1, qvel_b, site_xpos[:, tips], stopped)
                          if i % WATCH_EVERY == 0 else [])
            if failed:
                failure = failure or failed[0][1]
                if not keep_going:
                    break
                for a, why in failed:
                    row_fail[a], row_steps[a], stopped[a] = why, i + 1, True
                if stopped.all():
                    break
                live = np.flatnonzero(~stopped).astype(np.int32)
            if progress is not None and i % every == 0:
                progress(i, steps)
            if i == 0:
                t0 = time.perf_counter()  # the clock starts after the kernels are compiled
            if stream and i + 1 - c0 == CHUNK_STEPS:
                flush(CHUNK_STEPS)
        else:
            i = steps
        wall = time.perf_counter() - t0
        done = steps if failure is None or keep_going else i + 1
        if keep_going:
            done = max(row_steps)
        if progress is not None:
            progress(steps, steps)
        if not stream:
            tr = _trace_from_log(log[:done], layout, np.arange(done) * h)
            result = RunResult(config=c, scene=sc, trace=tr, wall_time=wall, failure=failure,
                               rows=act.rows)
            if keep_going and failure is not None:
                result.row_failures, result.row_steps = tuple(row_fail), tuple(row_steps)
            return result
        if done > c0:
            flush(done - c0)
        tr = _trace_from_log(kept[:n_kept], layout, np.arange(n_kept) * TRACE_EVERY * h)
        tr.every = TRACE_EVERY
        return RunResult(config=c, scene=sc, trace=tr, wall_time=wall, failure=failure,
                         rows=act.rows, metrics=acc.metrics(0.0), steps=done)


def _row_layout(nq: int, history_width: int) -> dict:
    """Column ranges of the loop's log row; ``history_width`` columns of the compensator's
    coefficients (0: none)."""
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
    slices, a = {}, 0
    for key, w in widths:
        slices[key] = (a, a + w)
        a += w
    return {"slices": slices, "width": a}


def _trace_from_log(log: np.ndarray, layout: dict, t: np.ndarray) -> Trace:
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
    )


def simulate(
    config: RunConfig,
    progress: Callable[[int, int], None] | None = None,
    scene: Scene | None = None,
    bounded: bool = False,
) -> RunResult:
    """Build the actors of ``config`` and run them (``scene``: a compiled scene to reuse,
    built for the same curve, contact and hand masses; ``bounded``: memory bounded in the
    run's length, :meth:`TelehapticLoop.run`)."""
    return TelehapticLoop(build_actors(config, scene)).run(progress, bounded=bounded)


def kernels_to_compile() -> list[str]:
    """The compiled (numba) kernels of the loop with nothing in numba's on-disk cache yet,
    by qualified name: after a fresh install all of them, then none. Compiling them takes
    far longer than a short run (the first call of each compiles it and writes the cache:
    beside the sources, or in the user's cache directory when the install is read-only);
    the command line says so before it starts."""
    from telehaptic_mj.control import compensators, coupling, rls, sensing
    from telehaptic_mj.world import hands

    todo = set()
    for module in (closedform, sensing, coupling, compensators, rls, hands, sys.modules[__name__]):
        for obj in vars(module).values():
            cache = getattr(obj, "_cache", None)
            index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
            if index is not None and not os.path.exists(index):
                todo.add(f"{obj.py_func.__module__}.{obj.py_func.__qualname__}")
    return sorted(todo)
