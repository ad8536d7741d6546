"""One side of the networked link: its own MuJoCo scene with one device, stepped at 1 kHz.

* :class:`MasterSide` — the master PHANToM, the trainer's hand, gravity compensation and
  the link's force (a bilateral coupling's);
* :class:`SlaveSide` — the slave PHANToM, the trainee's hand, the slave's servo
  (:class:`telehaptic_mj.control.coupling.SlaveController`, the project's RLS compensation
  optional) toward the reference the coupling gives;
* :class:`Silence` — what a side does when its peer goes quiet: the link's force ramps to
  zero, and back when packets return.

Each side has its own copy of the virtual environment (the curve's geoms in its scene) and
its own sensing chain (:mod:`telehaptic_mj.control.sensing`); it acts on the latest state
from its peer (:class:`telehaptic_mj.net.couplings.Inbox`) and fills the next packet's
fields (``x``, ``v`` and the coupling's ``out_*``). Every array has a leading axis of
simulations (one ``mujoco.batch`` per side).
"""

from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np

from telehaptic_mj.backend.cbatch import new_warnings, warning_totals, warnings_changed
from telehaptic_mj.backend.jit import njit
from telehaptic_mj.control.sensing import torque_quantum
from telehaptic_mj.devices import closedform
from telehaptic_mj.engine.actors import Actors
from telehaptic_mj.engine.watchdog import Watchdog
from telehaptic_mj.errors import SimulationUnstable
from telehaptic_mj.net.couplings import COUPLINGS, Coupling, Inbox, LinkSettings
from telehaptic_mj.net.predict import SlavePredictor, check_predict
from telehaptic_mj.world.scene import HandMass, build_scene, set_pose


@njit(cache=True)
def _jac_kernel(l1: float, l2: float, theta: np.ndarray, out: np.ndarray) -> None:
    """The tip Jacobian of :func:`telehaptic_mj.devices.closedform.jac_tip` for (n, 3)
    angles into ``out`` (n, 3, 3) [m/rad], compiled (a per-step numpy version costs more
    than MuJoCo's step)."""
    for a in range(theta.shape[0]):
        s1, c1 = np.sin(theta[a, 0]), np.cos(theta[a, 0])
        s2, c2 = np.sin(theta[a, 1]), np.cos(theta[a, 1])
        s3, c3 = np.sin(theta[a, 2]), np.cos(theta[a, 2])
        rho = l1 * c2 + l2 * s3
        out[a, 0, 0], out[a, 0, 1], out[a, 0, 2] = c1 * rho, -l1 * s1 * s2, l2 * s1 * c3
        out[a, 1, 0], out[a, 1, 1], out[a, 1, 2] = 0.0, l1 * c2, l2 * s3
        out[a, 2, 0], out[a, 2, 1], out[a, 2, 2] = -s1 * rho, -l1 * c1 * s2, l2 * c1 * c3


def _saturate_quantise(t: np.ndarray, limit: np.ndarray, quantum: np.ndarray) -> np.ndarray:
    """Torques (n_sim, 3) [N m] clipped to +-``limit`` and rounded to the DAC's ``quantum``
    (0: exact), the rounding never leaving the limits (as the loop's DAC)."""
    t = np.clip(t, -limit, limit)
    q = np.where(quantum > 0.0, quantum, 1.0)
    r = np.floor(t / q + 0.5) * q
    return np.where((quantum > 0.0) & (np.abs(r) <= limit), r, t)


class Silence:
    """Ramps the link's force of one side down when its peer is silent, and back up.

    The peer is silent when, after its first packet, no new one has been accepted for
    ``settings.silence`` seconds; the factor (n_sim,) then falls linearly from 1 to 0 over
    ``settings.ramp`` seconds, and rises the same way once packets come again. Before the
    first packet the link has not started: the slave holds its start point, the master
    feels nothing. ``events`` lists (step, simulation, "up" | "silent" | "resumed")."""

    def __init__(self, settings: LinkSettings, n_sim: int, h: float) -> None:
        self.limit = int(round(settings.silence / h))
        self.rate = h / settings.ramp
        self.factor = np.ones(n_sim)
        self.last_new = np.zeros(n_sim, dtype=np.int64)
        self.seq_seen = np.full(n_sim, -1, dtype=np.int64)
        self.silent = np.zeros(n_sim, dtype=bool)
        self.events: list[tuple[int, int, str]] = []

    def update(self, step: int, seq: np.ndarray) -> np.ndarray:
        new = seq != self.seq_seen
        for a in np.flatnonzero(new & (self.seq_seen < 0)):
            self.events.append((step, int(a), "up"))
        self.seq_seen[:] = seq
        self.last_new[new] = step
        silent = (seq >= 0) & ((step - self.last_new) > self.limit)
        for a in np.flatnonzero(silent != self.silent):
            self.events.append((step, int(a), "silent" if silent[a] else "resumed"))
        self.silent[:] = silent
        self.factor += np.where(silent, -self.rate, self.rate)
        np.clip(self.factor, 0.0, 1.0, out=self.factor)
        return self.factor


