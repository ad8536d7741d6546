"""The loop's own components: reading the batch, the slave's reference, applying the
commands, logging. Each is a record (:mod:`telehaptic_mj.backend.records`) with its row
axes and one kernel, like the components the loop plugs in (sensor chains, hands, the
coupling, its compensator, the field, the watchdog).

* :class:`BatchArrays` — a group's MuJoCo arrays (its batch's own);
* :class:`Readout` — joint angles and rates, tips and their velocities, contact forces and
  their joint torques (:func:`read_kernel`);
* :class:`Reference` — the slave's reference angles and rate from the master's sensed
  angles (:func:`reference_kernel`);
* :class:`Actuation` — the master's gravity compensation, the slave's torques and the hands'
  forces into MuJoCo (:func:`apply_kernel`);
* :class:`LogRow` — a step's row of the log (:func:`log_kernel`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import ROW, SHARED
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.dac import saturate_quantise


class BatchArrays(NamedTuple):
    """A group's views of its MuJoCo batch (:class:`telehaptic_mj.backend.cbatch.CBatch`),
    each (n_rows, ...): its own, never taken by rows."""

    qpos: np.ndarray
    qvel: np.ndarray
    site_xpos: np.ndarray
    sensordata: np.ndarray
    ctrl: np.ndarray
    xfrc: np.ndarray
    """``xfrc_applied`` (n_rows, nbody, 6)."""
    warnings: np.ndarray
    """MuJoCo's warning statistics per simulation (n_rows, mjNWARNING, 2)."""
    warned: np.ndarray
    """Each simulation's count of warnings so far (n_rows,)
    (:func:`telehaptic_mj.backend.cbatch.warnings_changed`)."""

    axes = {"qpos": ROW, "qvel": ROW, "site_xpos": ROW, "sensordata": ROW, "ctrl": ROW,
            "xfrc": ROW, "warnings": ROW, "warned": ROW}


@njit(cache=True)
def read_kernel(readout: Readout, batch: BatchArrays, step: int) -> None:
    """Step 1 of the loop for every simulation: joint angles and rates (n, 6), tips and
    their backward-difference velocities (n, 2, 3) (0 at step 0 is never read: ``tip_prev``
    starts at the tips), the contact force on each tip ``f_env`` (n, 2, 3) [N] (the scene's
    net contact-force sensors, which report the force on the other geom: hence the minus;
    zero at step 0, before any step) and its joint torques ``tau_env`` (n, 6) = J^T F
    (:func:`telehaptic_mj.devices.closedform.tip_torque_kernel`). ``tip_prev`` becomes
    ``tip``."""
    r = readout
    have_forces = step > 0
    for a in range(batch.qpos.shape[0]):
        for k in range(6):
            r.theta[a, k] = batch.qpos[a, r.theta_q[k]]
            r.dtheta[a, k] = batch.qvel[a, r.theta_v[k]]
        for d in range(2):
            for c in range(3):
                x = batch.site_xpos[a, r.tips[d], c]
                r.vtip[a, d, c] = (x - r.tip_prev[a, d, c]) / r.h
                r.tip[a, d, c] = x
                r.tip_prev[a, d, c] = x
                r.f_env[a, d, c] = (-batch.sensordata[a, r.force_adr[d] + c] if have_forces
                                    else 0.0)
    for d in range(2):
        closedform.tip_torque_kernel(r.lengths[d, 0], r.lengths[d, 1],
                                     r.theta[:, 3 * d : 3 * d + 3], r.f_env[:, d],
                                     r.tau_env[:, 3 * d : 3 * d + 3])


