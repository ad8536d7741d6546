"""Model-mediated feedback across the delay: the master predicts the slave (a Smith predictor).

* :class:`SlavePredictor` — on the master's side, a model of the slave's servo loop, driven
  by the master's own sensed tip as the slave will get it, so the master feels the force
  of the slave it predicts instead of the one the slave had a round trip ago;
* :data:`PREDICTS`, :data:`PREDICTABLE` — the options and the couplings they apply to.

The model is the slave's RLS model (:class:`telehaptic_mj.control.compensators.
RLSCompensation`): per joint the ARX(2, 2, 1) model

    e(t) = -a1 e(t-1) - a2 e(t-2) + b1 d(t-1) + b2 d(t-2),  e = theta_ref - theta,

of the joint's response to its torque d, read as the joint's own dynamics,

    theta(t+1) = -a1 theta(t) - a2 theta(t-1) - b1 d(t) - b2 d(t-1),

closed by the slave's PD servo on the slave's inverse kinematics of the master's tip,
d = Kp (theta_ref - theta) + Kd (dtheta_ref - dtheta) (gravity taken as compensated,
the RLS correction itself left out), and the link's force on the slave's tip
F^ = J(theta)^-T d. The coefficients start at the filters' prior (the Chapter 3 model of
each joint with the nominal hand at the tip, what both sides know from the shared
configuration); with the slave's RLS on, the slave sends its filters' current
coefficients back, one joint per packet in the state packet's wave fields (unused by the
couplings this applies to), and the model takes them as they come if its servo loop stays
stable with them (:func:`loop_radius` < 1; otherwise it keeps the joint's last ones); a
model that runs off all the same goes back on its reference with the prior.

The feedback is the Smith predictor's (Smith 1957; in teleoperation the local model of the
remote side is the model-mediated idea, Mitra & Niemeyer 2008, surveyed by Passenberg,
Peer & Buss 2010):

    F_fb(i) = F^(i) + [F_s(k) - F^(k - P)],

F^(i) the model's force at master step i (the slave's force at i + P, P the forward playout
delay, once it has the master's tip of step i), F_s(k) the slave's force in its newest
packet (sent at its step k) and F^(k - P) what the model said of that same slave step.
With a perfect model and no trainee the bracket is zero and the master feels the slave
without the delay; the trainee's push and the model's errors come through the bracket,
a one-way delay late.

Passivity: the prediction changes only what the master is told to feel. The energy
observers still book the real port flows (the force each device really gets against its
sensed velocity) and the passivity controllers still limit each port's output to the
energy the other port reported, so ``tdpa`` and ``tdpa-ref`` keep their guarantee; the
predicted force can do work on the master that the slave's port did not put in, and the
master's controller then takes it out (it acts more, not less).
"""

from __future__ import annotations

import numpy as np

from telehaptic_mj.devices import closedform
from telehaptic_mj.engine.actors import Actors
from telehaptic_mj.errors import OptionError
from telehaptic_mj.net.couplings import Inbox, LinkSettings

MAX_MODEL_ERROR = 0.2
"""[rad] A model joint this far from its reference has run off (the slave's own tracking
error is a few mrad); the model is put back on the reference."""
PREDICTS = ("none", "model")
"""``LinkSettings.predict``: no prediction, or :class:`SlavePredictor`."""
PREDICTABLE = ("position-force", "tdpa", "tdpa-ref")
"""The couplings whose master feels the slave's force, the ones a predicted slave changes
(``position``'s master feels nothing; a wave's passivity rests on the wave the slave
returns, which a prediction would replace)."""


def check_predict(settings: LinkSettings) -> None:
    """Refuse a prediction that a coupling cannot use (one line, OptionError)."""
    if settings.predict not in PREDICTS:
        raise OptionError(f"unknown prediction {settings.predict!r}; choose one of "
                          f"{', '.join(PREDICTS)}")
    if settings.predict != "none" and settings.coupling not in PREDICTABLE:
        raise OptionError(f"prediction {settings.predict!r} applies to the couplings whose "
                          f"master feels the slave's force ({', '.join(PREDICTABLE)}), not "
                          f"{settings.coupling!r}")