class _Side:
    """What both sides share: the one-device scene, its batch, the sensing, the reading."""

    role = ""

    def __init__(self, actors: Actors, settings: LinkSettings) -> None:
        c = actors.config
        self.actors, self.settings = actors, settings
        self.n, self.h = actors.n_sim, actors.h
        hand = HandMass(c.trainer.mass if self.role == "master" else c.trainee.mass)
        scene = build_scene(
            c.curve, contact=c.contact, roles=(self.role,),
            **({"trainer_hand": hand} if self.role == "master" else {"trainee_hand": hand}),
        )
        both = actors.scene
        scene.set_joint_friction(*(
            np.asarray(both.model.dof_frictionloss[d.theta_dof]) if d is not None else None
            for d in both.devices
        ))
        self.scene = scene
        self.dev = scene.master if self.role == "master" else scene.slave
        self.params = self.dev.params
        m = scene.model
        data = mujoco.MjData(m)
        set_pose(m, data, self.dev, closedform.ik(self.params, actors.start))
        mujoco.mj_forward(m, data)
        self.batch = mujoco.batch.Batch(m, self.n, c.nthread, persistent=True)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.qpos[:] = data.qpos
        self.qvel[:] = 0.0
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL.value)
        self.ctrl = self.batch.bind("ctrl")
        self.xfrc = self.batch.bind("xfrc_applied")
        self._warned = warning_totals(self.batch.warning)  # MuJoCo's warnings so far
        self.site_xpos = self.batch.bind("site_xpos")
        self.sensordata = self.batch.bind("sensordata")
        self.theta_q, self.theta_v = self.dev.theta_qpos, self.dev.theta_dof
        self.hand_body = m.body(f"{self.role}/hand").id
        adr = m.sensor(f"{self.role}_contact_force").adr[0]
        self.force_cols = np.arange(adr, adr + 3)
        k = 0 if self.role == "master" else 1
        self.chain = actors.sensor_chains()[k]
        self.limit = self.params.torque_limit_array
        self.quantum = torque_quantum(self.params, actors.profiles[k])
        self.coupling: Coupling = COUPLINGS[settings.coupling](settings, self.n, self.h,
                                                               actors.start)
        self.inbox = Inbox(self.n, actors.start)
        self.silence = Silence(settings, self.n, self.h)
        self.watchdog = Watchdog(c.curve)
        # The state at the start of a step (true, for the people and the metrics).
        self.theta = np.zeros((self.n, 3))
        self.tip = self.site_xpos[:, self.dev.tip_site].copy()
        self.tip_prev = self.tip.copy()
        self.vtip = np.zeros((self.n, 3))
        self.f_env = np.zeros((self.n, 3))
        self.hand_force = np.zeros((self.n, 3))
        self.tau = np.zeros((self.n, 3))
        # What the side's controller sees and sends: sensed tip position and velocity.
        self.x_sensed = np.zeros((self.n, 3))
        self.v_sensed = np.zeros((self.n, 3))
        self.link_force = np.zeros((self.n, 3))
        """The link's force on this side's tip over the step [N] (after the silence ramp)."""
        self.jac = np.zeros((self.n, 3, 3))
        """The tip Jacobian at the sensed angles."""
        self._jac_true = np.zeros((self.n, 3, 3))
        self._lengths = (float(self.params.l1), float(self.params.l2))
        self._fk = np.zeros((self.n, 3))

    def read(self, step: int) -> None:
        """Step 1: the true state at t = step h and the sensor chain's readings."""
        self.theta[:] = self.qpos[:, self.theta_q]
        dtheta = self.qvel[:, self.theta_v]
        self.tip[:] = self.site_xpos[:, self.dev.tip_site]
        self.vtip[:] = (self.tip - self.tip_prev) / self.h
        self.tip_prev[:] = self.tip
        # The contact sensor reports the force on the other geom: hence the minus.
        self.f_env[:] = -self.sensordata[:, self.force_cols]
        l1, l2 = self._lengths
        _jac_kernel(l1, l2, self.theta, self._jac_true)
        tau_env = np.einsum("sji,sj->si", self._jac_true, self.f_env)
        self.chain.read(step, self.theta, dtheta, tau_env)
        th = self.chain.theta
        closedform.fk_kernel(l1, l2, th, self.x_sensed)
        _jac_kernel(l1, l2, th, self.jac)
        self.v_sensed[:] = np.einsum("sij,sj->si", self.jac, self.chain.dtheta)

    def apply_and_step(self, step: int) -> SimulationUnstable | None:
        """Steps 3-4: the motor torques and the hand's force, then the physics."""
        self.ctrl[:, self.dev.actuators] = self.tau
        self.xfrc[:, self.hand_body, 0:3] = self.hand_force
        try:
            self.batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL.value)
        except mujoco.batch.SimulationError as exc:
            return SimulationUnstable(step + 1, f"{self.role} MuJoCo state", str(exc))
        # A MuJoCo warning (a bad qacc ...) is no error to the batch: MuJoCo resets that
        # simulation to the model's pose and it steps on, so the counts are watched.
        if warnings_changed(self.batch.warning, self._warned):
            _, what = new_warnings(self.batch.warning, self._warned)[0]
            return SimulationUnstable(step + 1, f"{self.role} MuJoCo state",
                                      f"is bad: MuJoCo raised {what} and reset it")
        if step % 10 == 0:
            return self.watchdog.check(step + 1, self.qvel,
                                       self.site_xpos[:, [self.dev.tip_site]])
        return None


