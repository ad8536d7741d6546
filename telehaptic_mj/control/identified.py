"""An identified feedforward: what the reference's motion predicts of the slave's load.

The slave's PD coupling lags because something pulls back on the moving stylus: the
trainee's drag and mass and the joints' friction. That part of the load is predictable from
the reference alone. Per joint j the feedforward is

    tau_ff,j = theta_j^T phi_j,   phi_j = [v_j / V, a_j / A, v_j / (|v_j| + v0)],

with v, a the reference's rate and acceleration (the sensed master's, through the slave's
inverse kinematics: :class:`telehaptic_mj.engine.components.Reference`), V, A their scales
and v0 the width of the smoothed sign (Coulomb friction). theta_j [N m] are identified
online by RLS (:func:`telehaptic_mj.control.rls.rls_update_kernel`) from the torque the
plant took to follow the reference, y_j = tau_servo,j + tau_ff,j (the feedback's effort plus
the feedforward applied): feedback-error learning (Kawato, Furukawa and Suzuki, "A
hierarchical neural-network model for control and learning of voluntary movement", Biol.
Cybern. 57, 1987), whose fixed point is the feedforward that leaves the feedback nothing to
do but the unpredictable (the pushes, the wander, the contacts). Each update is projected
onto the physical box 0 <= theta <= theta_max (drag, inertia and friction only resist
motion; projection onto a known set, Goodwin and Sin, "Adaptive Filtering, Prediction and
Control", 1984, Sec. 3.7).

Because phi depends on the reference alone, the feedforward adds no feedback stiffness:
the tip stiffness the controller renders is the base PD's (the probe holds the master still
and sees tau_ff = 0), so :mod:`telehaptic_mj.control.budget` judges the PD's gains alone.

The feedforward's port is kept passive by an energy tank (Franken, Stramigioli, Misra,
Secchi and Macchelli, "Bilateral telemanipulation with time delays: a two-layer approach
combining passivity and transparency", IEEE Trans. Robotics 27(4), 2011), filled, as in
Ferraguti, Secchi and Fantuzzi ("A tank-based approach to impedance control with variable
stiffness", ICRA 2013), only with what the controller measurably dissipates: per
simulation, with w the slave's sensed joint rate [rad/s] (n_sim, 3) and w_ref the
reference's,

    E(t+1) = E(t) + h (P_d - tau_ff . w),
    P_d = sum_j B_j w_j^2 + f_j |w_j| + Kd_j (w_ref,j - w_j)^2   [W],

B the slave's joint damping and f its joints' Coulomb friction (the device's parameters),
Kd the coupling's damper; nothing of the trainee, whom the controller does not sense.
E(0) = 0, and tau_ff is scaled down so that E stays >= 0 (:func:`tank_scale`): the energy
the feedforward has put into the slave never exceeds what was dissipated before.

* :class:`ReferencePD` — the PD coupling ``"pd_ref"``, which also hands the reference's rate
  to its compensator (:class:`ReferenceCouplingState`);
* :class:`IdentifiedFeedforward` — the compensator ``"identified"``
  (:class:`IdentifiedState`, :func:`identified_kernel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import COPY, ROW, SHARED
from telehaptic_mj.control.compensators import Compensator, register
from telehaptic_mj.control.coupling import (
    CouplingGains,
    SlaveController,
    _servo_kernel,
    finish_kernel,
    register_coupling,
)
from telehaptic_mj.control.rls import rls_update_kernel
from telehaptic_mj.control.sensing import BACKDRIVE_FRICTION, levers
from telehaptic_mj.devices.params import PHANTOM_15, DeviceParams

V_SCALE = 0.05
"""V [rad/s]: about the reference's joint rates at the thesis's speed."""
A_SCALE = 0.05
"""A [rad/s^2]: about its joint accelerations (minimum-jerk passes)."""
SIGN_WIDTH = 0.02
"""v0 [rad/s]: the smoothed sign's width, 0.4 V: a narrower one turns the sensed rate's
quantisation noise at rest into torque dither (it is 0 at rest)."""
ACCEL_CUTOFF = 2.0
"""[Hz] The first-order low-pass on the differenced rate that gives the acceleration (the
minimum-jerk pass's acceleration changes over seconds; a wider band passes the differenced
encoder noise as torque dither)."""
DRAG_MAX = 20.0
"""[N s/m] The largest tip damping the feedforward may cancel: the trainee family's stiffest
grip (a wider box let the drag coefficient take up loads that are not drag)."""
MASS_MAX = 2.0
"""[kg] The largest tip mass it may move, above the family's 1.5 kg hand plus the arm."""
FRICTION_MAX = 0.06
"""[N] The largest tip friction it may cancel: the device's back-drive friction, which is
known (twice it let the friction coefficient of joint 2 sit at the box's edge, taking up
loads that are not friction, and inject more energy than the drag took)."""
P0 = 1.0
"""P(0) = P0 I: the coefficients' prior spread [N m]^2 over the target's noise [N m]^2, both
about 0.03 N m (a tenth of a joint's torque limit; the dither and the pushes in tau_servo)."""
LAMBDA = 0.9999
"""Forgetting factor: a memory of 10 s, one pass, for a trainee who changes grip."""
TANK_START = 0.0
"""E(0) [J]: the tank starts empty, so whatever the feedforward injects was first
dissipated."""


