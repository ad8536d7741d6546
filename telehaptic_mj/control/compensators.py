"""The compensators that choose the slave's correction torque tau_c.

* :class:`Compensator` — what the controller and the loop need of one: its state is a
  record (:mod:`telehaptic_mj.backend.records`) whose class names its two kernels,
  ``kernel(record, error, tau_env, tau_servo)``, which writes tau_c into the record's
  ``tau`` (n_sim, 3), and
  ``applied(record, tau_c, tau_servo)``, which :meth:`Compensator.update` and
  :meth:`Compensator.applied` call and the compiled loop calls alike;
* :class:`NoCompensation` — tau_c = 0 (case 2; :class:`NoCompensationState`);
* :class:`FeedforwardCompensation` — tau_c = -tau_env(t-1), the measured environment
  torque cancelled one step late (baseline ``3ff``; :class:`FeedforwardState`);
* :class:`RLSCompensation` — the thesis's per-joint RLS filters (Section 4.10, cases 3, 4;
  :class:`RLSState`);
* :class:`RLSSettings` — their settings: forgetting, weighting, projection, budget;
* :data:`COMPENSATORS` — the compensators by ``RunConfig.compensation``: adding one is a
  module with its class, record and kernels, and an entry here (:func:`register`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import COPY, ROW, SHARED, hook, run
from telehaptic_mj.control.rls import BatchRLS, physical_arx, rls_update_kernel
from telehaptic_mj.errors import OptionError

run_applied = hook("applied")
"""``run_applied(record, tau_c, tau_servo)``: a compensator's second step, after saturation
(``type(record).applied``)."""


@njit  # generic over record classes: not cached (telehaptic_mj.control.coupling.controller_step)
def nothing_applied_kernel(comp: NamedTuple, tau_c: np.ndarray, tau_servo: np.ndarray) -> None:
    """The ``applied`` step of a compensator that keeps no history: nothing."""


class Compensator:
    """The correction torque tau_c of a batch of ``n_sim`` simulations, (n_sim, 3) [N m].

    Per step the controller calls :meth:`update` with the tracking error, then
    :meth:`applied` with what saturation let through; both call the kernels of the
    compensator's record :attr:`state`, which the compiled loop calls. A subclass makes its
    record in ``__init__``. :meth:`coefficients` is the model the loop logs (None without
    one), :attr:`history_width` its width per simulation.
    """

    name: ClassVar[str]
    history_width: ClassVar[int] = 0
    """Values per simulation of :meth:`coefficients` (0: no model to log)."""
    state: NamedTuple
    """The compensator's record: ``tau`` (n_sim, 3) [N m], its last correction, and
    whatever else its kernels need."""

    def __init__(self, n_sim: int) -> None:
        self.tau = np.zeros((n_sim, 3))

    def update(self, error: np.ndarray, tau_env: np.ndarray, tau_servo: np.ndarray) -> np.ndarray:
        """The correction for this step [N m], (n_sim, 3), from the tracking error e(t)
        [rad], the environment torque of the last step and this step's servo torque [N m],
        each (n_sim, 3) (the record's ``kernel``, which writes it into ``state.tau``)."""
        run(self.state, error, tau_env, tau_servo)
        return self.state.tau

    def applied(self, tau_c: np.ndarray, tau_servo: np.ndarray) -> None:
        """The correction actually applied after saturation and this step's servo torque
        [N m], (n_sim, 3), for the filters' history (the record's ``applied``)."""
        run_applied(self.state, tau_c, tau_servo)

    def coefficients(self) -> np.ndarray | None:
        """The compensator's model, updated in place every step (a read-only view of
        shape (n_sim, 3, history_width // 3)), or None."""
        return None

    def covariance_trace(self) -> np.ndarray | None:
        """trace(P) of the model's estimator per simulation and joint, (n_sim, 3), or None."""
        return None

    def covariance_trace_max(self) -> np.ndarray | None:
        """The largest trace(P) per simulation and joint so far, (n_sim, 3), kept by the
        kernel that updates the estimator, or None."""
        return None

    def activity(self) -> dict[str, np.ndarray] | None:
        """What the estimator did so far, or None without one: copies of ``updates`` and
        ``rejected`` (n_sim, 3) (updates kept and undone), ``trace_p_end`` and ``trace_p_max``
        (n_sim, 3) (trace(P) now and its largest), ``theta0`` and ``theta_end``
        (n_sim, 3, n_par) (the model's start and now) and ``move_max`` (n_sim, 3, n_par) (the
        largest |theta - theta0| per coefficient), all kept by the kernel that runs."""
        return None


@njit(cache=True)
def no_compensation_kernel(comp: NoCompensationState, error: np.ndarray, tau_env: np.ndarray,
                           tau_servo: np.ndarray) -> None:
    """tau_c = 0 (``comp.tau`` stays zero)."""


class NoCompensationState(NamedTuple):
    """:class:`NoCompensation`'s record."""

    tau: np.ndarray
    """tau_c = 0, (n_sim, 3) [N m]."""

    axes = {"tau": ROW}
    kernel = no_compensation_kernel
    applied = nothing_applied_kernel


class NoCompensation(Compensator):
    """tau_c = 0."""

    name = "none"

    def __init__(self, n_sim: int) -> None:
        super().__init__(n_sim)
        self.state = NoCompensationState(self.tau)


@njit(cache=True)
def feedforward_kernel(comp: FeedforwardState, error: np.ndarray, tau_env: np.ndarray,
                       tau_servo: np.ndarray) -> None:
    """tau_c(t) = -tau_env(t-1), (n_sim, 3) [N m], into ``comp.tau``."""
    tau = comp.tau
    for a in range(tau.shape[0]):
        for j in range(3):
            tau[a, j] = -tau_env[a, j]


class FeedforwardState(NamedTuple):
    """:class:`FeedforwardCompensation`'s record."""

    tau: np.ndarray
    """tau_c (n_sim, 3) [N m]."""

    axes = {"tau": ROW}
    kernel = feedforward_kernel
    applied = nothing_applied_kernel


class FeedforwardCompensation(Compensator):
    """tau_c = -tau_env(t-1): cancel the measured environment torque, one step late."""

    name = "feedforward"

    def __init__(self, n_sim: int) -> None:
        super().__init__(n_sim)
        self.state = FeedforwardState(self.tau)


@dataclass(frozen=True)
class RLSSettings:
    """The filters' settings: forgetting factor, initial covariance, control weighting."""

    lam: float = 0.98
    p0: float = 1e4
    rho: float = 1e-9
    """Control weighting [rad^2/(N m)^2]; see :class:`RLSCompensation`."""
    p_max: float | None = 4e4
    """Wind-up guard on trace(P) (see :class:`telehaptic_mj.control.rls.BatchRLS`)."""
    prior: bool = True
    """Start the filters from the Chapter 3 model of each joint
    (:func:`telehaptic_mj.control.rls.joint_arx_prior`) instead of zero: with zero, a
    filter whose joint sees no contact (inside the tube) never learns the sign of b1 and
    stays idle."""
    warmup: int = 0
    """Steps of identification before the correction is applied (0: the prior is good
    enough to act on at once; a warm-up leaves a start transient in the error)."""
    b1_floor: float = 0.1
    """Projection: b1 is kept <= b1_floor times the prior's b1 (both negative) ..."""
    b1_ceiling: float = 10.0
    """... and >= b1_ceiling times it: the joint's inertia (b1 = -h^2 / M) is taken to lie
    within a decade of the prior's either way (projection onto a known interval, Goodwin
    and Sin, Sec. 3.7)."""
    prior_hand_mass: float = 0.554
    """The trainee's hand mass [kg] the prior assumes (the nominal hand of
    :class:`telehaptic_mj.world.hands.HandImpedance`): the controller does not know the real
    trainee's."""
    adapt: bool = True
    """Update the filters every step; False freezes them at their start (the prior): the
    same correction with a fixed model, the non-adaptive baseline."""
    disturbance: bool = True
    """Add the last prediction error to the prediction (a persisting-disturbance estimate,
    which gives the correction integral action)."""
    budget: float = 0.9
    """Fraction of the device's stiffness (``DeviceParams.max_stiffness``, at each joint's
    lever) that coupling and correction together may render: the weighting per joint is
    raised to rho_j = max(rho, |b1| / k_j - b1^2) so that the correction's gain
    |b1| / (b1^2 + rho_j) stays within k_j = budget * K_max L_j^2 - Kp_j. ``inf``: no cap.
    Below 1 because L_j^2 is the joint-space image of K_max at the nominal pose only, and
    the correction's integral action stiffens the hold; :mod:`telehaptic_mj.experiments.probe`
    checks
    the tip stiffness the whole controller renders."""
    dead_zone: float = 2.0
    """[encoder counts of the slave] The filters do not update while their prediction
    error is within this many counts (:func:`telehaptic_mj.control.rls.rls_update_kernel`): the
    encoders' rounding is noise in e, which under poor excitation (a slow pass) drives an
    equation-error estimate away from the plant. No effect with exact sensing."""
    b1_min: float = 1e-7
    """The correction acts only while b1 < -b1_min [rad/(N m)]: a torque must reduce the
    error (b1 < 0, e = theta_ref - theta); an estimate of the wrong sign, as RLS gives
    in its first steps or under saturation, would turn the correction into positive
    feedback."""

    start_sd: tuple[float, float] | None = None
    """The start covariance from the prior's uncertainty: (sigma_a, sigma_b), the standard
    deviation of a1 and a2 [1] and of b1 and b2 relative to the prior's |b1| [1], giving
    P(0) = diag(sigma_a^2, sigma_a^2, (sigma_b b1)^2, (sigma_b b1)^2) / :attr:`noise_sd`^2:
    RLS is then the Bayesian estimate with that prior on theta and equation-error noise of
    ``noise_sd`` (Ljung, "System Identification", 2nd ed., Sec. 11.2). None: the thesis's
    P(0) = p0 I, which for b (of order 1e-5 rad/(N m)) is a prior spread of 1e2 and lets the
    first updates that pass the dead zone set b to whatever fits one sample."""
    noise_sd: float = 4e-5
    """[rad] The equation error's noise that :attr:`start_sd` is relative to: the slave's
    encoder rounding, one count (1.4e-4 / 1.8e-4 rad) over sqrt(12)."""
    tip_budget: bool = False
    """Cap the correction by the tip stiffness matrix along the path: the correction's
    stiffness per joint is the largest share of budget * K_max L_j^2 - Kp_j for which
    coupling and correction render at most budget * K_max in every direction at every
    pose of the path (:func:`telehaptic_mj.control.budget.tip_capped_extra`). False: the
    per-joint cap alone, which the Jacobian's cross-coupling exceeds off-axis."""
    physical: bool = False
    """Undo an update after which a joint's model is not physical (a pole outside
    :data:`telehaptic_mj.control.rls.POLE_RADIUS` or a static gain of the wrong sign:
    :func:`physical_arx`), a projection onto the stability region (Goodwin and Sin,
    Sec. 3.7). False: the thesis's filter, which keeps whatever the data give."""

    def __post_init__(self) -> None:
        if self.start_sd is not None and not (
                len(self.start_sd) == 2 and all(np.isfinite(v) and v > 0 for v in self.start_sd)):
            raise OptionError(f"RLS start_sd must be two positive numbers (sigma_a, sigma_b), "
                              f"got {self.start_sd!r}")
        if not (self.noise_sd > 0.0 and np.isfinite(self.noise_sd)):
            raise OptionError(f"RLS noise_sd must be finite and > 0, got {self.noise_sd!r}")
        if not (0.0 < self.lam <= 1.0):
            raise OptionError(f"RLS forgetting factor lambda must be in (0, 1], got {self.lam!r}")
        if not (self.p0 > 0.0) or not np.isfinite(self.p0):
            raise OptionError(f"RLS P(0) scale must be finite and > 0, got {self.p0!r}")
        if not (self.rho >= 0.0) or not np.isfinite(self.rho):
            raise OptionError(f"RLS control weighting rho must be finite and >= 0: {self.rho!r}")
        if self.warmup < 0 or not (self.b1_min >= 0.0):
            raise OptionError("RLS warmup and b1_min must be >= 0")


@njit(cache=True, error_model="numpy")
def _rls_correction_kernel(
    q: np.ndarray,
    work: np.ndarray,
    e_buf: np.ndarray,
    phi: np.ndarray,
    error: np.ndarray,
    tau_env: np.ndarray,
    tau_servo: np.ndarray,
    hist: np.ndarray,
    lam: np.ndarray,
    p_max: float,
    b1_max: np.ndarray,
    b1_lo: np.ndarray,
    rho: np.ndarray,
    k_avail: np.ndarray,
    b1_min: float,
    update: bool,
    act: bool,
    disturbance: bool,
    dead_zone: np.ndarray,
    tau_out: np.ndarray,
    updates: np.ndarray,
    physical: bool,
    q_prev: np.ndarray,
    rejected: np.ndarray,
) -> None:
    """One step of :class:`RLSCompensation` for every simulation and joint (its
    docstring for the equations). ``hist`` (n_sim, 3, 4) holds e(t-1), e(t-2), d(t-1),
    d(t-2); d(t-1) gets tau_env(t-1) added here, its servo and correction parts were stored
    by :meth:`RLSCompensation.applied`. ``q`` is the filters' state (``BatchRLS.q``);
    ``lam`` (n_sim,), ``rho`` (n_sim,) and ``k_avail`` (n_sim, 3) are per simulation.
    ``updates`` (n_sim, 3) counts the updates kept; with ``physical``, an update after which
    :func:`telehaptic_mj.control.rls.physical_arx` fails is undone (``q`` restored from
    ``q_prev``, (n_sim, 3, 5, 5)) and counted in ``rejected`` (n_sim, 3) instead."""
    n_sim = error.shape[0]
    n = q.shape[2] - 1
    for a in range(n_sim):
        for j in range(3):
            hist[a, j, 2] += tau_env[a, j]  # d(t-1) complete
    if update:
        for a in range(n_sim):
            for j in range(3):
                phi[a, j, 0] = -hist[a, j, 0]
                phi[a, j, 1] = -hist[a, j, 1]
                phi[a, j, 2] = hist[a, j, 2]
                phi[a, j, 3] = hist[a, j, 3]
        if physical:
            _copy_models(q, q_prev)
        rls_update_kernel(q, phi, error, lam, p_max, work, e_buf, dead_zone, updates)
        # Projection of b1 onto its physical sign and scale (Goodwin and Sin, Sec. 3.7).
        for a in range(n_sim):
            for j in range(3):
                b = min(max(q[a, j, 2, n], b1_lo[a, j]), b1_max[a, j])
                q[a, j, 2, n] = b
                q[a, j, n, 2] = b
        if physical:
            for a in range(n_sim):
                for j in range(3):
                    th = q[a, j]
                    # The model before this step was physical (the prior is, and every
                    # step keeps it so): a model that is not has just been updated.
                    if not physical_arx(th[0, n], th[1, n], th[2, n], th[3, n]):
                        for r in range(n + 1):  # th <- q_prev[a, j], element by element
                            for c in range(n + 1):
                                th[r, c] = q_prev[a, j, r, c]
                        updates[a, j] -= 1
                        rejected[a, j] += 1
    for a in range(n_sim):
        for j in range(3):
            th = q[a, j]
            # e(t+1) predicted with tau_c(t) = 0 and tau_env(t) ~ tau_env(t-1).
            pred = (
                -th[0, n] * error[a, j]
                - th[1, n] * hist[a, j, 0]
                + th[2, n] * (tau_servo[a, j] + tau_env[a, j])
                + th[3, n] * hist[a, j, 2]
            )
            if update and disturbance:
                pred += e_buf[a, j]
            b1 = th[2, n]
            if act and b1 < -b1_min and k_avail[a, j] > 0.0:
                # The weighting that keeps the gain |b1| / (b1^2 + r) within k_avail.
                r = max(rho[a], -b1 / k_avail[a, j] - b1 * b1)
                tau_out[a, j] = -b1 * pred / (b1 * b1 + r)
            else:
                tau_out[a, j] = 0.0
            # Shift: e(t-2) <- e(t-1) <- e(t); d(t-2) <- d(t-1) (d(t) set by applied()).
            hist[a, j, 1] = hist[a, j, 0]
            hist[a, j, 0] = error[a, j]
            hist[a, j, 3] = hist[a, j, 2]


@njit(cache=True)
def _copy_models(q: np.ndarray, out: np.ndarray) -> None:
    """out <- q for (n_sim, 3, n + 1, n + 1) arrays, element by element: the loop's step is
    compiled without numba's runtime, which ``out[...] = q`` needs (to check for overlap)."""
    for a in range(q.shape[0]):
        for j in range(q.shape[1]):
            for r in range(q.shape[2]):
                for c in range(q.shape[3]):
                    out[a, j, r, c] = q[a, j, r, c]


@njit(cache=True)
def _store_torque_kernel(tau_c: np.ndarray, tau_servo: np.ndarray, hist: np.ndarray) -> None:
    """hist[..., 2] = d(t) = tau_c + tau_servo, compiled (a strided numpy add costs more)."""
    for a in range(tau_c.shape[0]):
        for j in range(3):
            hist[a, j, 2] = tau_c[a, j] + tau_servo[a, j]


class RLSCompensation(Compensator):
    """Per-joint RLS-identified ARX error model and one-step-ahead correction.

    Per joint an ARX(2, 2, 1) model of the tracking error
    e = theta_ref - theta driven by the joint torque d = tau_servo + tau_c + tau_env,

        e(t) = -a1 e(t-1) - a2 e(t-2) + b1 d(t-1) + b2 d(t-2),

    is identified by exponentially weighted RLS (lambda = 0.98, P(0) = 1e4 I,
    :mod:`telehaptic_mj.control.rls`). After each update the filter predicts the next error
    with tau_c = 0 and the environment torque held at its last value,

        e0(t+1) = -a1 e(t) - a2 e(t-1) + b1 (tau_servo(t) + tau_env(t-1)) + b2 d(t-1) + eps(t),

    eps(t) the last a-priori prediction error (the trainee's unmeasured force, mostly), taken
    to persist one step: a disturbance estimate that gives the correction integral action.
    The correction is the weighted one-step-ahead choice (Goodwin and Sin, "Adaptive
    Filtering, Prediction and Control", 1984)

        tau_c(t) = -b1 e0(t+1) / (b1^2 + rho)  = argmin  e(t+1)^2 + rho tau_c^2.


    What keeps it coherent and stable:

    * the filters start from the Chapter 3 model of each joint with the nominal hand at the
      tip (:func:`telehaptic_mj.control.rls.joint_arx_prior`): a joint that sees no contact
      never learns the sign of b1 from closed-loop data alone;
    * b1 is projected onto [b1_ceiling, b1_floor] times the prior's b1 (Goodwin and Sin,
      Sec. 3.7): an estimate of the wrong sign would make the correction positive feedback;
    * ``p_max`` bounds trace(P) (covariance wind-up under poor excitation);
    * a dead zone of a few encoder counts stops updates on quantisation noise;
    * the weighting per joint is raised so that the correction's gain stays within the
      device's stiffness budget (:attr:`RLSSettings.budget`);
    * optionally (:attr:`RLSSettings.start_sd`, :attr:`RLSSettings.physical`, case 3g), a
      start covariance from the prior's spread and an undo of every update that leaves the
      model unphysical (:func:`physical_arx`).

    With the thesis's settings and the dead zone, the filters seldom update on a 12 s run:
    the correction is then the prior model's at the budget's cap.
    :meth:`activity` reports what they did.

    ``coefficients()`` is [a1, a2, b1, b2] per simulation and joint, shape (n_sim, 3, 4).
    """

    name = "rls"
    history_width = 12

    def __init__(
        self,
        n_sim: int,
        settings: RLSSettings | None = None,
        theta0: np.ndarray | None = None,
        k_avail: np.ndarray | None = None,
        dead_zone: np.ndarray | None = None,
        rho: np.ndarray | None = None,
        lam: np.ndarray | None = None,
    ) -> None:
        """``k_avail`` (3,) or (n_sim, 3) [N m/rad]: the stiffness the correction may add
        per joint (:attr:`RLSSettings.budget`), for every simulation or per simulation;
        None: no cap. ``dead_zone`` (3,) [rad]: the filters' dead zone per joint
        (:attr:`RLSSettings.dead_zone` encoder counts); None: none. ``rho`` (n_sim,) and
        ``lam`` (n_sim,): the control weighting and the forgetting factor per simulation
        (None: ``settings.rho``, ``settings.lam`` for all)."""
        super().__init__(n_sim)
        s = settings or RLSSettings()
        k = np.full(3, np.inf) if k_avail is None else np.asarray(k_avail, float)
        self.k_avail = np.ascontiguousarray(np.broadcast_to(k, (n_sim, 3)))
        self.rho = np.full(n_sim, s.rho) if rho is None else np.asarray(rho, float).reshape(n_sim)
        self.lam = np.full(n_sim, s.lam) if lam is None else np.asarray(lam, float).reshape(n_sim)
        self.dead_zone = np.zeros(3) if dead_zone is None else np.asarray(dead_zone, float)
        self.settings = s
        self.rls = BatchRLS(n_sim, 3, 4, lam=s.lam, p0=s.p0, p_max=s.p_max, theta0=theta0)
        if s.start_sd is not None:
            if theta0 is None:
                raise OptionError("RLS start_sd scales P(0) by the prior's b1: it needs the "
                                  "prior (RLSSettings.prior)")
            b1 = np.broadcast_to(np.asarray(theta0, float)[..., 2], (n_sim, 3))
            sd = np.empty((n_sim, 3, 4))
            sd[..., :2] = s.start_sd[0]
            sd[..., 2:] = (s.start_sd[1] * b1)[..., None]
            q = self.rls.q
            q[..., :4, :4] = 0.0
            for i in range(4):
                q[..., i, i] = (sd[..., i] / s.noise_sd) ** 2
        # Parameter projection: b1 is kept at or below a fraction of the prior's (negative)
        # b1, the physically known sign and scale; +inf (no projection) without a prior.
        self._b1_max = np.full((n_sim, 3), np.inf)
        self._b1_lo = np.full((n_sim, 3), -np.inf)
        if theta0 is not None:
            self._b1_max[...] = np.asarray(theta0)[..., 2] * s.b1_floor
            self._b1_lo[...] = np.asarray(theta0)[..., 2] * s.b1_ceiling
        self._p_max = -1.0 if s.p_max is None else float(s.p_max)
        self._hist = np.zeros((n_sim, 3, 4))  # e(t-1), e(t-2), d(t-1), d(t-2)
        self._phi = np.zeros((n_sim, 3, 4))
        self._work = np.zeros(5)
        self._e = np.zeros((n_sim, 3))
        self.state = RLSState(
            self.tau, self.rls.q, self._work, self._e, self._phi, self._hist, self.lam,
            self._p_max, self._b1_max, self._b1_lo, self.rho, self.k_avail, float(s.b1_min),
            bool(s.adapt), int(s.warmup), bool(s.disturbance), self.dead_zone,
            np.zeros(n_sim, dtype=np.int64), np.zeros((n_sim, 3)),
            np.zeros((n_sim, 3), dtype=np.int64), bool(s.physical), np.zeros((n_sim, 3, 5, 5)),
            np.zeros((n_sim, 3), dtype=np.int64), self.rls.theta.copy(), np.zeros((n_sim, 3, 4)))

    def coefficients(self) -> np.ndarray:
        return self.rls.theta

    def covariance_trace(self) -> np.ndarray:
        n = self.rls.q.shape[-1] - 1
        return np.trace(self.rls.q[..., :n, :n], axis1=2, axis2=3)

    def covariance_trace_max(self) -> np.ndarray:
        return self.state.trace_max

    def activity(self) -> dict[str, np.ndarray]:
        st = self.state
        return {"updates": st.updates.copy(), "rejected": st.rejected.copy(),
                "trace_p_end": self.covariance_trace(), "trace_p_max": st.trace_max.copy(),
                "theta0": st.theta0.copy(), "theta_end": self.rls.theta.copy(),
                "move_max": st.move_max.copy()}


@njit(cache=True)
def rls_compensator_kernel(comp: RLSState, error: np.ndarray, tau_env: np.ndarray,
                           tau_servo: np.ndarray) -> None:
    """One step of :class:`RLSCompensation` (its record ``comp``): the filters updated
    with e(t), tau_env(t-1) and tau_servo(t) (from the third step on, the regressor
    needing two steps of history), and tau_c(t) [N m] (n_sim, 3) into ``comp.tau``
    (:func:`_rls_correction_kernel`); ``comp.trace_max`` keeps the largest trace(P) per
    simulation and joint, ``comp.move_max`` the largest |theta - theta(0)| per coefficient,
    ``comp.updates`` and ``comp.rejected`` count the updates kept and undone."""
    steps = comp.count[0]
    update = steps >= 2 and comp.adapt
    for a in range(comp.count.shape[0]):
        comp.count[a] = steps + 1
    _rls_correction_kernel(comp.q, comp.work, comp.e_buf, comp.phi, error, tau_env, tau_servo,
                           comp.hist, comp.lam, comp.p_max, comp.b1_max, comp.b1_lo, comp.rho,
                           comp.k_avail, comp.b1_min, update, steps + 1 > comp.warmup,
                           comp.disturbance, comp.dead_zone, comp.tau, comp.updates,
                           comp.physical, comp.q_prev, comp.rejected)
    n = comp.q.shape[2] - 1
    for a in range(comp.q.shape[0]):
        for j in range(comp.q.shape[1]):
            trace = 0.0
            for i in range(n):
                trace += comp.q[a, j, i, i]
                move = abs(comp.q[a, j, i, n] - comp.theta0[a, j, i])
                comp.move_max[a, j, i] = max(comp.move_max[a, j, i], move)
            comp.trace_max[a, j] = max(comp.trace_max[a, j], trace)


@njit(cache=True)
def rls_applied_kernel(comp: RLSState, tau_c: np.ndarray, tau_servo: np.ndarray) -> None:
    """d(t) = tau_servo(t) + tau_c(t) into the filters' history (tau_env(t) is added at the
    next step)."""
    _store_torque_kernel(tau_c, tau_servo, comp.hist)


class RLSState(NamedTuple):
    """:class:`RLSCompensation`'s record (its docstring for the equations)."""

    tau: np.ndarray
    """tau_c (n_sim, 3) [N m]."""
    q: np.ndarray
    """The filters' state Q = [[P, theta], [theta^T, -V]] (n_sim, 3, 5, 5)
    (:class:`telehaptic_mj.control.rls.BatchRLS`)."""
    work: np.ndarray
    """Scratch (5,)."""
    e_buf: np.ndarray
    """The last a-priori prediction errors (n_sim, 3) [rad]."""
    phi: np.ndarray
    """The regressors (n_sim, 3, 4)."""
    hist: np.ndarray
    """e(t-1), e(t-2) [rad], d(t-1), d(t-2) [N m] (n_sim, 3, 4)."""
    lam: np.ndarray
    """The forgetting factor per simulation (n_sim,)."""
    p_max: float
    """The wind-up guard on trace(P) (<= 0: none)."""
    b1_max: np.ndarray
    """The projection's upper bound of b1 (n_sim, 3) [rad/(N m)]."""
    b1_lo: np.ndarray
    """Its lower bound (n_sim, 3) [rad/(N m)]."""
    rho: np.ndarray
    """The control weighting per simulation (n_sim,) [rad^2/(N m)^2]."""
    k_avail: np.ndarray
    """The stiffness the correction may add (n_sim, 3) [N m/rad]."""
    b1_min: float
    """[rad/(N m)] (:attr:`RLSSettings.b1_min`)."""
    adapt: bool
    warmup: int
    """Steps before the correction acts."""
    disturbance: bool
    dead_zone: np.ndarray
    """The filters' dead zone per joint (3,) [rad]."""
    count: np.ndarray
    """Steps taken so far, per simulation (n_sim,) int."""
    trace_max: np.ndarray
    """The largest trace(P) over the steps so far, per simulation and joint (n_sim, 3)
    (0 before the first)."""
    updates: np.ndarray
    """Updates kept so far, per simulation and joint (n_sim, 3) int64."""
    physical: bool
    """Undo an update after which the model is not physical (:attr:`RLSSettings.physical`)."""
    q_prev: np.ndarray
    """The filters' state before this step's update (n_sim, 3, 5, 5), to undo it."""
    rejected: np.ndarray
    """Updates undone so far, per simulation and joint (n_sim, 3) int64."""
    theta0: np.ndarray
    """The filters' start [a1, a2, b1, b2] (n_sim, 3, 4)."""
    move_max: np.ndarray
    """The largest |theta - theta0| over the steps so far, per coefficient (n_sim, 3, 4)."""

    axes = {"tau": ROW, "q": ROW, "work": COPY, "e_buf": ROW, "phi": ROW, "hist": ROW,
            "lam": ROW, "p_max": SHARED, "b1_max": ROW, "b1_lo": ROW, "rho": ROW,
            "k_avail": ROW, "b1_min": SHARED, "adapt": SHARED, "warmup": SHARED,
            "disturbance": SHARED, "dead_zone": SHARED, "count": ROW, "trace_max": ROW,
            "updates": ROW, "physical": SHARED, "q_prev": ROW, "rejected": ROW,
            "theta0": ROW, "move_max": ROW}
    kernel = rls_compensator_kernel
    applied = rls_applied_kernel


COMPENSATORS: dict[str, type[Compensator]] = {
    "none": NoCompensation,
    "feedforward": FeedforwardCompensation,
    "rls": RLSCompensation,
}
"""The compensators by name (``RunConfig.compensation``); a compensator other than
:class:`RLSCompensation` is made as ``cls(n_sim)``."""


def register(cls: type[Compensator]) -> type[Compensator]:
    """Add ``cls`` to :data:`COMPENSATORS` under its ``name`` (usable as a decorator)."""
    COMPENSATORS[cls.name] = cls
    return cls
