"""Batched exponentially weighted recursive least squares (RLS).

The thesis's compensation (Sections 4.7-4.10) runs one second-order ARX filter per joint,
identified online by RLS with forgetting factor lambda = 0.98 and P(0) = 1e4 I. This module
holds that estimator for a batch of ``n_sim`` simulations x ``n_ch`` channels (the three
joints) at once, allocation-free, for the 1 kHz loop:

* :class:`BatchRLS` — the estimator: its equations, the wind-up guard, update, prediction
  and loss;
* :func:`rls_update_kernel` — its compiled step (the augmented matrix it updates), for
  compiled callers;
* :func:`physical_arx` — whether an ARX(2, 2, 1) joint model is physical (stable, the
  static gain of a joint's sign);
* :func:`joint_arx_prior` — the filters' start, the Chapter 3 model of a joint.

All arrays are float64 with a leading batch axis: ``(n_sim, n_ch, ...)``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.errors import OptionError


@njit(cache=True, error_model="numpy")
def rls_update_kernel(
    q: np.ndarray,
    phi: np.ndarray,
    y: np.ndarray,
    lam: np.ndarray,
    p_max: float,
    w: np.ndarray,
    e_out: np.ndarray,
    dead_zone: np.ndarray,
    updates: np.ndarray,
) -> None:
    """One RLS step for every (sim, channel) pair of ``q`` (n_sim, n_ch, n+1, n+1), in place.

    Q -= w w^T / den with w = [P phi; phi^T theta - y], den = lambda_t + phi^T P phi, then
    the P block scaled by 1/lambda_t and the loss by lambda_t (:class:`BatchRLS` for the
    equations).

    lambda_t = lambda while trace(P) <= lambda p_max, else 1 (``p_max`` <= 0: no guard);
    ``lam`` (n_sim,) is lambda per simulation.
    ``w`` (n+1,) is a work buffer; ``e_out`` (n_sim, n_ch) receives the a-priori errors.
    ``dead_zone`` (n_ch,): a channel whose a-priori error is within it is not updated (a
    dead zone, Peterson and Narendra, "Bounded error adaptive control", IEEE Trans.
    Automat. Contr. 27(6), 1982: errors the size of the measurement's noise carry no
    information and, under poor excitation, make the estimate drift); zeros: always.
    ``updates`` (n_sim, n_ch) int64 counts the steps that updated each pair (not the ones
    the dead zone skipped).
    Compiled (numba): the numpy form costs ~10 calls of interpreter overhead per step.

    The state is one augmented matrix per channel,
    ``Q = [[P, theta], [theta^T, -V]]`` of shape (n_par + 1, n_par + 1). One matrix-vector
    product ``Q[:, :n_par] phi = [P phi; theta^T phi]`` yields both the gain direction and the
    prediction, and one symmetric rank-one downdate ``Q -= w w^T / den`` with
    ``w = [P phi; -e]`` updates P, theta (the off-diagonal block gets ``+ P phi e / den``) and
    the loss together; a scaling then applies 1/lambda to P and lambda to the loss.
    ``V(t) = lambda (V(t-1) + e^2 / den)`` is the minimum of :class:`BatchRLS`'s weighted cost
    (prior term included), exposed by :meth:`BatchRLS.loss`. The step is this one compiled
    (numba) kernel, looping over the pairs; it allocates nothing.
    """
    n_sim, n_ch, n1, _ = q.shape
    n = n1 - 1
    for a in range(n_sim):
        lam_a = lam[a]
        inv_lam = 1.0 / lam_a
        for c in range(n_ch):
            qq = q[a, c]
            forget = True
            if p_max > 0.0:
                trace = 0.0
                for i in range(n):
                    trace += qq[i, i]
                forget = trace <= lam_a * p_max
            for i in range(n1):
                acc = 0.0
                for j in range(n):
                    acc += qq[i, j] * phi[a, c, j]
                w[i] = acc
            den = lam_a if forget else 1.0
            for j in range(n):
                den += phi[a, c, j] * w[j]
            w[n] -= y[a, c]
            e_out[a, c] = -w[n]
            if abs(w[n]) < dead_zone[c]:
                continue
            updates[a, c] += 1
            inv_den = 1.0 / den
            # (w_i w_j) / den is the same product both ways round: P stays exactly symmetric.
            for i in range(n1):
                for j in range(n1):
                    qq[i, j] -= w[i] * w[j] * inv_den
            if forget:
                for i in range(n):
                    for j in range(n):
                        qq[i, j] *= inv_lam
                qq[n, n] *= lam_a


POLE_RADIUS = 1.0 + 1e-4
"""The largest pole modulus a physical joint model may have. The plant from torque to error
is a damped double integrator, -1/(M s^2 + B s): poles at z = 1 and exp(-h B / M) < 1, none
outside the unit circle. The margin above 1 lets the double integrator's own pole at 1 sit
on the boundary through rounding; a pole at 1 + 1e-4 doubles an error in 7 s, longer than
the pass's motion, so it is still indistinguishable from an integrator over a pass."""


