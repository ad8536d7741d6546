"""The compiled step of the 1 kHz loop: :func:`drive_steps` takes a group of simulations
through read -> compute -> apply -> ``mjb_step`` for a range of steps, calling the kernel of
each of its components.

A component (a sensor chain, a hand, the coupling, its compensator, the field, the log ...)
is a record (:mod:`telehaptic_mj.backend.records`): a :class:`typing.NamedTuple` of arrays
and scalars, with its row axes and its kernel named on its class. Records because their
fields are immutable and hold arrays the kernels update in place, they pickle, a group's
rows of one are a cheap record of views, and numba types them field by field: numba
compiles :func:`drive_steps` once per combination of record classes (:class:`Components`)
and caches each compilation, and in each the call of a component's kernel
(:func:`telehaptic_mj.backend.records.run`) is resolved at compile time to the kernel its
class names, a direct call (no mode number, no branch). numba.pycc exports take records as
well, so the ahead-of-time build compiles the combinations the cases use. A new
compensator, hand or coupling is a record class with its kernel: this module does not
change.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np

from telehaptic_mj.backend.cbatch import mjb_step_call, warnings_changed
from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import NESTED, hook, run
from telehaptic_mj.control.coupling import controller_step
from telehaptic_mj.engine.components import (
    Actuation,
    BatchArrays,
    LogRow,
    Readout,
    Reference,
    apply_kernel,
    log_kernel,
    read_kernel,
    reference_kernel,
)
from telehaptic_mj.engine.watchdog import Watch, watch_kernel

STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
"""The stages each step ends with (positions and velocities at the new state: the sensors
the next step reads)."""


class Components(NamedTuple):
    """Every component a run steps, for one group of simulations: the fields' record
    classes choose the kernels :func:`drive_steps` calls."""

    readout: Readout
    master_sensors: NamedTuple
    """The master's sensor chain (:class:`telehaptic_mj.control.sensing.SensorState`)."""
    slave_sensors: NamedTuple
    """The slave's."""
    reference: Reference
    master_hand: NamedTuple
    """The trainer's hand: ``kernel(hand, step, x, v, out)``
    (:class:`telehaptic_mj.world.hands.ImpedanceHandState`)."""
    slave_hand: NamedTuple
    """The trainee's hand or a probe: ``kernel(hand, step, x, v, f_env, out)``
    (:class:`telehaptic_mj.world.trainee.TraineeHandState`,
    :class:`telehaptic_mj.world.hands.ProbeHandState`)."""
    coupling: NamedTuple
    """The slave's coupling: ``servo(coupling, theta_ref, dtheta_ref, theta, dtheta)``, then
    ``finish(coupling, theta, tau_c) -> tau``, with fields ``error``, ``tau_servo`` and
    ``tau_c`` (:class:`telehaptic_mj.control.coupling.CouplingState`)."""
    compensator: NamedTuple
    """Its compensator, between the two: ``kernel(comp, error, tau_env, tau_servo) -> tau_c``
    and ``applied(comp, tau_c, tau_servo)`` (:mod:`telehaptic_mj.control.compensators`)."""
    render: NamedTuple
    """The objects as the devices' servos render them: ``report(render, f_env, tau_env)``
    after the read, ``kernel(render, theta_m, dtheta_m, theta_s, dtheta_s, tau_cmd, tau,
    tau_master)`` after the coupling (:class:`telehaptic_mj.world.proxy.ProxyState`,
    :class:`telehaptic_mj.world.proxy.NoRender`)."""
    field: NamedTuple
    """An effect on the slave's torques: ``kernel(field, theta, dtheta, tau)``
    (:class:`telehaptic_mj.world.field.FieldState`, :class:`telehaptic_mj.world.field.NoField`)."""
    actuation: Actuation
    log: LogRow
    watch: Watch


Components.axes = dict.fromkeys(Components._fields, NESTED)  # each field taken by its own axes