class SlavePredictor:
    """The master's model of the slave's servo loop over a batch, (n_sim, 3) arrays.

    :meth:`feedback` is called once per master step with the master's sensed tip and the
    inbox of the slave's packets; it returns F_fb [N] (module docstring)."""

    def __init__(self, actors: Actors, settings: LinkSettings) -> None:
        prior = actors.rls_prior()
        if prior is None:
            raise OptionError("prediction 'model' needs the RLS filters' prior model "
                              "(RLSSettings.prior)")
        self.coef = np.array(prior, dtype=float)
        """[a1, a2, b1, b2] per simulation and joint, (n_sim, 3, 4)."""
        self.receives = actors.config.compensation == "rls"
        """Whether the slave sends its filters' coefficients (its RLS is on)."""
        p = actors.scene.slave.params
        self.n, self.h = actors.n_sim, actors.h
        self.lead = int(round(settings.playout / self.h))
        """P [steps]: the slave acts on the master's tip this much later."""
        self.kp = np.array([r.gains.kp for r in actors.rows], dtype=float)
        self.kd = np.array([r.gains.kd for r in actors.rows], dtype=float)
        self.limit = p.torque_limit_array
        self._ik = closedform.IKKernel(p, self.n)
        self._lengths = (float(p.l1), float(p.l2))
        self._jac = np.zeros((self.n, 3, 3))
        self._scratch = np.zeros((3, 3))
        th0 = np.broadcast_to(closedform.ik(p, actors.start), (self.n, 3))
        self.theta = th0.copy()
        self.theta_prev = th0.copy()
        self.theta_ref = np.zeros((self.n, 3))
        self.theta_ref_prev = th0.copy()
        self.d_prev = np.zeros((self.n, 3))
        fc = actors.profiles[1].velocity_cutoff
        self.alpha = 1.0 - np.exp(-2.0 * np.pi * fc * self.h) if fc > 0 else 1.0
        """The slave's velocity filter (its sensing chain's): the servo damps on filtered
        rates, its own and the reference's, and so does the model."""
        self.dref = np.zeros((self.n, 3))
        self.dtheta = np.zeros((self.n, 3))
        self.force_hist = np.zeros((actors.n_steps, self.n, 3))
        """F^ per master step [N]."""
        self.x = np.zeros((self.n, 3))
        """The model's slave tip [m] at the latest step."""
        self.correction = np.zeros((self.n, 3))
        """The bracket F_s(k) - F^(k - P) of the latest step [N]."""
        self.step = 0
        self.prior = self.coef.copy()
        self.accepted = np.zeros(self.n, dtype=np.int64)
        """Coefficient sets from the slave the model took (one joint each), per simulation."""
        self.rejected = np.zeros(self.n, dtype=np.int64)
        """Those it refused: with them the model's servo loop would be unstable."""
        self.resets = np.zeros(self.n, dtype=np.int64)
        """Times the model ran off (a joint more than :data:`MAX_MODEL_ERROR` from its
        reference, or not finite) and was put back on its reference with the prior."""
        self._seq_seen = np.full(self.n, -1, dtype=np.int64)
        self._rows = np.arange(self.n)

    def _take_coefficients(self, inbox: Inbox) -> None:
        new = (inbox.seq >= 0) & (inbox.seq != self._seq_seen)
        self._seq_seen[:] = inbox.seq
        if not (self.receives and new.any()):
            return
        rows = self._rows[new]
        joint = inbox.seq[new] % 3
        coef = np.concatenate([inbox.w[new], inbox.e_wave[new, None]], axis=1)
        changed = np.any(coef != self.coef[rows, joint], axis=1)
        if not changed.any():
            return
        rows, joint, coef = rows[changed], joint[changed], coef[changed]
        ok = loop_radius(coef, self.kp[rows, joint], self.kd[rows, joint], self.alpha,
                         self.h) < 1.0
        self.coef[rows[ok], joint[ok]] = coef[ok]
        np.add.at(self.accepted, rows[ok], 1)
        np.add.at(self.rejected, rows[~ok], 1)

    def feedback(self, x_m: np.ndarray, inbox: Inbox) -> np.ndarray:
        """F_fb (n_sim, 3) [N] at this master step, from the master's sensed tip ``x_m``
        (n_sim, 3) [m] and the slave's newest state; advances the model one step."""
        i, h = self.step, self.h
        self.step += 1
        self._take_coefficients(inbox)
        self._ik(x_m, self.theta_ref)
        if i > 0:
            self.dref += self.alpha * ((self.theta_ref - self.theta_ref_prev) / h - self.dref)
        self.theta_ref_prev[:] = self.theta_ref
        self.dtheta += self.alpha * ((self.theta - self.theta_prev) / h - self.dtheta)
        d = self.kp * (self.theta_ref - self.theta) + self.kd * (self.dref - self.dtheta)
        np.clip(d, -self.limit, self.limit, out=d)  # the slave's motors saturate too
        # F^ = J^-T d at the model's angles; a singular pose gives none.
        closedform.jac_tip_kernel(*self._lengths, self.theta, self._jac)
        f_hat = self.force_hist[i]
        closedform.tip_force_kernel(self._jac, d, 0.0, self._scratch, f_hat)
        closedform.fk_kernel(*self._lengths, self.theta, self.x)
        a1, a2, b1, b2 = (self.coef[..., c] for c in range(4))
        new = -a1 * self.theta - a2 * self.theta_prev - b1 * d - b2 * self.d_prev
        self.theta_prev[:] = self.theta
        self.theta[:] = new
        self.d_prev[:] = d
        # Coefficients that each pass loop_radius can still, switching every few steps,
        # drive the model away; a model that far from its reference predicts nothing.
        with np.errstate(invalid="ignore"):
            lost = ~(np.abs(self.theta - self.theta_ref).max(axis=1) <= MAX_MODEL_ERROR)
        if lost.any():
            for arr in (self.theta, self.theta_prev):
                arr[lost] = self.theta_ref[lost]
            self.dtheta[lost] = 0.0
            self.d_prev[lost] = 0.0
            self.coef[lost] = self.prior[lost]
            self.resets[lost] += 1
        # The slave's step k acted on the master's tip of step k - P; before the first
        # packet the slave held its start with no link force.
        k = inbox.seq
        j = np.clip(k - self.lead, 0, max(i, 0))
        past = self.force_hist[j, self._rows]
        self.correction[:] = np.where(((k >= 0) & (k - self.lead >= 0))[:, None],
                                      inbox.f - past, 0.0)
        return f_hat + self.correction