class Readout(NamedTuple):
    """What the loop reads of the two devices each step (true state, SI units); the
    master's columns first, then the slave's."""

    theta_q: np.ndarray
    """qpos addresses of theta1..3 of the master, then the slave (6,)."""
    theta_v: np.ndarray
    """Their dof addresses (6,)."""
    tips: np.ndarray
    """The tip sites (2,)."""
    force_adr: np.ndarray
    """The contact-force sensors' addresses (2,)."""
    lengths: np.ndarray
    """Each device's l1, l2 (2, 2) [m]."""
    h: float
    """The time step [s]."""
    theta: np.ndarray
    """(n_sim, 6) [rad] (views into the log row)."""
    dtheta: np.ndarray
    """(n_sim, 6) [rad/s]."""
    tip: np.ndarray
    """(n_sim, 2, 3) [m] (views into the log row)."""
    tip_prev: np.ndarray
    """The last step's tips (n_sim, 2, 3) [m]."""
    vtip: np.ndarray
    """(n_sim, 2, 3) [m/s]."""
    f_env: np.ndarray
    """The contact force on each tip (n_sim, 2, 3) [N]."""
    tau_env: np.ndarray
    """Its joint torques (n_sim, 6) [N m] (views into the log row)."""

    axes = {"theta_q": SHARED, "theta_v": SHARED, "tips": SHARED, "force_adr": SHARED,
            "lengths": SHARED, "h": SHARED, "theta": ROW, "dtheta": ROW, "tip": ROW,
            "tip_prev": ROW, "vtip": ROW, "f_env": ROW, "tau_env": ROW}
    kernel = read_kernel


@njit(cache=True)
def reference_kernel(ref: Reference, theta_master: np.ndarray, h: float, valid: bool) -> None:
    """The slave's reference from the master's sensed angles ``theta_master`` (n_sim, 3):
    the master tip (FK), the slave's angles there (IK) and their rate (:func:`rate_kernel`:
    0 when not ``valid``, the first step; low-passed because the reference comes from the
    master's quantised encoders)."""
    closedform.fk_kernel(ref.master_l1, ref.master_l2, theta_master, ref.tip_ref)
    closedform._ik_kernel(ref.slave_l1, ref.slave_l2, ref.tip_ref, ref.theta_ref)
    rate_kernel(ref.theta_ref, ref.theta_prev, h, valid, ref.alpha, ref.rate)


@njit(cache=True)
def rate_kernel(theta_ref: np.ndarray, theta_prev: np.ndarray, h: float, valid: bool,
                alpha: float, rate: np.ndarray) -> None:
    """The reference rate (n_sim, 3) [rad/s]: the backward difference
    (theta_ref - theta_prev) / h (0 when not ``valid``), through the first-order low-pass
    rate += alpha (difference - rate) when ``alpha`` > 0; theta_prev <- theta_ref."""
    for a in range(theta_ref.shape[0]):
        for j in range(3):
            raw = (theta_ref[a, j] - theta_prev[a, j]) / h if valid else 0.0
            rate[a, j] = rate[a, j] + alpha * (raw - rate[a, j]) if alpha > 0.0 else raw
            theta_prev[a, j] = theta_ref[a, j]


class Reference(NamedTuple):
    """The slave's reference: its inverse kinematics of the master's sensed tip."""

    master_l1: float
    """The master's link lengths [m]."""
    master_l2: float
    slave_l1: float
    """The slave's link lengths [m]."""
    slave_l2: float
    tip_ref: np.ndarray
    """The master's sensed tip (n_sim, 3) [m]."""
    theta_ref: np.ndarray
    """The slave's reference angles (n_sim, 3) [rad] (views into the log row)."""
    theta_prev: np.ndarray
    """Last step's (n_sim, 3) [rad]."""
    alpha: float
    """The rate filter's gain (0: none)."""
    rate: np.ndarray
    """The reference rate (n_sim, 3) [rad/s]."""

    axes = {"master_l1": SHARED, "master_l2": SHARED, "slave_l1": SHARED, "slave_l2": SHARED,
            "tip_ref": ROW, "theta_ref": ROW, "theta_prev": ROW, "alpha": SHARED, "rate": ROW}
    kernel = reference_kernel