run_report = hook("report")
"""``run_report(render, f_env, tau_env)``: a renderer's report of the force it rendered."""


def _drive(
    i0: int,
    i1: int,
    fn_step: int,
    batch_address: int,
    ids: int,
    nid: int,
    stage: int,
    batch: BatchArrays,
    parts: Components,
    log: np.ndarray,
    log_c0: int,
) -> tuple[int, int]:
    """Steps ``i0`` .. ``i1 - 1`` of :meth:`TelehapticLoop.run`, each read -> compute ->
    apply -> ``mjb_step``, in compiled code; ``log`` (L, n_sim, width) holds the rows of
    steps ``log_c0`` ... Returns (the last step taken, 0) after ``i1 - 1``, or (step, 1)
    when ``mjb_step`` failed at it, (step, 3) when MuJoCo raised a warning in a simulation
    at it (``batch.warned`` (n_sim,) holds each one's count of warnings so far), or
    (step, 2) when the watchdog's pre-check flagged its new state (the caller judges
    them)."""
    readout, ref = parts.readout, parts.reference
    master, slave = parts.master_sensors, parts.slave_sensors
    watch = parts.watch
    tip, vtip, f_env = readout.tip, readout.vtip, readout.f_env
    for i in range(i0, i1):
        # 1. Read, and the sensors.
        read_kernel(readout, batch, i)
        run_report(parts.render, f_env, readout.tau_env)
        run(master, i, readout.theta[:, 0:3], readout.dtheta[:, 0:3], readout.tau_env[:, 0:3])
        run(slave, i, readout.theta[:, 3:6], readout.dtheta[:, 3:6], readout.tau_env[:, 3:6])
        # 2. Compute. The people act on the true state (they are physics); the
        # controllers on the sensed one.
        run(parts.master_hand, i, tip[:, 0], vtip[:, 0], parts.actuation.force_trainer)
        run(parts.slave_hand, i, tip[:, 1], vtip[:, 1], f_env[:, 1],
            parts.actuation.force_trainee)
        reference_kernel(ref, master.theta, readout.h, i > 0)
        tau_slave = controller_step(parts.coupling, parts.compensator, ref.theta_ref, ref.rate,
                                    slave.theta, slave.dtheta, slave.tau_env)
        run(parts.render, master.theta, master.dtheta, slave.theta, slave.dtheta,
            parts.coupling.tau_cmd, tau_slave, parts.actuation.tau_render)
        run(parts.field, slave.theta, slave.dtheta, tau_slave)
        # 3. Apply (and the master's gravity compensation); log the state at t and the
        # commands applied over [t, t + h].
        apply_kernel(parts.actuation, batch, master.theta, tau_slave)
        log_kernel(parts.log, log[i - log_c0], tau_slave, batch.qpos)
        # 4. Step.
        if mjb_step_call(fn_step, batch_address, ids, nid, 1, stage) != 0:
            return i, 1
        if warnings_changed(batch.warnings, batch.warned):  # a warning resets a simulation
            return i, 3
        if i % watch.every == 0 and watch_kernel(batch.qvel, batch.site_xpos, readout.tips,
                                                 watch.skip, watch.geometry):
            return i, 2
    return i1 - 1, 0


drive_steps = njit(cache=True, nogil=True)(_drive)
"""The compiled drive, which numba caches per combination of record classes."""
_drive_uncached = njit(nogil=True)(_drive)


def drive_for(parts: Components) -> Callable[..., tuple[int, int]]:
    """The compiled drive for ``parts``: :data:`drive_steps` when every record's class is
    the package's, else a twin of it that numba does not cache: numba's cache index of a
    function holds the types of every compilation, a record class defined elsewhere (a
    user's compensator in a script) among them, and a process that cannot import that
    class could not read the index at all."""
    if all(type(x).__module__.startswith("telehaptic_mj.") for x in parts):
        return drive_steps
    return _drive_uncached