def theta_max(p: DeviceParams) -> np.ndarray:
    """The projection's box (3, 3) [N m]: per joint, the regressors' scales times the
    largest drag, inertia and friction at the joint's lever L_j (B L_j^2 V, M L_j^2 A,
    f L_j)."""
    lv = levers(p)
    return np.stack([DRAG_MAX * lv**2 * V_SCALE, MASS_MAX * lv**2 * A_SCALE,
                     FRICTION_MAX * lv], axis=1)


@njit(cache=True)
def reference_servo_kernel(ctl: ReferenceCouplingState, theta_ref: np.ndarray,
                           dtheta_ref: np.ndarray, theta: np.ndarray,
                           dtheta: np.ndarray) -> None:
    """The PD's first step (:func:`telehaptic_mj.control.coupling.servo_kernel`), and the
    reference's rate and the slave's sensed rate [rad/s] (n_sim, 3) copied to
    ``ctl.ref_rate`` and ``ctl.slave_rate`` for the compensator."""
    _servo_kernel(ctl.kp, ctl.kd, theta_ref, dtheta_ref, theta, dtheta, ctl.error,
                  ctl.tau_servo)
    for a in range(theta.shape[0]):
        for j in range(3):
            ctl.ref_rate[a, j] = dtheta_ref[a, j]
            ctl.slave_rate[a, j] = dtheta[a, j]


class ReferenceCouplingState(NamedTuple):
    """:class:`telehaptic_mj.control.coupling.CouplingState`'s fields and ``ref_rate``."""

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
    ref_rate: np.ndarray = np.zeros((0, 3))
    """The reference's rate [rad/s] (n_sim, 3), the compensator's array."""
    slave_rate: np.ndarray = np.zeros((0, 3))
    """The slave's sensed rate [rad/s] (n_sim, 3), the compensator's array."""

    axes = {"kp": ROW, "kd": ROW, "error": ROW, "tau_servo": ROW, "c2": SHARED, "c3": SHARED,
            "limit": SHARED, "quantum": SHARED, "tau": ROW, "tau_c": ROW, "tau_cmd": ROW,
            "ref_rate": ROW, "slave_rate": ROW}
    servo = reference_servo_kernel
    finish = finish_kernel


class ReferencePD(SlaveController):
    """The PD coupling, handing the reference's rate and the slave's sensed rate to its
    compensator's ``reference`` and ``rate`` arrays, its damping Kd and its DAC's step to
    the compensator's ``kd`` and ``quantum`` (:class:`IdentifiedFeedforward`; any other
    compensator ignores them)."""

    state_class = ReferenceCouplingState

    def __init__(
        self,
        slave: DeviceParams,
        gains: CouplingGains | Sequence[CouplingGains],
        compensator: Compensator,
        n_sim: int,
        torque_quantum: np.ndarray | None = None,
    ) -> None:
        super().__init__(slave, gains, compensator, n_sim, torque_quantum)
        rate = getattr(compensator, "reference", None)
        self.ref_rate = np.zeros((n_sim, 3)) if rate is None else rate
        rate = getattr(compensator, "rate", None)
        self.slave_rate = np.zeros((n_sim, 3)) if rate is None else rate
        # In place: the compensator's record holds these arrays.
        for name, value in (("kd", self.kd), ("quantum", self.quantum)):
            mine = getattr(compensator, name, None)
            if mine is not None:
                np.copyto(mine, value)
        self.state = self.state._replace(ref_rate=self.ref_rate, slave_rate=self.slave_rate)


