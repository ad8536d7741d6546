"""The slave as a closed-form plant: linearised or full nonlinear (thesis Sections 4.11-4.12).

The thesis checks its filters twice: on the linear model of Chapter 3 and on the nonlinear
one. Here both are plants for the same :class:`telehaptic_mj.control.coupling.SlaveController`:

* :class:`NonlinearPlant` — the full model with the trainee's hand at the tip;
* :class:`LinearPlant` — the same linearised about the start pose;
* :func:`replay` — the slave of a finished MuJoCo run stepped again as one of them
  (a :class:`ReplayTrace`);
* :data:`PLANTS` — their names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.params import DeviceParams
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.errors import OptionError

PLANTS = ("linear", "nonlinear")


def _mass_with_hand(p: DeviceParams, theta: np.ndarray, hand_mass: float) -> np.ndarray:
    jac = closedform.jac_tip(p, theta)
    return closedform.mass_matrix(p, theta) + hand_mass * np.swapaxes(jac, -1, -2) @ jac


class NonlinearPlant:
    """The closed-form slave with the hand at its tip, for a batch (n_sim, 3).

        M(q) ddq = tau - (C(q, dq) + K) dq - N(q) - m J^T (dJ dq),
        dq+ = dq + h ddq,  q+ = q + h dq+

    (the hand, the damping and the integration: :func:`replay`).
    """

    def __init__(self, p: DeviceParams, theta0: np.ndarray, hand_mass: float, h: float) -> None:
        self.p, self.m_h, self.h = p, hand_mass, h
        self.theta = np.array(theta0, dtype=float)
        self.dtheta = np.zeros_like(self.theta)

    def step(self, tau: np.ndarray) -> None:
        """Advance one step under joint torque ``tau`` (n_sim, 3) [N m]."""
        p, th, dth = self.p, self.theta, self.dtheta
        m = _mass_with_hand(p, th, self.m_h)
        rhs = tau - closedform.gravity(p, th) - p.damping_array * dth
        rhs -= np.einsum("...ij,...j->...i", closedform.coriolis(p, th, dth), dth)
        # The hand's velocity-product term m J^T (dJ/dt dq), dJ/dt by a directional
        # difference of J along dq (step 1e-7 s: J is smooth, error ~1e-7 relative).
        eps = 1e-7
        jac = closedform.jac_tip(p, th)
        djac = (closedform.jac_tip(p, th + eps * dth) - jac) / eps
        acc_vp = np.einsum("...ij,...j->...i", djac, dth)
        rhs -= self.m_h * np.einsum("...ji,...j->...i", jac, acc_vp)
        ddth = np.linalg.solve(m, rhs[..., None])[..., 0]
        self.dtheta = dth + self.h * ddth
        self.theta = th + self.h * self.dtheta


class LinearPlant:
    """The slave linearised about ``theta0`` (n_sim, 3), with the hand, for a batch.

    About the start pose q0, tau0 = N(q0), dq = q - q0:

        ddq = M0^-1 (tau - tau0 - dN/dq dq - K dq) (M0 with the hand),

    stepped the same way as :class:`NonlinearPlant`. An exact zero-order hold of the linear
    model would have the sampled double integrator's zero at z = -1, which a one-step-ahead
    regulator cancels: the correction would then ring at the Nyquist rate.
    """

    def __init__(self, p: DeviceParams, theta0: np.ndarray, hand_mass: float, h: float) -> None:
        self.p, self.h = p, h
        self.theta0 = np.array(theta0, dtype=float)
        self.tau0 = closedform.gravity(p, self.theta0)
        self.minv = np.linalg.inv(_mass_with_hand(p, self.theta0, hand_mass))
        c2, c3 = closedform.gravity_coefficients(p)
        self.dn = np.zeros(self.theta0.shape[:-1] + (3, 3))  # dN/dq at theta0, diagonal
        self.dn[..., 1, 1] = -c2 * np.sin(self.theta0[..., 1])
        self.dn[..., 2, 2] = c3 * np.cos(self.theta0[..., 2])
        self.theta = self.theta0.copy()
        self.dtheta = np.zeros_like(self.theta0)

    def step(self, tau: np.ndarray) -> None:
        """Advance one step under joint torque ``tau`` (n_sim, 3) [N m]."""
        dq = self.theta - self.theta0
        rhs = tau - self.tau0 - np.einsum("...ij,...j->...i", self.dn, dq)
        rhs -= self.p.damping_array * self.dtheta
        ddq = np.einsum("...ij,...j->...i", self.minv, rhs)
        self.dtheta = self.dtheta + self.h * ddq
        self.theta = self.theta + self.h * self.dtheta


@dataclass
class ReplayTrace:
    """What a replay logged, shapes (n_steps, n_sim, 3)."""

    time: np.ndarray
    theta_ref: np.ndarray
    theta_slave: np.ndarray
    tau_slave: np.ndarray
    tau_env_slave: np.ndarray
    rls_coefficients: np.ndarray | None


def replay(result: RunResult, plant: str) -> ReplayTrace:
    """Run the slave of a finished MuJoCo run again as a closed-form ``plant``.

    ``result``'s configuration gives the controller (same gains, same compensator, same
    filters), the trainee and the start.

    The replay feeds the plant what the MuJoCo run measured at the slave's tip: the
    master's tip path (the reference) and the environment's force. That is the thesis's
    Figure 4.8: the environment acts through the slave's Jacobian as a disturbance the
    slave does not change. The trainee's hand is the same model as in the loop, on the
    plant's own tip velocity.

    Both plants carry the trainee's hand mass at the tip (M + m J^T J; its weight is carried
    by the trainee, as in the scene) and the joint damping K. Both integrate with
    semi-implicit Euler at h = 1 ms, MuJoCo's step but for the joint damping, which the
    scene's ``implicitfast`` integrator treats implicitly (K h / M < 1e-2 here; the tests
    hold the replayed slave to MuJoCo's), so the two plants and MuJoCo differ in their
    dynamics, not in their discretisation; see :class:`NonlinearPlant` and
    :class:`LinearPlant` for the equations.
    """
    if plant not in PLANTS:
        raise OptionError(f"unknown plant {plant!r}; choose one of {', '.join(PLANTS)}")
    tr = result.trace
    actors = build_actors(result.config, scene=result.scene)  # fresh hands
    p = result.scene.slave.params
    h, n = actors.h, tr.steps_done
    n_sim = tr.theta_slave.shape[1]
    # Environment force on the slave tip, F = J^-T tau_env, from the MuJoCo run. Row i of
    # tau_env_slave is the force of the step that *ended* at i (the loop reads it then), so
    # the force over the step i -> i+1 is row i+1, with the Jacobian at step i (the last
    # row is held).
    tau_next = np.concatenate([tr.tau_env_slave[1:n], tr.tau_env_slave[n - 1 : n]])
    f_env = closedform.tip_force(p, tr.theta_slave[:n], tau_next)
    theta0 = tr.theta_slave[0]
    cls = LinearPlant if plant == "linear" else NonlinearPlant
    model = cls(p, theta0, result.config.trainee.mass, h)
    ctl = actors.make_controller()
    theta_ref = closedform.ik(p, tr.tip_master[:n])
    out = ReplayTrace(
        time=tr.time[:n],
        theta_ref=theta_ref,
        theta_slave=np.empty((n, n_sim, 3)),
        tau_slave=np.empty((n, n_sim, 3)),
        tau_env_slave=np.empty((n, n_sim, 3)),
        rls_coefficients=None if tr.rls_coefficients is None else np.empty((n, n_sim, 3, 4)),
    )
    tau_env_prev = np.zeros((n_sim, 3))
    f_s = np.empty((n_sim, 3))
    dth_ref = np.zeros((n_sim, 3))
    coefficients = ctl.compensator.coefficients()
    for i in range(n):
        th, dth = model.theta, model.dtheta
        jac_i = closedform.jac_tip(p, th)
        v_tip = np.einsum("sij,sj->si", jac_i, dth)
        actors.trainee.force(i, closedform.fk(p, th), v_tip, f_env[i], f_s)
        if i > 0:
            dth_ref = (theta_ref[i] - theta_ref[i - 1]) / h
        tau = ctl.command(theta_ref[i], dth_ref, th, dth, tau_env_prev).copy()
        tau_env = np.einsum("sji,sj->si", jac_i, f_env[i])
        out.theta_slave[i] = th
        out.tau_slave[i] = tau
        out.tau_env_slave[i] = tau_env
        if out.rls_coefficients is not None:
            out.rls_coefficients[i] = coefficients
        model.step(tau + tau_env + np.einsum("sji,sj->si", jac_i, f_s))
        tau_env_prev = tau_env
    return out
