"""The 1 kHz telehaptic loop: read state -> compute commands -> apply them -> step.

* :class:`TelehapticLoop` — steps the actors of a run, ``n_sim`` simulations of one scene
  through ``mujoco.batch``, in the order of CHAI3D's haptic loop;
* :func:`simulate` — builds the actors of a configuration and runs them;
* :class:`RunResult`, :class:`Trace` — what a run returns and what it logged;
* :class:`Watchdog` — stops a run that goes unstable, naming the step and the quantity.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from telehaptic_mj import aot
from telehaptic_mj.control.coupling import controller_kernel, saturate_quantise
from telehaptic_mj.control.sensing import SensorChain, torque_quantum
from telehaptic_mj.control.sensing import _sense_kernel as sense_kernel  # fused below
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.errors import SimulationUnstable
from telehaptic_mj.jit import njit
from telehaptic_mj.sim.actors import Actors, build_actors
from telehaptic_mj.sim.cbatch import (
    MJB_STEP,
    CBatch,
    mjb_step_call,
    new_warnings,
    warning_totals,
    warnings_changed,
)
from telehaptic_mj.sim.config import RunConfig
from telehaptic_mj.sim.metrics import StreamingMetrics
from telehaptic_mj.world.field import FieldRenderer, field_kernel
from telehaptic_mj.world.hands import _impedance_kernel, slave_hand_kernel
from telehaptic_mj.world.scene import Scene, last_mujoco_warning

WATCH_EVERY = 10
"""Steps between the watchdog's checks (10 ms: far shorter than a divergence takes to
leave the workspace)."""
MAX_JOINT_SPEED = 50.0
"""[rad/s] A PHANToM joint at 50 rad/s moves its tip at ~10 m/s: only a diverging
integration gets there."""
MAX_PENETRATION = 0.010
"""[m] A tip 10 mm inside a surface (5x the 2 mm design bound) has tunnelled through it."""
STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
"""The stages each step ends with (positions and velocities at the new state: the sensors
the next step reads)."""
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


@njit(cache=True)
def _watch_kernel(qvel: np.ndarray, site_xpos: np.ndarray, tips: np.ndarray,
                  skip: np.ndarray, geometry: tuple) -> bool:
    """Whether any simulation not in ``skip`` may fail :meth:`Watchdog.check_rows`: a
    non-finite state, a joint speed or a tip penetration within a hair (1e-9 relative, 1 nm)
    of its bound. A superset: the watchdog then judges those steps exactly.

    ``geometry`` (kind, centres (k, 3), tangents (k, 3), radius, major, minor, tip radius):
    kind 0 no curve, 1 spheres of ``radius``, 2 tori (:func:`telehaptic_mj.world.curves.torus_sdf`).
    """
    kind, centres, tangents, radius, major, minor, tip_r = geometry
    for a in range(qvel.shape[0]):
        if skip[a]:
            continue
        for k in range(qvel.shape[1]):
            v = qvel[a, k]
            if not math.isfinite(v) or abs(v) > MAX_JOINT_SPEED * (1.0 - 1e-9):
                return True
        for d in range(tips.shape[0]):
            x0, x1, x2 = (site_xpos[a, tips[d], 0], site_xpos[a, tips[d], 1],
                          site_xpos[a, tips[d], 2])
            if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
                return True
            for c in range(centres.shape[0]):
                r0, r1, r2 = x0 - centres[c, 0], x1 - centres[c, 1], x2 - centres[c, 2]
                if kind == 1:
                    depth = radius + tip_r - math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
                else:
                    along = r0 * tangents[c, 0] + r1 * tangents[c, 1] + r2 * tangents[c, 2]
                    q0 = r0 - along * tangents[c, 0]
                    q1 = r1 - along * tangents[c, 1]
                    q2 = r2 - along * tangents[c, 2]
                    radial = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
                    depth = tip_r - (math.hypot(radial - major, along) - minor)
                if depth > MAX_PENETRATION - 1e-9:
                    return True
    return False


@njit(cache=True, nogil=True)
def _drive(
    i0: int,
    i1: int,
    fn_step: int,
    batch: int,
    ids: int,
    nid: int,
    stage: int,
    io: tuple,
    chain_m: tuple,
    chain_s: tuple,
    ref: tuple,
    trainer: tuple,
    trainee: tuple,
    ctl: tuple,
    field: tuple,
    apply: tuple,
    log: np.ndarray,
    log_c0: int,
    watch: tuple,
) -> tuple[int, int]:
    """Steps ``i0`` .. ``i1 - 1`` of :meth:`TelehapticLoop.run`, each read -> compute ->
    apply -> ``mjb_step``, in compiled code (the tuples are the components' arrays, each
    from its ``kernel_args``). Returns (the last step taken, 0) after ``i1 - 1``, or
    (step, 1) when ``mjb_step`` failed at it, (step, 3) when MuJoCo raised a warning in a
    simulation at it (``warned`` (n_sim,) holds each one's count of warnings so far), or
    (step, 2) when the watchdog's pre-check flagged its new state (the caller judges
    them)."""
    (qpos, qvel, site_xpos, sensordata, theta_q, theta_v, tips, force_adr, lengths, h, th,
     dth, tip, tip_prev, vtip, f_env, tau_env) = io
    (mn, mq, ma, mb, mv, mp, mth, mdth, mtau) = chain_m
    (sn, sq, sa, sb, sv, sp, sth, sdth, stau) = chain_s
    (ml1, ml2, sl1, sl2, tip_ref, th_ref, th_ref_prev, alpha_ref, dth_ref) = ref
    (tk, tb, target, target_vel, t_c0) = trainer
    (c2m, c3m, lim_m, dac_m, f_m, f_s, act_m, act_s, hand_m, hand_s, ctrl, xfrc, tau_m, row,
     tau_c, coef, tau_cmd, cols) = apply
    (watch_every, skip, geometry, warnings, warned) = watch
    for i in range(i0, i1):
        # 1. Read, and the sensors.
        _read_sense_kernel(i, qpos, qvel, site_xpos, sensordata, theta_q, theta_v, tips,
                           force_adr, lengths, h, th, dth, tip, tip_prev, vtip, f_env, tau_env,
                           mn, mq, ma, mb, mv, mp, mth, mdth, mtau,
                           sn, sq, sa, sb, sv, sp, sth, sdth, stau)
        # 2. Compute. The people act on the true state (they are physics); the
        # controllers on the sensed one.
        r = i - t_c0
        _impedance_kernel(tk, tb, target[r], target_vel[r], tip[:, 0], vtip[:, 0], f_m)
        slave_hand_kernel(i, trainee, tip[:, 1], vtip[:, 1], f_env[:, 1], f_s)
        _reference_kernel(ml1, ml2, sl1, sl2, mth, tip_ref, th_ref, th_ref_prev, h, i > 0,
                          alpha_ref, dth_ref)
        tau_s = controller_kernel(ctl, th_ref, dth_ref, sth, sdth, stau)
        field_kernel(field, sth, sdth, tau_s)  # the attractive field, if any
        # 3. Apply (and the master's gravity compensation); log the state at t and the
        # commands applied over [t, t + h].
        _apply_log_kernel(c2m, c3m, lim_m, dac_m, mth, tau_s, f_m, f_s, act_m, act_s, hand_m,
                          hand_s, ctrl, xfrc, tau_m, row, log[i - log_c0], tau_c, qpos, coef,
                          tau_cmd, cols)
        # 4. Step.
        if mjb_step_call(fn_step, batch, ids, nid, 1, stage) != 0:
            return i, 1
        if warnings_changed(warnings, warned):  # a warning (bad qacc ...) resets a simulation
            return i, 3
        if i % watch_every == 0 and _watch_kernel(qvel, site_xpos, tips, skip, geometry):
            return i, 2
    return i1 - 1, 0


def _watch_geometry(curve: object | None) -> tuple:
    """:func:`_watch_kernel`'s ``geometry`` for ``curve`` (None: no curve)."""
    z = np.zeros((0, 3))
    if curve is None:
        return (0, z, z, 0.0, 0.0, 0.0, 0.0)
    kind = 1 if curve.primitive == "sphere" else 2
    tangents = np.ascontiguousarray(curve.tangents, dtype=float) if kind == 2 else z
    return (kind, np.ascontiguousarray(curve.centres, dtype=float), tangents,
            float(curve.radius or 0.0), float(curve.major_radius or 0.0),
            float(curve.minor_radius or 0.0), float(TIP_RADIUS))