register_coupling("pd_ref", ReferencePD)


@njit(cache=True)
def identified_kernel(comp: IdentifiedState, error: np.ndarray, tau_env: np.ndarray,
                      tau_servo: np.ndarray) -> None:
    """tau_ff (n_sim, 3) [N m] (module docstring): the acceleration from the reference's
    rate, one RLS step per joint on y = tau_servo + tau_ff(t-1) applied, the projection
    onto [0, theta_max], theta^T phi, then the energy tank's scale s (:func:`tank_scale`)."""
    n = 3
    for a in range(error.shape[0]):
        for j in range(3):
            v = comp.reference[a, j]
            raw = (v - comp.rate_prev[a, j]) / comp.h if comp.started[a] > 0.0 else 0.0
            comp.accel[a, j] += comp.accel_alpha * (raw - comp.accel[a, j])
            comp.rate_prev[a, j] = v
            comp.phi[a, j, 0] = v / comp.v_scale
            comp.phi[a, j, 1] = comp.accel[a, j] / comp.a_scale
            comp.phi[a, j, 2] = v / (abs(v) + comp.sign_width)
            comp.y[a, j] = tau_servo[a, j] + comp.applied_ff[a, j]
        comp.started[a] = 1.0
    if comp.adapt:
        rls_update_kernel(comp.q, comp.phi, comp.y, comp.lam, comp.p_max, comp.work,
                          comp.e, comp.dead_zone, comp.updates)
    for a in range(error.shape[0]):
        for j in range(3):
            qq = comp.q[a, j]
            out = 0.0
            for i in range(n):
                t = qq[i, n]
                hi = comp.theta_max[j, i]
                c = 0.0 if t < 0.0 else (hi if t > hi else t)
                if c != t:
                    comp.clipped[a, j] += 1
                    qq[i, n] = c
                    qq[n, i] = c
                d = abs(c - comp.theta0[a, j, i])
                if d > comp.move_max[a, j, i]:
                    comp.move_max[a, j, i] = d
                out += c * comp.phi[a, j, i]
            comp.tau[a, j] = out
        tank_scale(comp, a)


@njit(cache=True)
def tank_scale(comp: IdentifiedState, a: int) -> None:
    """Simulation ``a``'s tank before the step: the power credited this step,
    P_d = sum_j B_j w_j^2 + f_j |w_j| + Kd_j (w_ref,j - w_j)^2 [W] (w the sensed rate),
    and the power the feedforward would draw, P_ff = tau_ff . w; tau_ff is scaled by
    s = min(1, (E + h (P_d - P_q)) / (h P_ff)) when P_ff > 0, so that the tank after the
    step, E + h (P_d - P_ff - P_q), stays >= 0 whatever the DAC's rounding adds to the
    feedforward let through: P_q = sum_j q_j / 2 |w_j|, q the DAC's step."""
    device = 0.0
    damper = 0.0
    draw = 0.0
    margin = 0.0
    for j in range(3):
        w = comp.rate[a, j]
        dw = comp.reference[a, j] - w
        device += comp.damping[j] * w * w + comp.friction[j] * abs(w)
        damper += comp.kd[a, j] * dw * dw
        draw += comp.tau[a, j] * w
        margin += 0.5 * comp.quantum[j] * abs(w)
    fill = device + damper
    comp.fill[a] = fill
    comp.credited_device[a] += comp.h * device
    comp.steps[a] += 1
    avail = comp.tank[a] + comp.h * (fill - margin)
    if draw * comp.h > avail:
        s = avail / (draw * comp.h) if avail > 0.0 else 0.0
        comp.scaled[a] += 1
        for j in range(3):
            comp.tau[a, j] *= s


