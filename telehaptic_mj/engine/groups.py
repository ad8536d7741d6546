"""A run's simulations in groups of rows, one MuJoCo batch and one thread each."""

from __future__ import annotations

import os
from collections.abc import Callable

import mujoco
import mujoco.batch
import numpy as np

from telehaptic_mj.backend import aot
from telehaptic_mj.backend.cbatch import (
    MJB_STEP,
    CBatch,
    new_warnings,
    warning_totals,
)
from telehaptic_mj.control.sensing import SensorChain
from telehaptic_mj.engine.drive import STAGE_VEL, drive_steps
from telehaptic_mj.engine.watchdog import WATCH_EVERY, Watchdog
from telehaptic_mj.errors import SimulationUnstable

# Where each component's arrays have their axis of simulations (take_rows): None shared by
# every row, 0 or 1 the axis, COPY a scratch or counter each group needs its own copy of.
COPY = "copy"
_CHAIN_AXES = (1, None, None, 0, 0, 0, 0, 0, 0)
_REF_AXES = (None, None, None, None, 0, 0, 0, None, 0)
_IO_AXES = (None,) * 10 + (0,) * 7
_TRAINEE_AXES = (None, 0, 0, 1, 1, None, None, None, None, 0, None, None, None)
_CTL_AXES = ((0, 0, 0, 0, None, None, None, None, 0, 0, 0),
             (None, 0, 0, COPY, 0, 0, 0, 0, None, 0, 0, 0, 0, None, None, None, None, None,
              COPY))
_FIELD_AXES = (None, None, None, 0, 0, None, None, None, 0, 0, 0, 0, None, None, 0, None,
               None, None, 0, None, None)
_APPLY_AXES = (None, None, None, None, 0, 0, None, None, None, None, None, None, 0, 0, 0, 0,
               0, None)


def take_rows(args: tuple, axes: tuple, rows: slice) -> tuple:
    """The rows ``rows`` of a component's arguments (views, so the kernels write through
    to the whole run's arrays), by ``axes`` (the ``_*_AXES`` tables)."""
    out = []
    for x, ax in zip(args, axes, strict=True):
        if isinstance(ax, tuple):
            out.append(take_rows(x, ax, rows))
        elif ax is None:
            out.append(x)
        elif ax == COPY:
            out.append(x.copy())
        elif ax == 0:
            out.append(x[rows])
        else:
            out.append(x[:, rows])
    return tuple(out)


