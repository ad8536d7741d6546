"""What each part of the compiled 1 kHz step costs, one simulation of a case.

Runs a short run of the case to get the loop's records as the loop builds them, then times
each component's kernel as the step (``telehaptic_mj.engine.drive.drive_steps``) calls it,
20,000 times in a compiled loop on those records, and prints the shortest of 5
repetitions in ns per call (wall time: run it on an idle machine, or compare parts side by
side). MuJoCo's step is not among them (``telehaptic bench`` times it).

Usage: ``python scripts/measure_loop_kernels.py [case]`` (default 3).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from numba import njit

from telehaptic_mj.backend.jit import materialize
from telehaptic_mj.backend.records import run
from telehaptic_mj.control.compensators import run_applied
from telehaptic_mj.control.coupling import run_finish, run_servo
from telehaptic_mj.engine import components, groups, loop, watchdog
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config

materialize()  # the package's kernels as numba's dispatchers, for the loops below

N = 20_000


@njit
def _read(n, batch, parts):  # noqa: ANN001, ANN202
    r = parts.readout
    for _ in range(n):
        components.read_kernel(r, batch, 5)
        run(parts.master_sensors, 5, r.theta[:, 0:3], r.dtheta[:, 0:3], r.tau_env[:, 0:3])
        run(parts.slave_sensors, 5, r.theta[:, 3:6], r.dtheta[:, 3:6], r.tau_env[:, 3:6])


@njit
def _hands(n, parts, step):  # noqa: ANN001, ANN202
    r, act = parts.readout, parts.actuation
    for _ in range(n):
        run(parts.master_hand, step, r.tip[:, 0], r.vtip[:, 0], act.force_trainer)
        run(parts.slave_hand, step, r.tip[:, 1], r.vtip[:, 1], r.f_env[:, 1], act.force_trainee)


@njit
def _reference(n, parts):  # noqa: ANN001, ANN202
    for _ in range(n):
        components.reference_kernel(parts.reference, parts.master_sensors.theta,
                                    parts.readout.h, True)


@njit
def _coupling(n, parts):  # noqa: ANN001, ANN202
    ref, slave, ctl, comp = parts.reference, parts.slave_sensors, parts.coupling, parts.compensator
    for _ in range(n):
        run_servo(ctl, ref.theta_ref, ref.rate, slave.theta, slave.dtheta)
        tau_c = run(comp, ctl.error, slave.tau_env, ctl.tau_servo)
        run_finish(ctl, slave.theta, tau_c)
        run_applied(comp, ctl.tau_c, ctl.tau_servo)


@njit
def _field(n, parts):  # noqa: ANN001, ANN202
    slave = parts.slave_sensors
    for _ in range(n):
        run(parts.field, slave.theta, slave.dtheta, parts.coupling.tau)


@njit
def _apply(n, batch, parts, log):  # noqa: ANN001, ANN202
    for _ in range(n):
        components.apply_kernel(parts.actuation, batch, parts.master_sensors.theta,
                                parts.coupling.tau)
        components.log_kernel(parts.log, log[5], parts.coupling.tau, batch.qpos)


@njit
def _watch(n, batch, parts):  # noqa: ANN001, ANN202
    k = 0
    w = parts.watch
    for _ in range(n):
        k += watchdog.watch_kernel(batch.qvel, batch.site_xpos, parts.readout.tips, w.skip,
                                   w.geometry)
    return k


def main(argv: list[str]) -> None:
    case = argv[0] if argv else "3"
    seen: dict[str, groups.Group] = {}
    drive = groups.Group.drive

    def keep(group: groups.Group, stop: int, c0: int) -> tuple[int, int]:
        seen["group"] = group
        return drive(group, stop, c0)

    groups.Group.drive = keep
    actors = build_actors(case_config(case, duration=2.0))
    result = loop.TelehapticLoop(actors).run()  # the group (and its batch) stays alive
    groups.Group.drive = drive
    if "group" not in seen:
        raise SystemExit("the run never reached the compiled step")
    g = seen["group"]
    b, p = g.arrays, g.parts
    step = p.slave_hand.c0  # a step inside the hands' last chunk
    parts: dict[str, Callable[[], object]] = {
        "read and both sensor chains": lambda: _read(N, b, p),
        "both hands": lambda: _hands(N, p, step),
        "reference (FK, IK, rate)": lambda: _reference(N, p),
        "coupling and compensator": lambda: _coupling(N, p),
        "field": lambda: _field(N, p),
        "apply and log": lambda: _apply(N, b, p, g.log),
        "watchdog pre-check (every 10 steps)": lambda: _watch(N, b, p),
    }
    print(f"case {case}, one simulation, {result.trace.steps_done} steps run first "
          f"({type(p.compensator).__name__}, {type(p.field).__name__}); ns per call:")
    for name, f in parts.items():
        f()  # compile
        best = min(_timed(f) for _ in range(5))
        print(f"  {name:<38}{1e9 * best / N:8.0f}")


def _timed(f: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main(sys.argv[1:])
