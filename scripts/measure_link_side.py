"""How much CPU one side of the link costs per step, each side in this one process.

    python scripts/measure_link_side.py [--duration 12] [--coupling position]

Builds the master and the slave of case 3 (compensation none) and steps both through a run
with no channel, as ``telehaptic link`` does between its system calls: read -> take the
peer's packet (its bytes through the reader, the jitter buffer and the inbox) -> compute
-> write this side's packet in place -> log -> apply_and_step. Prints, per side, the mean
CPU time per step and the quietest window of 100 steps (the machine may be shared: a
window slowed by another process's cache traffic says nothing about the step), each for
the side's kernels alone and with the packet glue, with the load average.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net import packet as pk
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.side import MasterSide, SlaveSide
from telehaptic_mj.net.stream import Outbox


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--coupling", default="position")
    ap.add_argument("--window", type=int, default=100)
    args = ap.parse_args()
    act = build_actors(case_config("3", duration=args.duration, compensation="none"))
    settings = LinkSettings(coupling=args.coupling)
    sides = (MasterSide(act, settings), SlaveSide(act, settings))
    codec = pk.Codec(pk.session_id(b"m" * 8, b"s" * 8))
    kinds = {"master": pk.MASTER_STATE, "slave": pk.SLAVE_STATE}
    boxes = {s.role: Outbox(codec, kinds[s.role], 4) for s in sides}
    readers = {"master": pk.Reader(pk.SLAVE_STATE, codec=codec, h=act.h, lead=1.0),
               "slave": pk.Reader(pk.MASTER_STATE, codec=codec, h=act.h, lead=1.0)}
    logs = {s.role: np.zeros((act.n_steps, 3, 3)) for s in sides}
    parts = ("kernels", "glue")
    total = {(s.role, p): 0.0 for s in sides for p in parts}
    best = {key: float("inf") for key in total}
    window = {key: 0.0 for key in total}
    counted = 0
    for i in range(act.n_steps):
        for side in sides:
            peer = "slave" if side.role == "master" else "master"
            t0 = time.process_time()
            side.read(i)
            t1 = time.process_time()
            if i > 0:  # the peer's packet of the step before (lockstep at zero delay)
                r = readers[side.role]
                r.feed(boxes[peer].rows[(i - 1) % 4], i * act.h)
                if r.seq != side.inbox.seq[0]:
                    side.inbox.take(0, r)
            t2 = time.process_time()
            side.compute(i)
            t3 = time.process_time()
            c = side.coupling
            boxes[side.role].write(i, i * act.h, side.x_sensed[0], side.v_sensed[0],
                                   c.out_f[0], c.out_w[0], c.out_e_port[0], c.out_e_wave[0])
            log = logs[side.role]
            log[i, 0] = side.tip[0]
            log[i, 1] = side.link_force[0]
            log[i, 2] = side.tau[0]
            t4 = time.process_time()
            if side.apply_and_step(i) is not None:
                raise SystemExit(f"{side.role} failed at step {i}")
            t5 = time.process_time()
            if i >= 2 * args.window:  # the first windows load the kernels
                for part, dt in (("kernels", (t1 - t0) + (t3 - t2) + (t5 - t4)),
                                 ("glue", (t2 - t1) + (t4 - t3))):
                    total[side.role, part] += dt
                    window[side.role, part] += dt
        if i >= 2 * args.window:
            counted += 1
            if counted % args.window == 0:
                for key, t in window.items():
                    best[key] = min(best[key], t / args.window)
                    window[key] = 0.0
    load = os.getloadavg()
    print(f"{counted} steps per side, coupling {args.coupling}, load {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    for s in sides:
        k, g = (s.role, "kernels"), (s.role, "glue")
        print(f"{s.role}: kernels {1e6 * total[k] / counted:.1f} us CPU per step (mean), "
              f"{1e6 * best[k]:.1f} us (quietest {args.window}-step window); packet glue "
              f"{1e6 * total[g] / counted:.1f} us (mean), {1e6 * best[g]:.1f} us (quietest)")


if __name__ == "__main__":
    main()
