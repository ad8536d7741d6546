"""The compiled step of the 1 kHz loop: the fused kernels and :func:`drive`, which takes a
group of simulations through read -> compute -> apply -> ``mjb_step`` for a range of steps."""

from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np

from telehaptic_mj.backend.cbatch import (
    mjb_step_call,
    warnings_changed,
)
from telehaptic_mj.backend.jit import njit
from telehaptic_mj.control.coupling import controller_kernel, saturate_quantise
from telehaptic_mj.control.sensing import _sense_kernel as sense_kernel  # fused below
from telehaptic_mj.devices import closedform
from telehaptic_mj.engine.watchdog import watch_kernel
from telehaptic_mj.world.field import field_kernel
from telehaptic_mj.world.hands import _impedance_kernel, slave_hand_kernel

STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
"""The stages each step ends with (positions and velocities at the new state: the sensors
the next step reads)."""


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



@njit(cache=True, nogil=True)
def drive_steps(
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
        if i % watch_every == 0 and watch_kernel(qvel, site_xpos, tips, skip, geometry):
            return i, 2
    return i1 - 1, 0


