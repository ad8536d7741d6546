"""The slave's controller: joint-space coupling servo, gravity compensation, compensation.

Per step, for every simulation (arrays with a leading axis of simulations, shape (n, 3)):

    tau = sat( N(theta) + Kp (theta_ref - theta) + Kd (dtheta_ref - dtheta) + tau_c )

with theta_ref the slave's inverse kinematics of the master tip, N the closed-form gravity
torque and ``sat`` the device's torque limits. The environment's force on the slave tip
reaches the joints as tau_env = J^T F through the contact (:mod:`telehaptic_mj.loop`
measures it); the compensators choose tau_c:

* :class:`NoCompensation` — case 2;
* :class:`FeedforwardCompensation` — non-adaptive baseline: tau_c = -tau_env of the last
  step, the known environment torque cancelled one step late;
* :class:`RLSCompensation` — the thesis's per-joint RLS filters (cases 3 and 4).

The RLS reading (the thesis leaves open how the filter's output re-enters the loop): per
joint an ARX(2, 2, 1) model of the tracking error e = theta_ref - theta driven by the
joint torque d = tau_servo + tau_c + tau_env (the coupling's torque command, our
correction, and the environment's J^T F -- the thesis's "torque commands"),

    e(t) = -a1 e(t-1) - a2 e(t-2) + b1 d(t-1) + b2 d(t-2),

identified by exponentially weighted RLS (lambda = 0.98, P(0) = 1e4 I). Every step, after
the update, the filter predicts the next error with tau_c = 0 and the environment torque
held at its last value,

    e0(t+1) = -a1 e(t) - a2 e(t-1) + b1 (tau_servo(t) + tau_env(t-1)) + b2 d(t-1),

and the correction is the weighted one-step-ahead (minimum-variance) choice

    tau_c(t) = -b1 e0(t+1) / (b1^2 + rho)   = argmin  e(t+1)^2 + rho tau_c^2,

a self-tuning regulator on top of the fixed coupling (Goodwin and Sin, "Adaptive
Filtering, Prediction and Control", 1984, weighted one-step-ahead control). Three things
keep it coherent and stable (each measured; see the README):

* the filters start from the Chapter 3 model of each joint, with the trainee's hand at
  the tip (:func:`joint_arx_prior`), not from zero: a joint that sees no contact never
  learns the sign of b1 from closed-loop data alone;
* b1 is projected onto its physical sign (a torque reduces the error), at most 0.1 of the
  prior's b1: without it an early or saturated estimate turns the correction into
  positive feedback;
* ``p_max`` (4e4, the trace of P(0)) stops the forgetting while the covariance is large
  (covariance wind-up under poor excitation, :mod:`telehaptic_mj.rls`).

``rho`` [rad^2/(N m)^2] = 1e-9 is small against b1^2 (~3e-10): the correction is close to
deadbeat, bounded by the torque limits. The simulation senses exactly and without delay;
a real device would need a larger rho.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telehaptic_mj import closedform
from telehaptic_mj.device import DeviceParams
from telehaptic_mj.errors import OptionError
from telehaptic_mj.rls import BatchRLS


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


class NoCompensation:
    """tau_c = 0."""

    name = "none"

    def __init__(self, n_sim: int) -> None:
        self.tau = np.zeros((n_sim, 3))

    def update(self, error: np.ndarray, tau_env: np.ndarray, tau_servo: np.ndarray) -> np.ndarray:
        """The correction for this step [N m], (n_sim, 3), from the tracking error e(t)
        [rad], the environment torque of the last step and this step's servo torque [N m]."""
        return self.tau

    def applied(self, tau_c: np.ndarray) -> None:
        """The correction actually applied after saturation (for the filters' history)."""

    def applied_servo(self, tau_servo: np.ndarray) -> None:
        """This step's servo torque (for the filters' history)."""

    def coefficients(self) -> np.ndarray | None:
        return None


class FeedforwardCompensation(NoCompensation):
    """tau_c = -tau_env(t-1): cancel the measured environment torque, one step late."""

    name = "feedforward"

    def update(self, error: np.ndarray, tau_env: np.ndarray, tau_servo: np.ndarray) -> np.ndarray:
        np.negative(tau_env, out=self.tau)
        return self.tau