# Where each component's arrays have their axis of simulations (_take): None shared by
# every row, 0 or 1 the axis, COPY a scratch or counter each group needs its own copy of.
COPY = "copy"
_CHAIN_AXES = (1, None, None, 0, 0, 0, 0, 0, 0)
_REF_AXES = (None, None, None, None, 0, 0, 0, None, 0)
_IO_AXES = (None,) * 10 + (0,) * 7
_TRAINEE_AXES = (None, 0, 0, 1, 1, None, None, None, None, 0, None, None, None)
_CTL_AXES = ((0, 0, 0, 0, None, None, None, None, 0, 0, 0),
             (None, 0, 0, COPY, 0, 0, 0, 0, None, 0, 0, 0, 0, None, None, None, None, None,
              COPY))
_FIELD_AXES = (None, None, None, 0, 0, None, None, None, 0, 0, 0, 0, None, None, 0, None,
               None, None, 0, None, None)
_APPLY_AXES = (None, None, None, None, 0, 0, None, None, None, None, None, None, 0, 0, 0, 0,
               0, None)


def _take(args: tuple, axes: tuple, rows: slice) -> tuple:
    """The rows ``rows`` of a component's arguments (views, so the kernels write through
    to the whole run's arrays), by ``axes`` (the ``_*_AXES`` tables)."""
    out = []
    for x, ax in zip(args, axes, strict=True):
        if isinstance(ax, tuple):
            out.append(_take(x, ax, rows))
        elif ax is None:
            out.append(x)
        elif ax == COPY:
            out.append(x.copy())
        elif ax == 0:
            out.append(x[rows])
        else:
            out.append(x[:, rows])
    return tuple(out)