def row_groups(n: int, nthread: int) -> list[slice]:
    """``n`` simulations in contiguous groups, one per thread (``nthread``; 0: one per CPU),
    as equal as can be."""
    threads = nthread if nthread > 0 else (os.cpu_count() or 1)
    k = max(1, min(threads, n))
    edges = [n * j // k for j in range(k + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


class Group:
    """A contiguous group of a run's simulations: a batch of its own (``mjb_step`` on one
    thread) and its rows of every component's arrays, stepped by :func:`drive_steps` on a thread
    of its own. numba releases the interpreter's lock in :func:`drive_steps` and each row's
    numbers depend on that row alone, so groups step side by side with no step-by-step
    synchronisation, and a row's results are those of a batch of one."""

    def __init__(self, model: mujoco.MjModel, rows: slice, qpos0: np.ndarray) -> None:
        """``qpos0`` (nq,) or (rows, nq): where the simulations start, at rest."""
        self.rows = rows
        self.n = rows.stop - rows.start
        self.batch = CBatch(model, self.n, 1)
        b = self.batch
        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.qpos[:] = qpos0
        self.qvel[:] = 0.0
        b.forward(STAGE_VEL)
        self.ctrl, self.xfrc = b.bind("ctrl"), b.bind("xfrc_applied")
        self.site_xpos, self.sensordata = b.bind("site_xpos"), b.bind("sensordata")
        self.warned = warning_totals(b.warnings)  # MuJoCo's warnings so far, (n,)
        self.live: np.ndarray | None = None  # its simulations still stepped; None: all
        self.cursor = 0
        self.done = False
        self.alone = True  # the run's only group
        self.step_fn: Callable | None = None
        self.examples: list[tuple] | None = None  # drive's first arguments go here (the build)

    def fixed(self, io: tuple, chain_m: tuple, chain_s: tuple, ref: tuple, ctl: tuple,
              field: tuple, apply: tuple, log: np.ndarray, stopped: np.ndarray,
              geometry: tuple) -> None:
        """Take the group's rows of the arguments that hold for the whole run."""
        r = self.rows
        self.io = (self.qpos, self.qvel, self.site_xpos, self.sensordata,
                   *take_rows(io, _IO_AXES, r)[4:])
        self.chain_m = take_rows(chain_m, _CHAIN_AXES, r)
        self.chain_s = take_rows(chain_s, _CHAIN_AXES, r)
        self.ref = take_rows(ref, _REF_AXES, r)
        self.ctl = take_rows(ctl, _CTL_AXES, r)
        self.field = take_rows(field, _FIELD_AXES, r)
        ap = take_rows(apply, _APPLY_AXES, r)
        self.apply = (*ap[:10], self.ctrl, self.xfrc, *ap[12:])
        self.log = log[:, r]
        self.watch = (WATCH_EVERY, stopped[r], geometry, self.batch.warnings, self.warned)

    def hands(self, trainer: tuple, trainee: tuple) -> None:
        """Take the hands' arguments for the plans' current chunks."""
        self.trainer = trainer
        self.trainee = take_rows(trainee, _TRAINEE_AXES, self.rows)

    def args(self, stop: int, log_c0: int) -> tuple:
        """:func:`drive_steps`'s arguments from the group's cursor to ``stop``."""
        ids, nid = (0, self.n) if self.live is None else (self.live.ctypes.data, len(self.live))
        return (self.cursor, stop, MJB_STEP, self.batch.address, ids, nid, STAGE_VEL,
                self.io, self.chain_m, self.chain_s, self.ref, self.trainer, self.trainee,
                self.ctl, self.field, self.apply, self.log, log_c0, self.watch)

    def drive(self, stop: int, log_c0: int) -> tuple[int, int]:
        """:func:`drive_steps` from the group's cursor to ``stop``: its ahead-of-time build when
        there is one for these arguments and the group is the run's only one (the build
        holds Python's lock, which a group beside another must release), else numba's."""
        args = self.args(stop, log_c0)
        if self.step_fn is None:
            if self.examples is not None:
                self.examples.append(args)
            self.step_fn = (aot.find(drive_steps, args) if self.alone else None) or drive_steps
        return self.step_fn(*args)

    def judge(self, step: int, code: int, watchdog: Watchdog, tips: np.ndarray,
              stopped: np.ndarray) -> list[tuple[int, SimulationUnstable]]:
        """The failures :func:`drive_steps`'s ``code`` at ``step`` stands for: (run's row,
        failure) in order, or none (the watchdog's pre-check flags a superset)."""
        r0 = self.rows.start
        if code == 1:  # MuJoCo's error
            return [(r0 + int(a), SimulationUnstable(step + 1, "MuJoCo state",
                                                     self.batch.error(int(a))))
                    for a in self.batch.failed(self.live)]
        if code == 3:  # MuJoCo warned, and reset the simulation
            return [(r0 + a, SimulationUnstable(
                step + 1, "MuJoCo state", f"is bad: MuJoCo raised {what} and reset it"))
                for a, what in new_warnings(self.batch.warnings, self.warned)
                if not stopped[r0 + a]]
        if code == 2:
            return [(r0 + a, why) for a, why in watchdog.check_rows(
                step + 1, self.qvel, self.site_xpos[:, tips], stopped[self.rows])]
        return []

    def restrict(self, stopped: np.ndarray) -> None:
        """Step only the group's simulations that have not stopped."""
        mine = stopped[self.rows]
        self.done = bool(mine.all())
        self.live = np.flatnonzero(~mine).astype(np.int32)

    def settle(self, ctl: tuple) -> None:
        """Give the controller back the steps its compensator counted (the group's copy)."""
        count, mine = ctl[1][-1], self.ctl[1][-1]
        count[0] = max(count[0], mine[0])


def chain_arrays(chain: SensorChain) -> tuple:
    """A sensor chain's arrays in :func:`_read_sense_kernel`'s order."""
    return (chain.noise, chain.quantum, chain.alpha, chain.buf, chain.vel, chain.prev,
            chain.theta, chain.dtheta, chain.tau_env)