@dataclass(frozen=True)
class RLSSettings:
    """The filters' settings: forgetting factor, initial covariance, control weighting."""

    lam: float = 0.98
    p0: float = 1e4
    rho: float = 1e-9
    """Control weighting [rad^2/(N m)^2]; see the module docstring."""
    p_max: float | None = 4e4
    """Wind-up guard on trace(P) (see :class:`telehaptic_mj.rls.BatchRLS`)."""
    prior: bool = True
    """Start the filters from the Chapter 3 model of each joint (``joint_arx_prior``)
    instead of zero: with zero, a filter whose joint sees no contact (inside the tube)
    never learns the sign of b1 and stays idle."""
    warmup: int = 0
    """Steps of identification before the correction is applied (0: the prior is good
    enough to act on at once; a warm-up of 100 steps left a start transient that
    dominated the run's RMS error)."""
    b1_floor: float = 0.1
    """Projection: b1 is kept <= b1_floor times the prior's b1 (both negative)."""
    b1_min: float = 1e-7
    """The correction acts only while b1 < -b1_min [rad/(N m)]: a torque must reduce the
    error (b1 < 0, e = theta_ref - theta); an estimate of the wrong sign, as RLS gives
    in its first steps or under saturation, would turn the correction into positive
    feedback."""

    def __post_init__(self) -> None:
        if not (0.0 < self.lam <= 1.0):
            raise OptionError(f"RLS forgetting factor lambda must be in (0, 1], got {self.lam!r}")
        if not (self.p0 > 0.0) or not np.isfinite(self.p0):
            raise OptionError(f"RLS P(0) scale must be finite and > 0, got {self.p0!r}")
        if not (self.rho >= 0.0) or not np.isfinite(self.rho):
            raise OptionError(f"RLS control weighting rho must be finite and >= 0: {self.rho!r}")
        if self.warmup < 0 or not (self.b1_min >= 0.0):
            raise OptionError("RLS warmup and b1_min must be >= 0")


class RLSCompensation(NoCompensation):
    """Per-joint RLS-identified ARX error model and one-step-ahead correction.

    ``coefficients()`` gives [a1, a2, b1, b2] per simulation and joint, shape (n_sim, 3, 4).
    """

    name = "rls"

    def __init__(
        self, n_sim: int, settings: RLSSettings | None = None, theta0: np.ndarray | None = None
    ) -> None:
        super().__init__(n_sim)
        s = settings or RLSSettings()
        self.settings = s
        self.rls = BatchRLS(n_sim, 3, 4, lam=s.lam, p0=s.p0, p_max=s.p_max, theta0=theta0)
        # Parameter projection (Goodwin and Sin, Sec. 3.7): b1 is kept at or below a
        # fraction of the prior's (negative) b1, the physically known sign and scale.
        self._b1_max = None if theta0 is None else np.asarray(theta0)[..., 2] * s.b1_floor
        shape = (n_sim, 3)
        self._e1 = np.zeros(shape)  # e(t-1)
        self._e2 = np.zeros(shape)  # e(t-2)
        self._d1 = np.zeros(shape)  # d(t-1); its tau_env(t-1) is added at step t
        self._d2 = np.zeros(shape)  # d(t-2)
        self._phi = np.zeros((n_sim, 3, 4))
        self._pred = np.zeros(shape)
        self._den = np.zeros(shape)
        self._active = np.zeros(shape, dtype=bool)
        self._steps = 0

    def update(self, error: np.ndarray, tau_env: np.ndarray, tau_servo: np.ndarray) -> np.ndarray:
        """Update with e(t), tau_env(t-1) and tau_servo(t); return tau_c(t) [N m], (n_sim, 3)."""
        phi, st = self._phi, self.settings
        self._d1 += tau_env  # d(t-1) is complete once tau_env(t-1) is measured
        if self._steps >= 2:  # the regressor needs two steps of history
            phi[..., 0] = -self._e1
            phi[..., 1] = -self._e2
            phi[..., 2] = self._d1
            phi[..., 3] = self._d2
            self.rls.update(phi, error)
            if self._b1_max is not None:
                self.rls.project_max(2, self._b1_max)
        self._steps += 1
        theta = self.rls.theta
        # e(t+1) predicted with tau_c(t) = 0 and tau_env(t) ~ tau_env(t-1).
        phi[..., 0] = -error
        phi[..., 1] = -self._e1
        np.add(tau_servo, tau_env, out=phi[..., 2])
        phi[..., 3] = self._d1
        np.vecdot(phi, theta, out=self._pred)
        # tau_c = -b1 e0 / (b1^2 + rho), only where b1 has the physical sign.
        b1 = theta[..., 2]
        np.multiply(b1, b1, out=self._den)
        self._den += st.rho
        np.multiply(b1, self._pred, out=self.tau)
        np.negative(self.tau, out=self.tau)
        np.less(b1, -st.b1_min, out=self._active)
        if self._steps <= st.warmup:
            self._active.fill(False)
        np.divide(self.tau, self._den, out=self.tau, where=self._active)
        np.logical_not(self._active, out=self._active)
        np.copyto(self.tau, 0.0, where=self._active)
        # Shift the histories. d(t) is filled in by applied() and applied_servo().
        self._e2[...] = self._e1
        self._e1[...] = error
        self._d2[...] = self._d1
        return self.tau

    def applied(self, tau_c: np.ndarray) -> None:
        self._d1[...] = tau_c

    def applied_servo(self, tau_servo: np.ndarray) -> None:
        self._d1 += tau_servo

    def coefficients(self) -> np.ndarray:
        return self.rls.coefficients()


