"""What each part of the compiled 1 kHz step costs, one simulation of a case.

Runs a short run of the case to get the loop's records as the loop builds them, then times
each component's kernel as the step (``telehaptic_mj.engine.drive.drive_steps``) calls it,
20,000 times in a compiled loop on those records, and prints the shortest of 5
repetitions in ns per call (wall time: run it on an idle machine, or compare parts side by
side). MuJoCo's step is not among them (``telehaptic bench`` times it).

``--instructions`` counts instead (valgrind's callgrind, which does not move with the
machine's load): runs of the case of 1 s and 3 s through the ahead-of-time build of the
step (so none of it is compiled under valgrind; ``telehaptic run --case 3 --duration
0.05`` makes the build), and prints, per step (the difference of the two runs over 2,000
steps), the instructions of the whole compiled step, of ``mjb_step`` inside it, of the
step's own code beyond ``mjb_step``, and the largest of the step's functions and the
libm calls by their own instructions.

Usage: ``python scripts/measure_loop_kernels.py [--instructions] [case]`` (default 3).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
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
        run(comp, ctl.error, slave.tau_env, ctl.tau_servo)
        run_finish(ctl, slave.theta, comp.tau)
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


def _run_built(case: str, seconds: float) -> None:
    """One run of ``case`` (the child of :func:`instructions`); says so on stderr when its
    compiled step was not the ahead-of-time build's (an export of an extension module)."""
    chosen: list[object] = []
    drive = groups.Group.drive

    def note(group: groups.Group, stop: int, c0: int) -> tuple[int, int]:
        out = drive(group, stop, c0)
        chosen.append(group.step_fn)
        return out

    groups.Group.drive = note
    loop.TelehapticLoop(build_actors(case_config(case, duration=seconds))).run()
    if not chosen or type(chosen[0]).__name__ != "builtin_function_or_method":
        print("no ahead-of-time build", file=sys.stderr)


def _annotate(path: str, inclusive: bool) -> list[tuple[int, str]]:
    """callgrind_annotate's (instructions, function) rows of a profile."""
    args = ["callgrind_annotate", "--threshold=100", f"--inclusive={'yes' if inclusive else 'no'}"]
    out = subprocess.run([*args, path], capture_output=True, text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+) \([ \d.]+%\)\s+(\S.*)$", line)
        if m:
            rows.append((int(m.group(1).replace(",", "")), m.group(2)))
    return rows


def _short(name: str) -> str:
    """A function's name without numba's mangling, argument types and file: a kernel's
    module and name, ``libm <function>`` for the maths library's."""
    name = name.replace("???:", "").split(" [")[0]
    if "sysdeps" in name or "/math/" in name:
        return "libm " + re.sub(r"^_+|_fma$|ieee754_", "", name.rsplit(":", 1)[-1])
    name = re.sub(r"\[abi[^\]]*\]", "", name)
    name = re.sub(r"B\d+v\d+B\d+\w+", "", name).split("(")[0]
    name = re.sub(r"\d+(?=[A-Za-z_])", ".", re.sub(r"^_ZN\d+", "", name)).replace("::", ".")
    name = name.replace("telehaptic_mj.", "")
    if name.startswith("backend.records.hook"):
        return "records.hook (a record's kernel called)"
    return name[:52]


def instructions(case: str) -> None:
    """Print the compiled step's instructions per step (callgrind; see the module's
    docstring)."""
    if not _which("valgrind") or not _which("callgrind_annotate"):
        raise SystemExit("--instructions needs valgrind (callgrind) on the PATH")
    counts: dict[float, tuple[dict[str, int], dict[str, int]]] = {}
    with tempfile.TemporaryDirectory(prefix="loop-instructions-") as folder:
        for seconds in (1.0, 3.0):
            out = os.path.join(folder, f"run{seconds:.0f}.out")
            run_child = [sys.executable, __file__, "--run", case, str(seconds)]
            done = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                                   *run_child], capture_output=True, text=True)
            if done.returncode != 0 or "no ahead-of-time build" in done.stderr:
                raise SystemExit("the run did not step through the ahead-of-time build: make it "
                                 "first (telehaptic run --case 3 --duration 0.05)")
            incl = {n: v for v, n in _annotate(out, True)}
            own: dict[str, int] = {}
            for v, n in _annotate(out, False):
                if "telehaptic_mj" in n or "NRT_" in n or "libm.so" in n:
                    own[_short(n)] = own.get(_short(n), 0) + v
            counts[seconds] = (incl, own)
    steps = 2000

    def per_step(key: Callable[[str], bool]) -> float:
        first = sum(v for k, v in counts[1.0][0].items() if key(k))
        return (sum(v for k, v in counts[3.0][0].items() if key(k)) - first) / steps

    step = per_step(lambda k: "pycc_method__drive" in k)
    mjb = per_step(lambda k: k.startswith("???:mjb_step "))
    print(f"case {case}, one simulation, instructions per step (callgrind, {steps} steps):")
    print(f"  {'the compiled step':<56}{step:7.0f}")
    print(f"  {'mjb_step inside it':<56}{mjb:7.0f}")
    print(f"  {'the step beyond mjb_step, of which by own instructions':<56}{step - mjb:7.0f}")
    own1, own3 = counts[1.0][1], counts[3.0][1]
    rows = sorted(((own3[k] - own1.get(k, 0)) / steps, k) for k in own3)
    for v, k in reversed(rows[-16:]):
        print(f"    {k:<54}{v:7.0f}")


def _which(program: str) -> bool:
    return any(os.access(os.path.join(d, program), os.X_OK)
               for d in os.environ.get("PATH", "").split(os.pathsep))


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("case", nargs="?", default="3", help="the case to measure (default 3)")
    parser.add_argument("--instructions", action="store_true",
                        help="count instructions per step under callgrind instead of timing "
                             "each kernel (needs valgrind and the ahead-of-time build)")
    parser.add_argument("--run", nargs=2, metavar=("CASE", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.run:
        _run_built(args.run[0], float(args.run[1]))
        return
    if args.instructions:
        instructions(args.case)
        return
    case = args.case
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