def loop_radius(coef: np.ndarray, kp: np.ndarray, kd: np.ndarray, alpha: float, h: float
                ) -> np.ndarray:
    """The spectral radius (m,) of the model's servo loop of one joint, linearised about
    rest without saturation, for ARX coefficients ``coef`` (m, 4) = [a1, a2, b1, b2] and
    gains ``kp``, ``kd`` (m,) [N m/rad, N m s/rad]: the state [theta(t), theta(t-1),
    v(t-1), d(t-1)] steps by

        v(t) = (1 - alpha) v(t-1) + alpha (theta(t) - theta(t-1)) / h,
        d(t) = -kp theta(t) - kd v(t),
        theta(t+1) = -a1 theta(t) - a2 theta(t-1) - b1 d(t) - b2 d(t-1);

    below one, the model follows a reference; at or above, it runs away (the RLS's
    equation-error estimate need not describe a joint a simulation can step)."""
    a1, a2, b1, b2 = (coef[:, c] for c in range(4))
    m = coef.shape[0]
    # v(t) and d(t) as rows over the state x = [theta, theta_prev, v_prev, d_prev].
    v = np.stack([np.full(m, alpha / h), np.full(m, -alpha / h), np.full(m, 1.0 - alpha),
                  np.zeros(m)], axis=1)
    d = -kp[:, None] * np.eye(4)[0] - kd[:, None] * v
    theta = (-a1[:, None] * np.eye(4)[0] - a2[:, None] * np.eye(4)[1] - b1[:, None] * d
             - b2[:, None] * np.eye(4)[3])
    a = np.zeros((m, 4, 4))
    a[:, 0], a[:, 1, 0], a[:, 2], a[:, 3] = theta, 1.0, v, d
    return np.abs(np.linalg.eigvals(a)).max(axis=1)
