"""How much CPU one side of the link costs per step, each side in this one process.

    python scripts/measure_link_side.py [--duration 12] [--coupling position]

Builds the master and the slave of case 3 (compensation none), steps both through a run
with no channel (read -> compute -> apply_and_step, as ``telehaptic link`` does between its
packets) and prints, per side, the mean CPU time per step and the quietest window of 100
steps (the machine may be shared: a window slowed by another process's cache traffic says
nothing about the step), with the load average.
"""

from __future__ import annotations

import argparse
import os
import time

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.side import MasterSide, SlaveSide


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--coupling", default="position")
    ap.add_argument("--window", type=int, default=100)
    args = ap.parse_args()
    act = build_actors(case_config("3", duration=args.duration, compensation="none"))
    settings = LinkSettings(coupling=args.coupling)
    sides = (MasterSide(act, settings), SlaveSide(act, settings))
    total = {s.role: 0.0 for s in sides}
    best = {s.role: float("inf") for s in sides}
    window = {s.role: 0.0 for s in sides}
    counted = 0
    for i in range(act.n_steps):
        for side in sides:
            t0 = time.process_time()
            side.read(i)
            side.compute(i)
            if side.apply_and_step(i) is not None:
                raise SystemExit(f"{side.role} failed at step {i}")
            dt = time.process_time() - t0
            if i >= 2 * args.window:  # the first windows load the kernels
                total[side.role] += dt
                window[side.role] += dt
        if i >= 2 * args.window:
            counted += 1
            if counted % args.window == 0:
                for role, t in window.items():
                    best[role] = min(best[role], t / args.window)
                    window[role] = 0.0
    load = os.getloadavg()
    print(f"{counted} steps per side, coupling {args.coupling}, load {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    for role in total:
        print(f"{role}: {1e6 * total[role] / counted:.1f} us CPU per step (mean), "
              f"{1e6 * best[role]:.1f} us (quietest {args.window}-step window)")


if __name__ == "__main__":
    main()
