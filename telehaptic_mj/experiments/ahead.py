"""The loop built ahead of time for the cases' runs of one simulation."""

from __future__ import annotations

import dataclasses

import numpy as np

from telehaptic_mj.backend import aot
from telehaptic_mj.devices import closedform
from telehaptic_mj.engine.drive import drive_steps
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.world.trainee import wander_kernel

KERNELS = (drive_steps, closedform._ik_kernel, wander_kernel)
"""What the build holds: the loop's step, and the kernels the loop calls from Python before
its first step: the slave's IK and the trainee's wander (a chunk at a time)."""


def kernels_to_compile() -> list[str]:
    """The kernels a run needs that are not built yet, by name: the loop's step and the
    slave's IK, ahead of time (:mod:`telehaptic_mj.backend.aot`), for the sources they
    compile; after a fresh install or an edit of those sources, after :func:`compile_ahead`
    none. The command line says so and builds them before it starts (a minute or more)."""
    return [f"{k.__module__}.{k.__name__}" for k in KERNELS if not aot.ready(k)]


def ik_examples(n_sim: int = 1) -> list[tuple]:
    """:func:`telehaptic_mj.devices.closedform._ik_kernel`'s argument types as the loop
    and :class:`telehaptic_mj.devices.closedform.IKKernel`'s callers pass them: lengths
    [m], tip positions (n_sim, 3) [m] contiguous or a view of the (n_sim, 2, 3) tips, and
    the angles' output (n_sim, 3) [rad]."""
    tips = np.zeros((n_sim, 2, 3))
    out = np.zeros((n_sim, 3))
    return [(0.1, 0.1, tips[:, 0], out), (0.1, 0.1, np.zeros((n_sim, 3)), out)]


def wander_examples() -> list[tuple]:
    """:func:`telehaptic_mj.world.trainee.wander_kernel`'s argument types: the recursion's
    coefficient, its state (n_sim, 3) [m] and a chunk of innovations (n, n_sim, 3) [m]."""
    return [(0.99, np.zeros((1, 3)), np.zeros((4, 1, 3)))]


def compile_ahead() -> None:
    """Build the loop's step, the slave's IK and the trainee's wander ahead of time
    (:func:`telehaptic_mj.backend.aot.build`) for the arguments of runs of one simulation
    and of batches stepped on one thread: short runs of cases 3, 2, 1, 4, 3ff, 3field and
    3id (the compensators, free space, the tube, the field, the identified feedforward), of
    cases 3, 2 and 4 with their objects rendered by the servos, of case 3 with a felt curve
    (a lesson) and of every case with two seeds on one thread, with numba's kernels, give
    the step's (``simulate``'s ``drive_examples``), :func:`ik_examples` of one and two
    simulations the IK's, :func:`wander_examples` the wander's."""
    from telehaptic_mj.experiments.cases import CASES, case_config

    drive: list[tuple] = []
    for key in ("3", "2", "1", "4", "3ff", "3field", "3id"):
        simulate(case_config(key, duration=0.02), drive_examples=drive)
    # The objects rendered by the servos (--render servo): their proxies' records, with
    # case 2 as the chatter reference a servo run compares itself with.
    for key in ("3", "2", "4"):
        simulate(case_config(key, duration=0.02, render="servo"), drive_examples=drive)
    # Batches on one thread (several seeds, a sweep's points): rows of MuJoCo's batch are
    # strided views, not contiguous as a single row's are, so another type for numba.
    for key in CASES:
        simulate(case_config(key, duration=0.02, seeds=(0, 1), nthread=1),
                 drive_examples=drive)
    # A lesson (a curve and felt ones beside it) watches all their objects at once.
    spheres = case_config("3").curve
    felt = dataclasses.replace(spheres, control_points=spheres.control_points - [0, 0, 0.02])
    simulate(case_config("3", duration=0.02, felt=(felt,)), drive_examples=drive)
    aot.build({drive_steps: drive, closedform._ik_kernel: ik_examples() + ik_examples(2),
               wander_kernel: wander_examples()})