class MasterSide(_Side):
    """The trainer's side: gravity compensation plus the link's force, J^T F."""

    role = "master"

    def __init__(self, actors: Actors, settings: LinkSettings) -> None:
        super().__init__(actors, settings)
        check_predict(settings)
        if settings.predict == "model":
            self.coupling.predictor = SlavePredictor(actors, settings)

    def compute(self, step: int) -> None:
        """Step 2: the trainer's hand and the master's torques, from the inbox."""
        self.actors.trainer.force(step, self.tip, self.vtip, self.hand_force)
        r = self.silence.update(step, self.inbox.seq)
        f = self.coupling.master_force(self.x_sensed, self.v_sensed, self.inbox) * r[:, None]
        self.link_force[:] = f
        self.coupling.master_sent(f, self.v_sensed)
        th = self.chain.theta
        tau = closedform.gravity(self.params, th) + np.einsum("sji,sj->si", self.jac, f)
        self.tau[:] = _saturate_quantise(tau, self.limit, self.quantum)


class SlaveSide(_Side):
    """The trainee's side: the slave's servo toward the coupling's reference."""

    role = "slave"

    def __init__(self, actors: Actors, settings: LinkSettings) -> None:
        super().__init__(actors, settings)
        self.controller = actors.make_controller()
        self.theta_ref = np.zeros((self.n, 3))
        self.theta_ref_prev = closedform.ik(self.params, np.broadcast_to(actors.start,
                                                                          (self.n, 3)))
        self.dtheta_ref = np.zeros((self.n, 3))
        self.alpha = self.chain.alpha
        self.kp = np.asarray(actors.config.gains.kp, dtype=float)
        self._ik = closedform.IKKernel(self.params, self.n)
        check_predict(settings)
        self.sends_model = settings.predict == "model" and actors.config.compensation == "rls"
        """Whether the packets carry the RLS filters' coefficients, one joint per step in
        the (here unused) wave fields: [a1, a2, b1] in w, b2 in e_wave, joint seq mod 3
        (:mod:`telehaptic_mj.net.predict`)."""

    def _tip_stiffness(self) -> np.ndarray:
        """The servo's stiffness at the tip, J^-T Kp J^-1 (n_sim, 3, 3) [N/m], at the sensed
        pose (Kp alone: the compensator's correction is not a spring)."""
        jinv = np.linalg.inv(self.jac)
        return np.swapaxes(jinv, -1, -2) @ (self.kp[:, None] * jinv)

    def compute(self, step: int) -> None:
        """Step 2: the trainee's hand and the slave's torques, from the inbox."""
        self.actors.trainee.force(step, self.tip, self.vtip, self.f_env, self.hand_force)
        r = self.silence.update(step, self.inbox.seq)
        self.inbox.update_age(step * self.h, self.settings.playout)
        c = self.coupling
        x_ref = c.slave_reference(self.x_sensed, self.inbox, self._tip_stiffness())
        self._ik(x_ref, self.theta_ref)
        # The reference rate as the one-process loop makes it: the backward difference of
        # the reference angles through the sensors' low-pass filter.
        raw = (self.theta_ref - self.theta_ref_prev) / self.h if step > 0 else 0.0
        if not c.reference_rate:
            self.dtheta_ref[:] = 0.0
        elif self.alpha > 0.0:
            self.dtheta_ref += self.alpha * (raw - self.dtheta_ref)
        else:
            self.dtheta_ref[:] = raw
        self.theta_ref_prev[:] = self.theta_ref
        ch = self.chain
        tau = self.controller.command(self.theta_ref, self.dtheta_ref, ch.theta, ch.dtheta,
                                      ch.tau_env)
        grav = closedform.gravity(self.params, ch.theta)
        # The link's force at the tip, F = J^-T (tau - N); a singular pose gives none.
        jt = np.swapaxes(self.jac, -1, -2)
        singular = np.abs(np.linalg.det(jt)) < closedform.SINGULAR_DET
        jt = np.where(singular[:, None, None], np.eye(3), jt)
        f = np.linalg.solve(jt, (tau - grav)[..., None])[..., 0]
        f[singular] = 0.0
        f2 = c.slave_force(f, self.v_sensed, self.inbox) * r[:, None]
        if f2 is f or (np.array_equal(f2, f) and np.all(r == 1.0)):
            self.tau[:] = tau  # the servo's own command, exactly as the one-process loop
        else:
            t = grav + np.einsum("sji,sj->si", self.jac, f2)
            self.tau[:] = _saturate_quantise(t, self.limit, self.quantum)
        self.link_force[:] = f2
        c.slave_sent(f2, self.v_sensed)
        if self.sends_model:
            coef = self.controller.compensator.coefficients()[:, step % 3]
            c.out_w[:] = coef[:, :3]
            c.out_e_wave[:] = coef[:, 3]
