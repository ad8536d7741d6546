"""The slave's joint-space coupling.

* :class:`CouplingGains` — the PD gains per joint;
* :class:`SlaveController` — per step and simulation (arrays (n_sim, 3))

      tau = dac(sat(N(theta) + Kp (theta_ref - theta) + Kd (dtheta_ref - dtheta) + tau_c)),

  with theta_ref the slave's inverse kinematics of the master tip, N the closed-form
  gravity torque (eq. 3.89-3.90), ``sat`` the device's torque limits, ``dac`` the rounding
  to the DAC's step and tau_c a :class:`telehaptic_mj.control.compensators.Compensator`'s
  correction; its record :class:`CouplingState`, stepped by :func:`servo_kernel` and
  :func:`finish_kernel` around the compensator's step;
* :func:`saturate_quantise` — one torque through the limits and the DAC
  (:mod:`telehaptic_mj.devices.dac`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import ROW, SHARED, hook, run
from telehaptic_mj.control.compensators import Compensator, run_applied
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.dac import saturate_quantise
from telehaptic_mj.devices.params import DeviceParams
from telehaptic_mj.errors import OptionError


@dataclass(frozen=True)
class CouplingGains:
    """Joint-space PD coupling: kp [N m/rad], kd [N m s/rad], per joint."""

    kp: tuple[float, float, float] = (40.0, 40.0, 30.0)
    kd: tuple[float, float, float] = (1.2, 1.2, 0.9)

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise OptionError(f"coupling {name} must be three finite values >= 0, got {v!r}")


class SlaveController:
    """Computes the slave's joint torques for a batch of simulations (allocation-free).

    Its record's class (:attr:`state_class`) names the kernels the compiled loop steps; a
    coupling of another law is a subclass with a record class of its own (the same fields,
    other ``servo`` and ``finish`` kernels) and an entry in :data:`COUPLINGS`."""

    state_class: ClassVar[type]  # CouplingState, set below its definition

    def __init__(
        self,
        slave: DeviceParams,
        gains: CouplingGains | Sequence[CouplingGains],
        compensator: Compensator,
        n_sim: int,
        torque_quantum: np.ndarray | None = None,
    ) -> None:
        """``gains``: one coupling for every simulation, or one per simulation (a batch
        whose rows differ in their gains); ``torque_quantum`` (3,) [N m]: the DAC's step
        per joint (None or 0: exact)."""
        self.params = slave
        rows = [gains] * n_sim if isinstance(gains, CouplingGains) else list(gains)
        if len(rows) != n_sim:
            raise OptionError(f"{len(rows)} couplings for a batch of {n_sim} simulations")
        self.kp = np.array([g.kp for g in rows], dtype=float).reshape(n_sim, 3)
        """[N m/rad] per simulation and joint, (n_sim, 3)."""
        self.kd = np.array([g.kd for g in rows], dtype=float).reshape(n_sim, 3)
        self.limit = slave.torque_limit_array
        self.compensator = compensator
        self.c2, self.c3 = closedform.gravity_coefficients(slave)
        shape = (n_sim, 3)
        self.tau = np.zeros(shape)
        self.tau_servo = np.zeros(shape)
        self.tau_c = np.zeros(shape)
        self.error = np.zeros(shape)
        self.tau_cmd = np.zeros(shape)
        """The command before saturation and the DAC's rounding [N m]."""
        self.quantum = np.zeros(3) if torque_quantum is None else np.asarray(torque_quantum)

        self.state = self.state_class(
            self.kp, self.kd, self.error, self.tau_servo, float(self.c2), float(self.c3),
            np.ascontiguousarray(self.limit, dtype=float),
            np.ascontiguousarray(self.quantum, dtype=float), self.tau, self.tau_c, self.tau_cmd)
        """The coupling's record (the same arrays), which the compiled loop steps."""

    def command(
        self,
        theta_ref: np.ndarray,
        dtheta_ref: np.ndarray,
        theta: np.ndarray,
        dtheta: np.ndarray,
        tau_env: np.ndarray,
    ) -> np.ndarray:
        """Joint torques [N m] (n_sim, 3) from reference and state (n_sim, 3) [rad, rad/s]
        and the environment torque of the last step [N m]: the coupling's two steps
        (:func:`servo_kernel`, :func:`finish_kernel`) around the compensator's, as the
        compiled loop takes them."""
        st = self.state
        run_servo(st, theta_ref, dtheta_ref, theta, dtheta)
        tau_c = self.compensator.update(st.error, tau_env, st.tau_servo)
        run_finish(st, theta, tau_c)
        self.compensator.applied(st.tau_c, st.tau_servo)
        return st.tau


