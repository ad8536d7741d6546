"""The magnetic field against spheres alone and the tube, under guidance, and its cost.

Runs cases 3 (spheres, RLS), 3field (the same plus the attractive field) and 4 (the
tube of tori, RLS) on the thesis's cubic, seeds 0-2, 12 s, realistic sensing: the same
path, seeds and trainees. Prints per case the slave tip's RMS distance from the line it
rides on (and across it: the field's ribbon distance, which does not count pressing into
the spheres), its largest distance, the share of time it is more than 4 mm (a sphere's
radius) off the line, and the loop's wall time per step; then the field's own cost per
step (its kernels alone, best of 5 x 2000 calls, 1 and 8 simulations).

    python scripts/compare_field.py
"""

from __future__ import annotations

import time

import numpy as np

from telehaptic_mj.control.sensing import Sensing, torque_quantum
from telehaptic_mj.devices.closedform import ik
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import case_config, curve_pair
from telehaptic_mj.world.field import FieldParams, FieldRenderer, RideLine

SEEDS = (0, 1, 2)
OFF = 0.004


def main() -> None:
    spheres, tube = curve_pair()
    line = RideLine(spheres, ribbon=False)
    ribbon = RideLine(spheres)
    print("case     rms to line [mm]  rms across [mm]  max [mm]  time > 4 mm off  us/step")
    for key in ("3", "3field", "4"):
        r = simulate(case_config(key, (spheres, tube), seeds=SEEDS))
        assert r.failure is None, r.failure
        tips = r.trace.tip_slave
        shape = tips.shape[:2]
        d = line.nearest(tips.reshape(-1, 3))[1].reshape(shape)
        a = ribbon.nearest(tips.reshape(-1, 3))[1].reshape(shape)
        us = 1e6 * r.wall_time / max(r.trace.steps_done - 1, 1)
        print(f"{key:8s} {1e3 * np.sqrt((d**2).mean(axis=0)).mean():16.3f}"
              f" {1e3 * np.sqrt((a**2).mean(axis=0)).mean():16.3f} {1e3 * d.max():9.2f}"
              f" {100 * (d > OFF).mean():15.2f} % {us:8.0f}")
    quantum = torque_quantum(PHANTOM_15, Sensing().for_device(PHANTOM_15))
    for n in (1, 8):
        f = FieldRenderer(FieldParams(), spheres, PHANTOM_15, n, quantum)
        th = np.tile(ik(PHANTOM_15, spheres.start_point() + [0.002, 0.001, 0.0]), (n, 1))
        dth = np.zeros((n, 3))
        tau = np.zeros((n, 3))
        f.add_torque(th, dth, tau)  # compile
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(2000):
                f.add_torque(th, dth, tau)
            best = min(best, (time.perf_counter() - t0) / 2000)
        print(f"field alone, {n} simulation(s): {1e6 * best:.1f} us per step")


if __name__ == "__main__":
    main()