@njit(cache=True)
def identified_applied_kernel(comp: IdentifiedState, tau_c: np.ndarray,
                              tau_servo: np.ndarray) -> None:
    """Keeps the feedforward saturation and the DAC let through (n_sim, 3) [N m] (the next
    step's target adds it to the servo torque) and moves the tank by this step's energy,
    E += h (P_d - tau_ff,applied . w) [J]."""
    h = comp.h
    for a in range(tau_c.shape[0]):
        draw = 0.0
        for j in range(3):
            comp.applied_ff[a, j] = tau_c[a, j]
            draw += tau_c[a, j] * comp.rate[a, j]
        comp.tank[a] += h * (comp.fill[a] - draw)
        comp.credited[a] += h * comp.fill[a]
        comp.drawn[a] += h * draw
        if comp.tank[a] < comp.tank_min[a]:
            comp.tank_min[a] = comp.tank[a]


class IdentifiedState(NamedTuple):
    """:class:`IdentifiedFeedforward`'s record."""

    tau: np.ndarray
    """tau_ff (n_sim, 3) [N m]."""
    reference: np.ndarray
    """The reference's rate (n_sim, 3) [rad/s], written by the coupling
    (:class:`ReferencePD`)."""
    rate_prev: np.ndarray
    """Last step's (n_sim, 3) [rad/s]."""
    accel: np.ndarray
    """The reference's acceleration, low-passed (n_sim, 3) [rad/s^2]."""
    started: np.ndarray
    """1 after the first step (n_sim,)."""
    phi: np.ndarray
    """The regressors (n_sim, 3, 3)."""
    y: np.ndarray
    """The target (n_sim, 3) [N m]."""
    applied_ff: np.ndarray
    """The feedforward applied last step (n_sim, 3) [N m]."""
    q: np.ndarray
    """The RLS state [[P, theta], [theta^T, -V]] (n_sim, 3, 4, 4)."""
    theta0: np.ndarray
    """The coefficients' start (n_sim, 3, 3) [N m]."""
    move_max: np.ndarray
    """The largest |theta - theta0| so far (n_sim, 3, 3) [N m]."""
    theta_max: np.ndarray
    """The projection's box (3, 3) [N m] (:func:`theta_max`)."""
    clipped: np.ndarray
    """Coefficients the projection moved, counted (n_sim, 3) int64."""
    lam: np.ndarray
    """lambda per simulation (n_sim,)."""
    p_max: float
    """The wind-up guard on trace(P)."""
    work: np.ndarray
    """The RLS step's scratch (4,)."""
    e: np.ndarray
    """The a-priori errors (n_sim, 3) [N m]."""
    dead_zone: np.ndarray
    """No dead zone (3,) zeros."""
    updates: np.ndarray
    """RLS updates per joint (n_sim, 3) int64."""
    h: float
    """[s]"""
    accel_alpha: float
    """The acceleration's low-pass gain per step."""
    v_scale: float
    a_scale: float
    sign_width: float
    adapt: bool
    rate: np.ndarray
    """The slave's sensed rate w (n_sim, 3) [rad/s], written by the coupling."""
    kd: np.ndarray
    """The coupling's damping Kd (n_sim, 3) [N m s/rad], copied by the coupling."""
    quantum: np.ndarray
    """The DAC's step q (3,) [N m], copied by the coupling (0: exact torques)."""
    damping: np.ndarray
    """The slave's joint damping B (3,) [N m s/rad] (its parameters)."""
    friction: np.ndarray
    """The slave's joints' Coulomb friction f (3,) [N m]: the PHANToM 1.5's back-drive
    friction at each lever, which the realistic chain's scene has (a run with ideal
    sensing, whose scene has none, is credited it all the same)."""
    fill: np.ndarray
    """This step's credited power P_d (n_sim,) [W]."""
    tank: np.ndarray
    """The tank's energy E (n_sim,) [J]."""
    tank_min: np.ndarray
    """Its smallest so far (n_sim,) [J]."""
    credited: np.ndarray
    """Energy credited so far, sum h P_d (n_sim,) [J]."""
    credited_device: np.ndarray
    """The part of it the joints' damping and friction dissipated (n_sim,) [J]."""
    drawn: np.ndarray
    """Net energy the feedforward drew, sum h tau_ff . w (n_sim,) [J]."""
    scaled: np.ndarray
    """Steps whose feedforward the tank scaled down (n_sim,) int64."""
    steps: np.ndarray
    """Steps taken (n_sim,) int64."""

    axes = {"tau": ROW, "reference": ROW, "rate_prev": ROW, "accel": ROW, "started": ROW,
            "phi": ROW, "y": ROW, "applied_ff": ROW, "q": ROW, "theta0": ROW,
            "move_max": ROW, "theta_max": SHARED, "clipped": ROW, "lam": ROW,
            "p_max": SHARED, "work": COPY, "e": ROW, "dead_zone": SHARED, "updates": ROW,
            "h": SHARED, "accel_alpha": SHARED, "v_scale": SHARED, "a_scale": SHARED,
            "sign_width": SHARED, "adapt": SHARED, "rate": ROW, "kd": ROW, "quantum": SHARED,
            "damping": SHARED, "friction": SHARED, "fill": ROW, "tank": ROW, "tank_min": ROW,
            "credited": ROW, "credited_device": ROW, "drawn": ROW, "scaled": ROW, "steps": ROW}
    kernel = identified_kernel
    applied = identified_applied_kernel