@njit(cache=True)
def physical_arx(a1: float, a2: float, b1: float, b2: float) -> bool:
    """Whether the ARX(2, 2, 1) joint model [a1, a2, b1, b2] of e = theta_ref - theta is
    physical: both roots of z^2 + a1 z + a2 within :data:`POLE_RADIUS` (the Schur-Cohn
    conditions of the polynomial scaled by r: |a2| <= r^2, r^2 + a1 r + a2 >= 0,
    r^2 - a1 r + a2 >= 0; Astrom and Wittenmark, "Computer-Controlled Systems", 3rd ed.,
    Sec. 3.3, the Jury test) and the static gain (b1 + b2) / (1 + a1 + a2) of the prior's
    sign, negative: a torque that pushes the joint forward lowers the error, so b1 + b2 < 0
    (the denominator is >= 0 when the poles are within the unit circle)."""
    r = POLE_RADIUS
    r2 = r * r
    return (abs(a2) <= r2 and r2 + a1 * r + a2 >= 0.0 and r2 - a1 * r + a2 >= 0.0
            and b1 + b2 < 0.0)


def _check_positive_int(name: str, value: object) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise OptionError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _as_float(name: str, value: object) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise OptionError(f"{name} must be a number, got {value!r}") from exc


def _check_lam(lam: object) -> float:
    value = _as_float("lam", lam)
    if not 0.0 < value <= 1.0:
        raise OptionError(f"lam (forgetting factor) must be in (0, 1], got {value!r}")
    return value


def _check_positive(name: str, value: object) -> float:
    value = _as_float(name, value)
    if not (np.isfinite(value) and value > 0.0):
        raise OptionError(f"{name} must be a positive finite number, got {value!r}")
    return value


