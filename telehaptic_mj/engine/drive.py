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
    ``finish(coupling, theta, tau_c)`` into ``tau``, with fields ``error``, ``tau_servo`` and
    ``tau_c`` (:class:`telehaptic_mj.control.coupling.CouplingState`)."""
    compensator: NamedTuple
    """Its compensator, between the two: ``kernel(comp, error, tau_env, tau_servo)``, which
    writes tau_c into ``comp.tau``, and ``applied(comp, tau_c, tau_servo)``
    (:mod:`telehaptic_mj.control.compensators`)."""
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
    # Every record, array and view the steps use, taken out of ``parts`` once per call: in
    # the loop, each ``parts.x`` or slice would be a new value that numba's runtime counts
    # references to (an atomic increment and decrement of every array the value holds, per
    # step), the same arrays every step.
    readout, ref = parts.readout, parts.reference
    master, slave = parts.master_sensors, parts.slave_sensors
    master_hand, slave_hand = parts.master_hand, parts.slave_hand
    coupling, compensator = parts.coupling, parts.compensator
    render, field, actuation, log_row = parts.render, parts.field, parts.actuation, parts.log
    watch = parts.watch
    every, skip, geometry = watch.every, watch.skip, watch.geometry
    qvel, site_xpos, warnings, warned = batch.qvel, batch.site_xpos, batch.warnings, batch.warned
    qpos, tips, h = batch.qpos, readout.tips, readout.h
    tip, vtip, f_env, tau_env = readout.tip, readout.vtip, readout.f_env, readout.tau_env
    theta_m, theta_s = readout.theta[:, 0:3], readout.theta[:, 3:6]
    dtheta_m, dtheta_s = readout.dtheta[:, 0:3], readout.dtheta[:, 3:6]
    tau_env_m, tau_env_s = tau_env[:, 0:3], tau_env[:, 3:6]
    tip_m, tip_s, vtip_m, vtip_s = tip[:, 0], tip[:, 1], vtip[:, 0], vtip[:, 1]
    f_env_s = f_env[:, 1]
    force_trainer, force_trainee = actuation.force_trainer, actuation.force_trainee
    tau_render = actuation.tau_render
    master_theta, master_dtheta = master.theta, master.dtheta
    slave_theta, slave_dtheta, slave_tau_env = slave.theta, slave.dtheta, slave.tau_env
    theta_ref, rate, tau_cmd = ref.theta_ref, ref.rate, coupling.tau_cmd
    for i in range(i0, i1):
        # 1. Read, and the sensors.
        read_kernel(readout, batch, i)
        run_report(render, f_env, tau_env)
        run(master, i, theta_m, dtheta_m, tau_env_m)
        run(slave, i, theta_s, dtheta_s, tau_env_s)
        # 2. Compute. The people act on the true state (they are physics); the
        # controllers on the sensed one.
        run(master_hand, i, tip_m, vtip_m, force_trainer)
        run(slave_hand, i, tip_s, vtip_s, f_env_s, force_trainee)
        reference_kernel(ref, master_theta, h, i > 0)
        tau_slave = controller_step(coupling, compensator, theta_ref, rate, slave_theta,
                                    slave_dtheta, slave_tau_env)
        run(render, master_theta, master_dtheta, slave_theta, slave_dtheta, tau_cmd, tau_slave,
            tau_render)
        run(field, slave_theta, slave_dtheta, tau_slave)
        # 3. Apply (and the master's gravity compensation); log the state at t and the
        # commands applied over [t, t + h].
        apply_kernel(actuation, batch, master_theta, tau_slave)
        log_kernel(log_row, log[i - log_c0], tau_slave, qpos)
        # 4. Step.
        if mjb_step_call(fn_step, batch_address, ids, nid, 1, stage) != 0:
            return i, 1
        if warnings_changed(warnings, warned):  # a warning resets a simulation
            return i, 3
        if i % every == 0 and watch_kernel(qvel, site_xpos, tips, skip, geometry):
            return i, 2
    return i1 - 1, 0


# Compiled without numba's runtime (NRT): the step allocates nothing, and with the runtime
# numba counts references to every array it takes out of a record or passes to a kernel,
# an atomic increment and decrement each, which cost more time than the kernels'
# arithmetic. Without it no kernel may return an array (a kernel writes into its record
# instead). The kernels the step calls are compiled on their own and keep their counts.
# ``_nrt`` is numba's own option (``numba.core.options``), not a public one;
# tests/test_components.py checks that the compiled step's own body holds a tenth of the
# twin's reference counts at most (a few arguments are still counted at entry). A record
# class from elsewhere (a user's compensator, whose kernel may allocate) runs through
# :data:`_drive_uncached`, with the runtime.
drive_steps = njit(cache=True, nogil=True, _nrt=False)(_drive)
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
