"""The loop built ahead of time for the cases' runs of one simulation."""

from __future__ import annotations

import numpy as np

from telehaptic_mj.backend import aot
from telehaptic_mj.devices import closedform
from telehaptic_mj.engine.drive import drive_steps
from telehaptic_mj.engine.groups import Group
from telehaptic_mj.engine.loop import simulate


def kernels_to_compile() -> list[str]:
    """The kernels a run needs that are not built yet, by name: the loop's step and the
    slave's IK, ahead of time (:mod:`telehaptic_mj.backend.aot`), for these sources; after a fresh
    install or an update both, after :func:`compile_ahead` none. The command line says so
    and builds them before it starts (a minute or more)."""
    return [] if aot.ready() else ["telehaptic_mj.engine.drive.drive_steps",
                                   "telehaptic_mj.devices.closedform._ik_kernel"]


def compile_ahead() -> None:
    """Build the loop's step and the slave's IK ahead of time
    (:func:`telehaptic_mj.backend.aot.build`)
    for the arguments of runs of one simulation: a short run of cases 3, 2, 3ff and 3field
    (the compensators, the field) with numba's kernels gives the examples."""
    from telehaptic_mj.experiments.cases import case_config

    examples: dict[str, list[tuple]] = {"drive": [], "ik": []}
    drive, ik_call = Group.drive, closedform.IKKernel.__call__

    def spy(group: Group, stop: int, log_c0: int) -> tuple[int, int]:
        args = group.args(stop, log_c0)
        if group.alone:
            examples["drive"].append(args)
        return drive_steps(*args)  # numba's, whatever is built

    def spy_ik(kernel: closedform.IKKernel, pos: np.ndarray, out: np.ndarray) -> np.ndarray:
        examples["ik"].append((kernel.l1, kernel.l2, pos, out))
        return ik_call(kernel, pos, out)

    Group.drive, closedform.IKKernel.__call__ = spy, spy_ik
    try:
        for key in ("3", "2", "3ff", "3field"):
            simulate(case_config(key, duration=0.02))
    finally:
        Group.drive, closedform.IKKernel.__call__ = drive, ik_call
    aot.build({"drive": (drive_steps, examples["drive"]),
               "ik": (closedform._ik_kernel, examples["ik"])})