def joint_arx_prior(inertia: np.ndarray, timestep: float) -> np.ndarray:
    """ARX(2, 2, 1) coefficients of e = theta_ref - theta for torque d on a joint of
    inertia ``inertia`` [kg m^2], shape (..., 3) -> (..., 3, 4): the zero-order hold of
    -1/(M s^2), h^2/(2M) (z + 1)/(z - 1)^2, i.e. [a1, a2, b1, b2] = [-2, 1, -h^2/2M, -h^2/2M].
    """
    inertia = np.asarray(inertia, dtype=float)
    out = np.empty(inertia.shape + (4,))
    out[..., 0] = -2.0
    out[..., 1] = 1.0
    out[..., 2] = -(timestep**2) / (2.0 * inertia)
    out[..., 3] = out[..., 2]
    return out


COMPENSATORS = {
    "none": NoCompensation,
    "feedforward": FeedforwardCompensation,
    "rls": RLSCompensation,
}


class SlaveController:
    """Computes the slave's joint torques for a batch of simulations (allocation-free)."""

    def __init__(
        self, slave: DeviceParams, gains: CouplingGains, compensator: NoCompensation, n_sim: int
    ) -> None:
        self.params = slave
        self.kp = np.asarray(gains.kp, dtype=float)
        self.kd = np.asarray(gains.kd, dtype=float)
        self.limit = slave.torque_limit_array
        self.neg_limit = -self.limit
        self.compensator = compensator
        self.c2, self.c3 = closedform.gravity_coefficients(slave)
        shape = (n_sim, 3)
        self.tau = np.zeros(shape)
        self.tau_servo = np.zeros(shape)
        self.tau_c = np.zeros(shape)
        self.error = np.zeros(shape)
        self.gravity = np.zeros(shape)  # column 0 stays 0: no gravity on theta1
        self._tmp = np.zeros(shape)

    def command(
        self,
        theta_ref: np.ndarray,
        dtheta_ref: np.ndarray,
        theta: np.ndarray,
        dtheta: np.ndarray,
        tau_env: np.ndarray,
    ) -> np.ndarray:
        """Joint torques [N m] (n_sim, 3) from reference and state (n_sim, 3) [rad, rad/s]
        and the environment torque of the last step [N m]."""
        np.subtract(theta_ref, theta, out=self.error)
        np.multiply(self.kp, self.error, out=self.tau_servo)
        np.subtract(dtheta_ref, dtheta, out=self._tmp)
        self._tmp *= self.kd
        self.tau_servo += self._tmp
        tau_c = self.compensator.update(self.error, tau_env, self.tau_servo)
        # Gravity compensation, N2 = c2 cos th2, N3 = c3 sin th3 (closed form, eq. 3.89-3.90).
        g = self.gravity
        np.cos(theta[:, 1], out=g[:, 1])
        np.sin(theta[:, 2], out=g[:, 2])
        g[:, 1] *= self.c2
        g[:, 2] *= self.c3
        tau = self.tau
        np.add(self.tau_servo, tau_c, out=tau)
        tau += g
        np.minimum(tau, self.limit, out=tau)
        np.maximum(tau, self.neg_limit, out=tau)
        # What the correction really was after saturation, for the filters' history.
        np.subtract(tau, self.tau_servo, out=self.tau_c)
        self.tau_c -= g
        self.compensator.applied(self.tau_c)
        self.compensator.applied_servo(self.tau_servo)
        return tau
