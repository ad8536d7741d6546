"""The actors of a run, built from its :class:`telehaptic_mj.engine.config.RunConfig`.

* :func:`build_actors` — the scene, the trainer's and the trainee's hands, the sensing
  profiles, the start point;
* :class:`Actors` — those, and the parts each run makes afresh: the slave's controller
  with its compensator (:meth:`Actors.make_controller`), the two devices' sensor chains
  (:meth:`Actors.sensor_chains`), the initial state (:meth:`Actors.initial_qpos`).

The loop (:mod:`telehaptic_mj.engine.loop`), the closed-form replay
(:mod:`telehaptic_mj.studies.plants`), the probe and the benchmark all build their runs here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import mujoco
import numpy as np

from telehaptic_mj.control.budget import tip_capped_extra
from telehaptic_mj.control.compensators import COMPENSATORS, RLSCompensation
from telehaptic_mj.control.coupling import COUPLINGS, SlaveController
from telehaptic_mj.control.rls import joint_arx_prior
from telehaptic_mj.control.sensing import (
    SensorChain,
    SensorProfile,
    encoder_quantum,
    joint_friction,
    levers,
    torque_quantum,
)
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.engine.config import ROW_FIELDS, RunConfig, shared_part
from telehaptic_mj.errors import OptionError
from telehaptic_mj.world.hands import TrainerHand
from telehaptic_mj.world.scene import HandMass, Scene, build_scene, set_pose
from telehaptic_mj.world.trainee import TRAINEE_HANDS, TraineeDraw


class MasterHand(Protocol):
    """A hand on the master's tip (:class:`telehaptic_mj.world.hands.TrainerHand`)."""

    def record(self, step: int) -> tuple[NamedTuple, int]:
        """The hand's record for the part of its plan that holds ``step`` (its class's
        ``kernel(hand, step, x_tip, v_tip, out)`` is :meth:`force`'s law), and the step
        after that part."""
        ...

    def force(self, step: int, x_tip: np.ndarray, v_tip: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Force on the master tip [N], (n_sim, 3), from its position [m] and velocity
        [m/s] (n_sim, 3), written to ``out``."""
        ...


class SlaveHand(Protocol):
    """A hand on the slave's tip (:class:`telehaptic_mj.world.trainee.TraineeHand`, a probe)."""

    def record(self, step: int) -> tuple[NamedTuple, int]:
        """The hand's record for the part of its plan that holds ``step`` (its class's
        ``kernel(hand, step, x_tip, v_tip, f_env, out)`` is :meth:`force`'s law), and the
        step after that part."""
        ...

    def force(
        self, step: int, x_tip: np.ndarray, v_tip: np.ndarray, f_env: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        """Force on the slave tip [N], (n_sim, 3), from its position [m], velocity [m/s]
        and the environment's force on it [N] (n_sim, 3), written to ``out``."""
        ...


@dataclass
class Actors:
    """Everything a run steps, for ``n_sim`` simulations of one scene: one per seed of
    ``config``, or one per configuration of ``rows``."""

    config: RunConfig
    scene: Scene
    profiles: tuple[SensorProfile, SensorProfile]
    """The master's and the slave's sensing (:mod:`telehaptic_mj.control.sensing`)."""
    h: float
    """The time step [s]."""
    n_steps: int
    n_sim: int
    start: np.ndarray
    """The tips' start point (3,) [m] on the path."""
    trainer: MasterHand
    trainee: SlaveHand
    rows: tuple[RunConfig, ...] = ()
    """The configuration of each simulation (one seed each): they differ from ``config``
    only in :data:`telehaptic_mj.engine.config.ROW_FIELDS`. Empty: ``config`` once per seed."""

    def __post_init__(self) -> None:
        if not self.rows:
            self.rows = tuple(dataclasses.replace(self.config, seeds=(s,))
                              for s in self.config.seeds)

    def rls_prior(self) -> np.ndarray | None:
        """The RLS filters' start, (n_sim, 3, 4), or None (``RLSSettings.prior`` off): the
        Chapter 3 model of each slave joint at the start pose with the nominal hand mass
        the filters assume at the tip (M + m J^T J, diagonal), as ARX(2, 2, 1)."""
        rls = self.config.rls
        if not rls.prior:
            return None
        p = self.scene.slave.params
        th0 = closedform.ik(p, self.start)
        jac = closedform.jac_tip(p, th0)
        m_total = closedform.mass_matrix(p, th0) + rls.prior_hand_mass * jac.T @ jac
        prior = joint_arx_prior(np.diag(m_total), self.h)
        return np.broadcast_to(prior, (self.n_sim, 3, 4))

    def path_jacobians(self, n: int = 200) -> np.ndarray:
        """The slave's tip Jacobians (n, 3, 3) [m/rad] at ``n`` poses equally spaced along
        the run's path (its ride line), where the stiffness budget must hold."""
        path = self.config.curve if self.config.curve is not None else self.config.path_curve
        pts = path.ride_point_at(np.linspace(0.0, path.length, n), TIP_RADIUS)
        p = self.scene.slave.params
        return closedform.jac_tip(p, closedform.ik(p, pts))

    def make_controller(self) -> SlaveController:
        """A fresh slave controller and compensator (filters at their prior, empty
        histories)."""
        c = self.config
        slave = self.scene.slave.params
        comp_cls = COMPENSATORS[c.compensation]
        if comp_cls is RLSCompensation:
            lever2 = levers(slave) ** 2
            k_avail = np.array([r.rls.budget * slave.max_stiffness * lever2
                                - np.asarray(r.gains.kp) for r in self.rows])
            if c.rls.tip_budget:
                jac = self.path_jacobians()
                k_avail = np.array([
                    tip_capped_extra(jac, r.gains.kp, k, r.rls.budget * slave.max_stiffness)
                    for r, k in zip(self.rows, k_avail, strict=True)])
            comp = RLSCompensation(
                self.n_sim, c.rls, self.rls_prior(), k_avail=k_avail,
                dead_zone=c.rls.dead_zone * encoder_quantum(slave, self.profiles[1]),
                rho=np.array([r.rls.rho for r in self.rows]),
                lam=np.array([r.rls.lam for r in self.rows]),
            )
        else:
            comp = comp_cls(self.n_sim)
        return COUPLINGS[c.coupling](slave, [r.gains for r in self.rows], comp, self.n_sim,
                                     torque_quantum(slave, self.profiles[1]))

    def sensor_chains(
        self, theta_master: np.ndarray | None = None, theta_slave: np.ndarray | None = None
    ) -> tuple[SensorChain, SensorChain]:
        """Fresh sensor chains of the master and the slave, writing their sensed angles to
        ``theta_master``, ``theta_slave`` (n_sim, 3) (views into the loop's log row). Both
        draw their noise from one generator per seed, in that order."""
        rngs = [np.random.default_rng([r.seeds[0], 1]) for r in self.rows]
        mp, sp = self.scene.master.params, self.scene.slave.params
        n, h, steps = self.n_sim, self.h, self.n_steps
        return (SensorChain(mp, self.profiles[0], n, h, rngs, steps, theta_master),
                SensorChain(sp, self.profiles[1], n, h, rngs, steps, theta_slave))

    def initial_qpos(self) -> np.ndarray:
        """The state a run starts from: both tips at the start point, at rest, (nq,)."""
        m, sc = self.scene.model, self.scene
        data = mujoco.MjData(m)
        for dev in (sc.master, sc.slave):
            set_pose(m, data, dev, closedform.ik(dev.params, self.start))
        mujoco.mj_forward(m, data)
        return data.qpos.copy()


def _across(curve: object, tan: np.ndarray) -> np.ndarray:
    """Unit vectors across the path of tangents ``tan`` (k, 3) (perpendicular to the
    tangent, in the plane the tip is free to move in): for a raised line, within its
    plane; for a tube, any normal."""
    normal = np.asarray(getattr(curve, "touch_normal", (0.0, 0.0, 1.0)), dtype=float)
    across = np.cross(normal, tan)
    norm = np.linalg.norm(across, axis=1, keepdims=True)
    return across / np.maximum(norm, 1e-12)


def build_actors(
    config: RunConfig, scene: Scene | None = None, rows: Sequence[RunConfig] | None = None
) -> Actors:
    """The actors of ``config``. ``scene`` reuses a compiled scene instead of building one;
    it must have been built for the same curve, contact and hand masses. ``rows``: one
    configuration per simulation, each with one seed, differing from ``config`` only in
    :data:`telehaptic_mj.engine.config.ROW_FIELDS` (None: ``config`` once per seed); each row
    steps as it would alone."""
    c = config
    if rows is None:
        rows = tuple(dataclasses.replace(c, seeds=(s,)) for s in c.seeds)
    rows = tuple(rows)
    shared = shared_part(c)
    for k, r in enumerate(rows):
        if len(r.seeds) != 1 or shared_part(r) != shared:
            raise OptionError(
                f"batch row {k}: a row has one seed and differs from the batch only in "
                f"{', '.join(ROW_FIELDS)}"
            )
    if (scene is not None and c.render == "contact" and scene.curve is not None
            and not scene.curve_geoms.size):
        raise OptionError("render contact needs a scene with the curve's objects as geoms; "
                          "this one was built for render servo")
    scene = scene or build_scene(
        c.curve,
        contact=c.contact,
        trainer_hand=HandMass(c.trainer.mass),
        trainee_hand=HandMass(c.trainee.mass),
        objects=c.render == "contact",
        felt=c.felt_objects(),
    )
    profiles = (c.sensing.for_device(scene.master.params),
                c.sensing.for_device(scene.slave.params))
    scene.set_joint_friction(
        *(joint_friction(d.params, pr) for d, pr in zip(scene.devices, profiles, strict=True))
    )
    h = float(scene.model.opt.timestep)
    n_steps = int(round(c.duration / h))
    if n_steps < 3:
        raise OptionError(
            f"duration {c.duration:g} s is under 3 steps of {1e3 * h:g} ms: the filters "
            "need two steps of history"
        )
    path_curve = c.curve if c.curve is not None else c.path_curve
    if path_curve is None:
        raise OptionError("free space needs a path_curve for the trainer to trace")
    ride = path_curve.ride_offset(TIP_RADIUS)
    press = c.press_depth if (c.curve is not None and ride > 0) else 0.0
    trainer = TrainerHand.along_curve(
        path_curve, c.plan(), n_steps, h, TIP_RADIUS, press, c.trainer
    )
    # The directions of the trainee's pushes: across the path where the intent is (the
    # path's tangent, so the same on the way back; a push's sign is drawn anyway). The
    # hands make their plans a chunk at a time as the loop reaches them, the trainee's
    # from the trainer's chunk of the same steps, so memory does not grow with the run.

    def across(c0: int, c1: int) -> np.ndarray:
        return _across(path_curve, trainer.tangent_between(c0, c1))

    # Each simulation draws its trainee from its own seed, so a row's numbers do not
    # depend on which other rows share the batch. Free space holds nothing to explore:
    # the trainee goes along passively (the wander and pushes are exploration of a felt
    # curve).
    draws = [TraineeDraw(np.random.default_rng(r.seeds[0]), n_steps, 1, h, r.behaviour, across)
             for r in rows]
    trainee = TRAINEE_HANDS[c.trainee_hand].streamed(
        draws, [r.trainee for r in rows], c.behaviour, h, passive=c.curve is None)
    return Actors(
        config=c, scene=scene, profiles=profiles, h=h, n_steps=n_steps, n_sim=len(rows),
        start=path_curve.start_point(TIP_RADIUS), trainer=trainer, trainee=trainee, rows=rows,
    )