class BatchRLS:
    """Exponentially weighted RLS for ``n_sim`` x ``n_ch`` independent linear regressions.

    Each (simulation, channel) pair estimates ``theta`` (n_par,) from ``y = phi^T theta``.
    :meth:`update` runs one step for every pair in place and allocates no arrays.

    RLS (thesis eq. 4.24, written with the gain's lambda cleared)
    --------------------------------------------------------------
    For every simulation s and channel c, with regressor phi(t) (n_par,), target y(t) and
    forgetting factor lambda in (0, 1]::

        e(t)     = y(t) - phi(t)^T theta(t-1)                  a-priori prediction error
        k(t)     = P(t-1) phi(t) / (lambda + phi(t)^T P(t-1) phi(t))
        theta(t) = theta(t-1) + k(t) e(t)
        P(t)     = (P(t-1) - k(t) phi(t)^T P(t-1)) / lambda

    theta(t) minimises sum_i lambda^(t-i) (y(i) - phi(i)^T theta)^2
    + lambda^t (theta - theta0)^T P(0)^-1 (theta - theta0). The covariance update is computed in
    its symmetric form ``(P - (P phi)(P phi)^T / den) / lambda`` (den = lambda + phi^T P phi),
    which keeps P bitwise symmetric: ``(P phi)_i (P phi)_j`` is the same product both ways
    round. The look-alike ``(P - k (P phi)^T) / lambda`` is not: its rounding asymmetry is
    amplified by 1/lambda every step until P overflows.

    Covariance wind-up
    ------------------
    With lambda < 1 and a regressor that stays in one direction (constant torque, a device at
    rest), P grows as lambda^-t in the unexcited directions (0.98^-12000 ~ 1e105): within one
    12 s run at 1 kHz rounding makes P indefinite and then non-finite (tests/test_rls.py
    shows it). The optional guard ``p_max`` (default ``None``: the plain algorithm) forgets
    only while trace(P(t-1)) <= lambda * p_max; otherwise step t uses lambda = 1 (no
    forgetting). Every step is still an
    exact RLS step (forgetting factor lambda or 1), and trace(P) <= max(p_max, trace(P(0)))
    for ever. ``p_max = n_par * p0``, the trace of P(0), is the natural setting: P never grows
    above the initial uncertainty. A guard that never acts changes no bit of the result.

    The thesis's filters are ARX(2, 2, 1) per joint (eq. 4.25-4.28):
    phi(t) = [-y(t-1), -y(t-2), u(t-1), u(t-2)], theta = [a1, a2, b1, b2]
    (:mod:`telehaptic_mj.control.compensators` builds that regressor).

    Attributes (read-only views into the state; they change on every update):
        theta: estimates, shape (n_sim, n_ch, n_par).
        P: covariances, shape (n_sim, n_ch, n_par, n_par), exactly symmetric.
    """

    def __init__(
        self,
        n_sim: int,
        n_ch: int,
        n_par: int,
        lam: float = 0.98,
        p0: float = 1e4,
        theta0: npt.ArrayLike | None = None,
        p_max: float | None = None,
    ) -> None:
        """Start every pair at theta = theta0 (default 0) and P = p0 I.

        Args:
            n_sim: number of simulations (leading batch axis).
            n_ch: channels per simulation (3 joints in the telehaptic loop).
            n_par: parameters per channel (4 for the thesis's ARX(2, 2, 1)).
            lam: forgetting factor lambda in (0, 1]; 1 is ordinary least squares.
            p0: initial covariance scale, P(0) = p0 I (> 0). The thesis uses 1e4.
            theta0: initial estimate, broadcastable to (n_sim, n_ch, n_par).
            p_max: optional wind-up guard on trace(P) (class docstring); None disables it.

        Raises:
            OptionError: a size, ``lam``, ``p0`` or ``p_max`` out of range, or a
                ``theta0`` that does not broadcast.
        """
        self.n_sim = _check_positive_int("n_sim", n_sim)
        self.n_ch = _check_positive_int("n_ch", n_ch)
        self.n_par = n = _check_positive_int("n_par", n_par)
        self.lam = _check_lam(lam)
        self._lam = np.full(n_sim, self.lam)  # the compiled step takes lambda per simulation
        self.p0 = _check_positive("p0", p0)
        self.p_max = None if p_max is None else _check_positive("p_max", p_max)
        batch = (self.n_sim, self.n_ch)

        # State: Q = [[P, theta], [theta^T, -V]] per channel (rls_update_kernel).
        self._q = np.zeros((*batch, n + 1, n + 1))
        self._q_p = self._q[..., :n, :n]
        self.theta = self._q[..., :n, n].view()
        self.P = self._q_p.view()
        self.theta.flags.writeable = False
        self.P.flags.writeable = False
        self._work = np.empty(n + 1)
        self._dead_zone = np.zeros(n_ch)
        self._e = np.empty(batch)
        self.updates = np.zeros(batch, dtype=np.int64)
        """Steps that updated each pair since the last :meth:`reset`, (n_sim, n_ch)."""

        self.reset(theta0)

    def reset(self, theta0: npt.ArrayLike | None = None) -> None:
        """Return every pair to theta = theta0 (default 0), P = p0 I and zero loss."""
        n = self.n_par
        if theta0 is None:
            theta0 = 0.0
        try:
            theta = np.broadcast_to(np.asarray(theta0, dtype=float), (self.n_sim, self.n_ch, n))
        except ValueError as exc:
            raise OptionError(
                f"theta0 must broadcast to (n_sim, n_ch, n_par) = "
                f"{(self.n_sim, self.n_ch, n)}, got shape {np.shape(theta0)}"
            ) from exc
        self._q.fill(0.0)
        self.updates.fill(0)
        self._q_p[...] = self.p0 * np.eye(n)
        self._q[..., :n, n] = theta
        self._q[..., n, :n] = theta

    def update(self, phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One RLS step for every pair, in place; returns the a-priori prediction errors.

        Args:
            phi: regressors, shape (n_sim, n_ch, n_par), float64.
            y: targets, shape (n_sim, n_ch).

        Returns:
            e = y - phi^T theta(t-1), shape (n_sim, n_ch), in the units of y. This is an
            internal buffer, overwritten by the next update: copy it to keep it.
        """
        rls_update_kernel(
            self._q, phi, y, self._lam, -1.0 if self.p_max is None else self.p_max,
            self._work, self._e, self._dead_zone, self.updates,
        )
        return self._e

    @property
    def q(self) -> np.ndarray:
        """The state Q = [[P, theta], [theta^T, -V]], (n_sim, n_ch, n_par + 1, n_par + 1),
        for compiled callers of :func:`rls_update_kernel` (writing it changes the filter)."""
        return self._q

    def predict(self, phi: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """phi^T theta for every pair, shape (n_sim, n_ch); ``out`` avoids the allocation."""
        return np.vecdot(phi, self.theta, out=out)

    def coefficients(self) -> np.ndarray:
        """A copy of theta, shape (n_sim, n_ch, n_par)."""
        return self.theta.copy()

    def loss(self) -> np.ndarray:
        """The minimised cost V(t), shape (n_sim, n_ch), in units of y^2 (a copy).

        V(t) = sum_i lambda^(t-i) (y(i) - phi(i)^T theta(t))^2
        + lambda^t |theta(t) - theta0|^2 / p0, kept by V(t) = lambda_t (V(t-1) + e^2/den):
        how well the current estimate explains the weighted past. Under the ``p_max``
        guard, lambda^(t-i) is the product of the lambda_t actually used.
        """
        return -self._q[..., self.n_par, self.n_par]


def joint_arx_prior(inertia: np.ndarray, timestep: float) -> np.ndarray:
    """ARX(2, 2, 1) coefficients of e = theta_ref - theta for torque d on a joint of
    inertia ``inertia`` [kg m^2], shape (..., 3) -> (..., 3, 4): the double integrator
    -1/(M s^2) as the simulation steps it (semi-implicit Euler: q+ = q + h dq+,
    dq+ = dq + h tau/M), e(t) = 2 e(t-1) - e(t-2) - h^2/M d(t-1), i.e.
    [a1, a2, b1, b2] = [-2, 1, -h^2/M, 0]. (The zero-order hold's b1 = b2 = -h^2/2M has a
    zero at z = -1 that a one-step-ahead correction would cancel and ring on.)
    """
    inertia = np.asarray(inertia, dtype=float)
    out = np.empty(inertia.shape + (4,))
    out[..., 0] = -2.0
    out[..., 1] = 1.0
    out[..., 2] = -(timestep**2) / inertia
    out[..., 3] = 0.0
    return out