def _row_groups(n: int, nthread: int) -> list[slice]:
    """``n`` simulations in contiguous groups, one per thread (``nthread``; 0: one per CPU),
    as equal as can be."""
    threads = nthread if nthread > 0 else (os.cpu_count() or 1)
    k = max(1, min(threads, n))
    edges = [n * j // k for j in range(k + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


class _Group:
    """A contiguous group of a run's simulations: a batch of its own (``mjb_step`` on one
    thread) and its rows of every component's arrays, stepped by :func:`_drive` on a thread
    of its own. numba releases the interpreter's lock in :func:`_drive` and each row's
    numbers depend on that row alone, so groups step side by side with no step-by-step
    synchronisation, and a row's results are those of a batch of one."""

    def __init__(self, model: mujoco.MjModel, rows: slice, qpos0: np.ndarray) -> None:
        """``qpos0`` (nq,) or (rows, nq): where the simulations start, at rest."""
        self.rows = rows
        self.n = rows.stop - rows.start
        self.batch = CBatch(model, self.n, 1)
        b = self.batch
        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.qpos[:] = qpos0
        self.qvel[:] = 0.0
        b.forward(STAGE_VEL)
        self.ctrl, self.xfrc = b.bind("ctrl"), b.bind("xfrc_applied")
        self.site_xpos, self.sensordata = b.bind("site_xpos"), b.bind("sensordata")
        self.warned = warning_totals(b.warnings)  # MuJoCo's warnings so far, (n,)
        self.live: np.ndarray | None = None  # its simulations still stepped; None: all
        self.cursor = 0
        self.done = False
        self.alone = True  # the run's only group
        self.step_fn: Callable | None = None

    def fixed(self, io: tuple, chain_m: tuple, chain_s: tuple, ref: tuple, ctl: tuple,
              field: tuple, apply: tuple, log: np.ndarray, stopped: np.ndarray,
              geometry: tuple) -> None:
        """Take the group's rows of the arguments that hold for the whole run."""
        r = self.rows
        self.io = (self.qpos, self.qvel, self.site_xpos, self.sensordata,
                   *_take(io, _IO_AXES, r)[4:])
        self.chain_m = _take(chain_m, _CHAIN_AXES, r)
        self.chain_s = _take(chain_s, _CHAIN_AXES, r)
        self.ref = _take(ref, _REF_AXES, r)
        self.ctl = _take(ctl, _CTL_AXES, r)
        self.field = _take(field, _FIELD_AXES, r)
        ap = _take(apply, _APPLY_AXES, r)
        self.apply = (*ap[:10], self.ctrl, self.xfrc, *ap[12:])
        self.log = log[:, r]
        self.watch = (WATCH_EVERY, stopped[r], geometry, self.batch.warnings, self.warned)

    def hands(self, trainer: tuple, trainee: tuple) -> None:
        """Take the hands' arguments for the plans' current chunks."""
        self.trainer = trainer
        self.trainee = _take(trainee, _TRAINEE_AXES, self.rows)

    def args(self, stop: int, log_c0: int) -> tuple:
        """:func:`_drive`'s arguments from the group's cursor to ``stop``."""
        ids, nid = (0, self.n) if self.live is None else (self.live.ctypes.data, len(self.live))
        return (self.cursor, stop, MJB_STEP, self.batch.address, ids, nid, STAGE_VEL,
                self.io, self.chain_m, self.chain_s, self.ref, self.trainer, self.trainee,
                self.ctl, self.field, self.apply, self.log, log_c0, self.watch)

    def drive(self, stop: int, log_c0: int) -> tuple[int, int]:
        """:func:`_drive` from the group's cursor to ``stop``: its ahead-of-time build when
        there is one for these arguments and the group is the run's only one (the build
        holds Python's lock, which a group beside another must release), else numba's."""
        args = self.args(stop, log_c0)
        if self.step_fn is None:
            self.step_fn = (aot.find("drive", args) if self.alone else None) or _drive
        return self.step_fn(*args)

    def judge(self, step: int, code: int, watchdog: Watchdog, tips: np.ndarray,
              stopped: np.ndarray) -> list[tuple[int, SimulationUnstable]]:
        """The failures :func:`_drive`'s ``code`` at ``step`` stands for: (run's row,
        failure) in order, or none (the watchdog's pre-check flags a superset)."""
        r0 = self.rows.start
        if code == 1:  # MuJoCo's error
            return [(r0 + int(a), SimulationUnstable(step + 1, "MuJoCo state",
                                                     self.batch.error(int(a))))
                    for a in self.batch.failed(self.live)]
        if code == 3:  # MuJoCo warned, and reset the simulation
            return [(r0 + a, SimulationUnstable(
                step + 1, "MuJoCo state", f"is bad: MuJoCo raised {what} and reset it"))
                for a, what in new_warnings(self.batch.warnings, self.warned)
                if not stopped[r0 + a]]
        if code == 2:
            return [(r0 + a, why) for a, why in watchdog.check_rows(
                step + 1, self.qvel, self.site_xpos[:, tips], stopped[self.rows])]
        return []

    def restrict(self, stopped: np.ndarray) -> None:
        """Step only the group's simulations that have not stopped."""
        mine = stopped[self.rows]
        self.done = bool(mine.all())
        self.live = np.flatnonzero(~mine).astype(np.int32)

    def settle(self, ctl: tuple) -> None:
        """Give the controller back the steps its compensator counted (the group's copy)."""
        count, mine = ctl[1][-1], self.ctl[1][-1]
        count[0] = max(count[0], mine[0])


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
    applyToDevice). One loop drives ``n_sim`` simulations of one scene (one run is
    ``n_sim = 1``) in groups of rows, one per thread (:class:`_Group`); every array has a
    leading axis of simulations, every buffer is allocated before the first step and no
    name is looked up inside the loop.

    Each step ``i`` (time t = i h, h = 1 ms):

    1. read: joint angles and rates of both devices, both tip positions (MuJoCo's state at
       t), the contact force on each tip from the step that ended at t (the scene's contact
       sensors) and its joint torques tau_env = J^T F;
    2. compute: the trainer's hand force on the master tip, the trainee's on the slave tip,
       the slave's reference angles (its IK of the master tip) and torques
       (:class:`telehaptic_mj.control.coupling.SlaveController`), the master's gravity compensation;
    3. apply: motor torques as ``ctrl``, hand forces as ``xfrc_applied`` on the hand bodies,
       whose centres of mass sit at the tips (so MuJoCo applies them as tau = J^T F);
    4. step the physics (``mj_step``, then the position and velocity stages at the new state).

    Tip velocities are backward differences of the tip positions (the integrator's own
    q+ = q + h v+ makes them the end-of-step velocities to first order).

    The whole step is compiled (:func:`_drive`, which steps the batch through ``mjb_step``):
    Python runs only between chunks of steps, at a progress report, a hand plan's chunk, a
    flush of the log, or a step a check flags (``telehaptic bench`` measures the loop
    against bare stepping).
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

        # The simulations in contiguous groups of rows, one batch and one thread each.
        qpos0 = act.initial_qpos()  # (nq,): every simulation starts there
        groups = [_Group(m, r, qpos0) for r in _row_groups(n, c.nthread)]
        for g in groups:
            g.alone = len(groups) == 1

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

        for g in groups:
            np.take(g.site_xpos, tips, axis=1, out=tip_prev[g.rows])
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
        every = max(steps // 100, 1)
        watchdog = Watchdog(c.curve)
        last_mujoco_warning()  # forget warnings from before this run
        # The components' arrays, in the compiled step's layout (_drive), each group's rows
        # of them. The hands' plans come in chunks: each call of _drive ends at the chunk's
        # end, at a progress report, at a flush of the log, or at a step the watchdog or
        # MuJoCo flags.
        io = (None, None, None, None, theta_q, theta_v, tips, force_adr, lengths, h, th, dth,
              tip, tip_prev, vtip, f_env, tau_env)
        ref = (ml1, ml2, float(ik.l1), float(ik.l2), tip_ref, th_ref, th_ref_prev,
               float(alpha_ref), dth_ref)
        ctl_args = ctl.kernel_args()
        field_args = field.kernel_args() if field is not None else FieldRenderer.no_field_args(n)
        apply = (c2m, c3m, lim_m, dac_m, f_m, f_s, act_m, act_s, hand_m, hand_s, None, None,
                 tau_m, row, ctl.tau_c, coef, ctl.tau_cmd, cols)
        geometry = _watch_geometry(c.curve)
        for g in groups:
            g.fixed(io, chain_m, chain_s, ref, ctl_args, field_args, apply, log, stopped,
                    geometry)
        pool = ThreadPoolExecutor(len(groups)) if len(groups) > 1 else None
        t0 = time.perf_counter()
        i = 0
        broke = False
        try:
            while i < steps:
                trainer_args, t_end = trainer.kernel_args(i)
                trainee_args, s_end = trainee.kernel_args(i)
                stop = min(steps, t_end, s_end, c0 + CHUNK_STEPS if stream else steps)
                if i == 0:
                    stop = 1  # the clock starts after the first step (and the kernels' loading)
                elif progress is not None:
                    stop = min(stop, (i + every - 1) // every * every + 1)
                for g in groups:
                    g.cursor = i
                    g.hands(trainer_args, trainee_args)
                # Every group to ``stop``: a group that a failure stopped early goes on from
                # the next step (keep_going), or the run ends at the earliest failure.
                first: tuple[int, int, SimulationUnstable] | None = None
                pending = [g for g in groups if g.cursor < stop and not g.done]
                while pending:
                    ran = (list(pool.map(lambda g, s=stop, c=c0: g.drive(s, c), pending))
                           if pool is not None and len(pending) > 1
                           else [g.drive(stop, c0) for g in pending])
                    nxt = []
                    for g, (done_at, code) in zip(pending, ran, strict=True):
                        failed = g.judge(done_at, code, watchdog, tips, stopped)
                        g.cursor = done_at + 1
                        if failed:
                            a, why = failed[0]
                            if first is None or (done_at, a) < first[:2]:
                                first = (done_at, a, why)
                            for a, why in failed:
                                row_fail[a], row_steps[a], stopped[a] = why, done_at + 1, True
                            g.restrict(stopped)
                            if g.cursor < stop and not g.done:
                                nxt.append(g)
                    pending = nxt if keep_going else []
                if first is not None:
                    i = first[0]
                    failure = failure or first[2]
                    if not keep_going or stopped.all():
                        broke = True
                        break
                i = stop - 1
                if progress is not None and i % every == 0:
                    progress(i, steps)
                if i == 0:
                    t0 = time.perf_counter()  # the clock starts after the kernels are compiled
                if stream and i + 1 - c0 == CHUNK_STEPS:
                    flush(CHUNK_STEPS)
                i += 1
        finally:
            if pool is not None:
                pool.shutdown()
            for g in groups:
                g.settle(ctl_args)
        if not broke:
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
    """The kernels a run needs that are not built yet, by name: the loop's step and the
    slave's IK, ahead of time (:mod:`telehaptic_mj.aot`), for these sources; after a fresh
    install or an update both, after :func:`compile_ahead` none. The command line says so
    and builds them before it starts (a minute or more)."""
    return [] if aot.ready() else ["telehaptic_mj.sim.loop._drive",
                                   "telehaptic_mj.devices.closedform._ik_kernel"]


def compile_ahead() -> None:
    """Build the loop's step and the slave's IK ahead of time (:func:`telehaptic_mj.aot.build`)
    for the arguments of runs of one simulation: a short run of cases 3, 2, 3ff and 3field
    (the compensators, the field) with numba's kernels gives the examples."""
    from telehaptic_mj.sim.cases import case_config

    examples: dict[str, list[tuple]] = {"drive": [], "ik": []}
    drive, ik_call = _Group.drive, closedform.IKKernel.__call__

    def spy(group: _Group, stop: int, log_c0: int) -> tuple[int, int]:
        args = group.args(stop, log_c0)
        if group.alone:
            examples["drive"].append(args)
        return _drive(*args)  # numba's, whatever is built

    def spy_ik(kernel: closedform.IKKernel, pos: np.ndarray, out: np.ndarray) -> np.ndarray:
        examples["ik"].append((kernel.l1, kernel.l2, pos, out))
        return ik_call(kernel, pos, out)

    _Group.drive, closedform.IKKernel.__call__ = spy, spy_ik
    try:
        for key in ("3", "2", "3ff", "3field"):
            simulate(case_config(key, duration=0.02))
    finally:
        _Group.drive, closedform.IKKernel.__call__ = drive, ik_call
    aot.build({"drive": (_drive, examples["drive"]),
               "ik": (closedform._ik_kernel, examples["ik"])})