@register
class IdentifiedFeedforward(Compensator):
    """The identified feedforward (module docstring), for the PHANToM 1.5 slave at 1 kHz,
    from theta = 0 (no feedforward until the run has shown what the load is)."""

    name = "identified"
    timestep = 0.001

    def __init__(self, n_sim: int, adapt: bool = True) -> None:
        super().__init__(n_sim)
        h = self.timestep
        self.reference = np.zeros((n_sim, 3))
        q = np.zeros((n_sim, 3, 4, 4))
        q[:, :, :3, :3] = P0 * np.eye(3)
        self.q = q
        self.theta0 = np.zeros((n_sim, 3, 3))
        self.rate = np.zeros((n_sim, 3))
        self.kd = np.zeros((n_sim, 3))
        self.quantum = np.zeros(3)
        p = PHANTOM_15
        self.state = IdentifiedState(
            self.tau, self.reference, np.zeros((n_sim, 3)), np.zeros((n_sim, 3)),
            np.zeros(n_sim), np.zeros((n_sim, 3, 3)), np.zeros((n_sim, 3)),
            np.zeros((n_sim, 3)), q, self.theta0, np.zeros((n_sim, 3, 3)),
            np.ascontiguousarray(theta_max(PHANTOM_15)), np.zeros((n_sim, 3), dtype=np.int64),
            np.full(n_sim, LAMBDA), 3.0 * P0, np.zeros(4), np.zeros((n_sim, 3)), np.zeros(3),
            np.zeros((n_sim, 3), dtype=np.int64), h,
            float(1.0 - np.exp(-2.0 * np.pi * ACCEL_CUTOFF * h)), V_SCALE, A_SCALE,
            SIGN_WIDTH, bool(adapt), self.rate, self.kd, self.quantum,
            np.ascontiguousarray(p.damping_array),
            BACKDRIVE_FRICTION * levers(p), np.zeros(n_sim), np.full(n_sim, TANK_START),
            np.full(n_sim, TANK_START), np.zeros(n_sim), np.zeros(n_sim), np.zeros(n_sim),
            np.zeros(n_sim, dtype=np.int64), np.zeros(n_sim, dtype=np.int64))

    def identified(self) -> np.ndarray:
        """The identified theta (n_sim, 3, 3) [N m], a view (not :meth:`coefficients`:
        the loop logs that as the ARX filters' model)."""
        return self.q[:, :, :3, 3]

    def covariance_trace(self) -> np.ndarray:
        return np.trace(self.q[:, :, :3, :3], axis1=2, axis2=3)

    def activity(self) -> dict[str, np.ndarray]:
        """What the estimator did (:meth:`Compensator.activity`); ``rejected`` counts the
        coefficients the projection moved, ``trace_p_max`` is trace(P(0)) (P only shrinks
        under the guard)."""
        st = self.state
        return {"updates": st.updates.copy(), "rejected": st.clipped.copy(),
                "trace_p_end": self.covariance_trace().copy(),
                "trace_p_max": np.full((self.tau.shape[0], 3), 3.0 * P0),
                "theta0": self.theta0.copy(), "theta_end": self.identified().copy(),
                "move_max": st.move_max.copy(),
                "tank_energy_min_j": st.tank_min.copy(), "tank_energy_end_j": st.tank.copy(),
                "tank_credited_j": st.credited.copy(),
                "tank_credited_device_j": st.credited_device.copy(),
                "tank_drawn_j": st.drawn.copy(),
                "scaled_fraction": st.scaled / np.maximum(st.steps, 1)}