@njit(cache=True)
def apply_kernel(act: Actuation, batch: BatchArrays, theta_master: np.ndarray,
                 tau_slave: np.ndarray) -> None:
    """Step 3 of the loop: the master's gravity compensation (N2 = c2 cos th2,
    N3 = c3 sin th3 at its sensed angles ``theta_master`` (n_sim, 3)) plus the torques of
    the objects its servo renders ``act.tau_render`` (zero when they are contacts),
    saturated and rounded by its DAC, and the slave's torques ``tau_slave`` (n_sim, 3)
    [N m] as ``ctrl``; the hands' forces as ``xfrc_applied`` on the hand bodies (their
    centres of mass are the tips)."""
    for a in range(theta_master.shape[0]):
        g2, g3 = closedform.gravity_kernel(act.c2, act.c3, theta_master[a, 1],
                                           theta_master[a, 2])
        g = (0.0, g2, g3)
        for j in range(3):
            t = saturate_quantise(g[j] + act.tau_render[a, j], act.limit[j], act.quantum[j])
            batch.ctrl[a, act.act_master[j]] = t
            act.tau_master[a, j] = t
            batch.ctrl[a, act.act_slave[j]] = tau_slave[a, j]
            batch.xfrc[a, act.hand_master, j] = act.force_trainer[a, j]
            batch.xfrc[a, act.hand_slave, j] = act.force_trainee[a, j]


class Actuation(NamedTuple):
    """What the loop applies: motor torques and the hands' forces."""

    c2: float
    """The master's gravity coefficients [N m] (eq. 3.89-3.90)."""
    c3: float
    limit: np.ndarray
    """The master's torque limits (3,) [N m]."""
    quantum: np.ndarray
    """Its DAC's step (3,) [N m] (0: exact)."""
    act_master: np.ndarray
    """The master's actuators (3,)."""
    act_slave: np.ndarray
    """The slave's actuators (3,)."""
    hand_master: int
    """The trainer's hand body."""
    hand_slave: int
    """The trainee's hand body."""
    force_trainer: np.ndarray
    """The trainer's force on the master tip (n_sim, 3) [N] (views into the log row)."""
    force_trainee: np.ndarray
    """The trainee's force on the slave tip (n_sim, 3) [N] (views into the log row)."""
    tau_master: np.ndarray
    """The master's torques (n_sim, 3) [N m] (views into the log row)."""
    tau_render: np.ndarray
    """The torques J^T F of the objects the master's servo renders (n_sim, 3) [N m]
    (:mod:`telehaptic_mj.world.proxy`; zeros when the objects are contacts)."""

    axes = {"c2": SHARED, "c3": SHARED, "limit": SHARED, "quantum": SHARED,
            "act_master": SHARED, "act_slave": SHARED, "hand_master": SHARED,
            "hand_slave": SHARED, "force_trainer": ROW, "force_trainee": ROW,
            "tau_master": ROW, "tau_render": ROW}
    kernel = apply_kernel


@njit(cache=True)
def log_kernel(log: LogRow, out: np.ndarray, tau_slave: np.ndarray, qpos: np.ndarray) -> None:
    """Fill the row's command, correction, qpos and model columns, then copy the row to
    ``out`` (n_sim, width), the log's row for this step."""
    row, cols = log.row, log.cols
    c_tau, c_comp, c_qpos, c_model, c_cmd = cols[0], cols[1], cols[2], cols[3], cols[4]
    model = log.model
    for a in range(row.shape[0]):
        for j in range(3):
            row[a, c_tau + j] = tau_slave[a, j]
            row[a, c_comp + j] = log.tau_comp[a, j]
            row[a, c_cmd + j] = log.tau_cmd[a, j]
        for k in range(qpos.shape[1]):
            row[a, c_qpos + k] = qpos[a, k]
        if model.shape[0] > 0:
            for j in range(3):
                for k in range(model.shape[2]):
                    row[a, c_model + model.shape[2] * j + k] = model[a, j, k]
        for k in range(row.shape[1]):
            out[a, k] = row[a, k]


class LogRow(NamedTuple):
    """One step's row of the log (:func:`telehaptic_mj.engine.trace.row_layout`): the
    state and the hands' forces are views into ``row`` that the other kernels write."""

    row: np.ndarray
    """(n_sim, width)."""
    tau_comp: np.ndarray
    """The correction let through (n_sim, 3) [N m] (the coupling's)."""
    tau_cmd: np.ndarray
    """The command before saturation (n_sim, 3) [N m] (the coupling's)."""
    model: np.ndarray
    """The compensator's model (n_sim, 3, k), logged every step; (0, 3, 0) without one."""
    cols: np.ndarray
    """The first columns of the slave's torque, the correction, qpos, the model and the
    command (5,)."""

    axes = {"row": ROW, "tau_comp": ROW, "tau_cmd": ROW, "model": ROW, "cols": SHARED}
    kernel = log_kernel