@njit(cache=True)
def servo_kernel(ctl: CouplingState, theta_ref: np.ndarray, dtheta_ref: np.ndarray,
                 theta: np.ndarray, dtheta: np.ndarray) -> None:
    """The coupling's first step (its record ``ctl``): the error and the servo torque
    (:func:`_servo_kernel`) from the reference and the sensed state (n_sim, 3)
    [rad, rad/s], into ``ctl.error`` and ``ctl.tau_servo``."""
    _servo_kernel(ctl.kp, ctl.kd, theta_ref, dtheta_ref, theta, dtheta, ctl.error,
                  ctl.tau_servo)


@njit(cache=True)
def finish_kernel(ctl: CouplingState, theta: np.ndarray, tau_c: np.ndarray) -> None:
    """The coupling's second step: the servo torque, the compensator's correction ``tau_c``
    and the gravity torque at the sensed angles ``theta``, saturated and rounded
    (:func:`_finish_kernel`), into the joint torques ``ctl.tau`` [N m] (n_sim, 3), and
    leaves the correction let through in ``ctl.tau_c``."""
    _finish_kernel(ctl.c2, ctl.c3, ctl.limit, ctl.quantum, theta, ctl.tau_servo, tau_c, ctl.tau,
                   ctl.tau_c, ctl.tau_cmd)


run_servo = hook("servo")
"""``run_servo(coupling, theta_ref, dtheta_ref, theta, dtheta)``: a coupling's first step."""
run_finish = hook("finish")
"""``run_finish(coupling, theta, tau_c)``: a coupling's second step, into ``coupling.tau``."""


# Not cached on disk: it is generic over record classes, and numba's cache index of a
# function holds the types of every compilation, so one compiled for a user's compensator
# (a class that another process cannot import) would make the index unreadable there. Its
# callers inline it (numba's IR: no frame of its own whose arrays numba's runtime would
# count references to at every call) and are cached themselves
# (telehaptic_mj.engine.drive.drive_for).
@njit(inline="always")
def controller_step(coupling: NamedTuple, comp: NamedTuple, theta_ref: np.ndarray,
                    dtheta_ref: np.ndarray, theta: np.ndarray, dtheta: np.ndarray,
                    tau_env: np.ndarray) -> np.ndarray:
    """The slave's controller in one step, as every loop takes it: the coupling's servo
    (``coupling``'s ``servo`` kernel), its compensator's correction from the error, the
    environment torque ``tau_env`` and the servo torque (``comp``'s kernel), the coupling's
    finish (saturation and the DAC) and the compensator's ``applied`` step. Returns the
    joint torques (n_sim, 3) [N m]."""
    run_servo(coupling, theta_ref, dtheta_ref, theta, dtheta)
    run(comp, coupling.error, tau_env, coupling.tau_servo)
    run_finish(coupling, theta, comp.tau)
    run_applied(comp, coupling.tau_c, coupling.tau_servo)
    return coupling.tau


class CouplingState(NamedTuple):
    """The joint-space PD coupling's record (:class:`SlaveController`), (n_sim, 3) arrays
    per simulation and joint. A coupling's record names two kernels, ``servo`` and
    ``finish``, between which its compensator acts on ``error`` and ``tau_servo``, and
    after which the compensator is given ``tau_c``."""

    kp: np.ndarray
    """[N m/rad]"""
    kd: np.ndarray
    """[N m s/rad]"""
    error: np.ndarray
    """e = theta_ref - theta [rad]."""
    tau_servo: np.ndarray
    """Kp e + Kd (dtheta_ref - dtheta) [N m]."""
    c2: float
    """The gravity torque's coefficients [N m] (eq. 3.89-3.90)."""
    c3: float
    limit: np.ndarray
    """The torque limits (3,) [N m]."""
    quantum: np.ndarray
    """The DAC's step (3,) [N m] (0: exact)."""
    tau: np.ndarray
    """The torques applied [N m]."""
    tau_c: np.ndarray
    """The correction saturation and rounding let through [N m]."""
    tau_cmd: np.ndarray
    """The command before saturation and rounding [N m]."""

    axes = {"kp": ROW, "kd": ROW, "error": ROW, "tau_servo": ROW, "c2": SHARED, "c3": SHARED,
            "limit": SHARED, "quantum": SHARED, "tau": ROW, "tau_c": ROW, "tau_cmd": ROW}
    servo = servo_kernel
    finish = finish_kernel


SlaveController.state_class = CouplingState

COUPLINGS: dict[str, type[SlaveController]] = {"pd": SlaveController}
"""The slave's couplings by ``RunConfig.coupling``: adding one is a module with its
controller class (a :class:`SlaveController` with its own record class and kernels) and an
entry here (:func:`register_coupling`)."""


def register_coupling(name: str, cls: type[SlaveController]) -> type[SlaveController]:
    """Add ``cls`` to :data:`COUPLINGS` under ``name``; returns ``cls``."""
    COUPLINGS[name] = cls
    return cls


@njit(cache=True)
def _servo_kernel(
    kp: np.ndarray,
    kd: np.ndarray,
    theta_ref: np.ndarray,
    dtheta_ref: np.ndarray,
    theta: np.ndarray,
    dtheta: np.ndarray,
    error: np.ndarray,
    tau_servo: np.ndarray,
) -> None:
    """e = theta_ref - theta and tau_servo = Kp e + Kd (dtheta_ref - dtheta), (n_sim, 3);
    the gains ``kp``, ``kd`` are per simulation and joint, (n_sim, 3)."""
    for a in range(theta.shape[0]):
        for j in range(3):
            e = theta_ref[a, j] - theta[a, j]
            error[a, j] = e
            tau_servo[a, j] = kp[a, j] * e + kd[a, j] * (dtheta_ref[a, j] - dtheta[a, j])


@njit(cache=True)
def _finish_kernel(
    c2: float,
    c3: float,
    limit: np.ndarray,
    quantum: np.ndarray,
    theta: np.ndarray,
    tau_servo: np.ndarray,
    tau_c: np.ndarray,
    tau: np.ndarray,
    tau_c_applied: np.ndarray,
    tau_cmd: np.ndarray,
) -> None:
    """tau = dac(sat(tau_servo + tau_c + N(theta))) with N2 = c2 cos th2, N3 = c3 sin th3
    (eq. 3.89-3.90) and ``dac`` the rounding to ``quantum`` (0: none); the command before
    both, and the correction that saturation and rounding really let through."""
    for a in range(theta.shape[0]):
        g1, g2 = closedform.gravity_kernel(c2, c3, theta[a, 1], theta[a, 2])
        for j in range(3):
            g = 0.0 if j == 0 else (g1 if j == 1 else g2)
            t = tau_servo[a, j] + tau_c[a, j] + g
            tau_cmd[a, j] = t
            t = saturate_quantise(t, limit[j], quantum[j])
            tau[a, j] = t
            tau_c_applied[a, j] = t - tau_servo[a, j] - g
