"""Search the fixed-gain PD couplings a real slave could run and store their Pareto front.

Evaluates every candidate of :func:`telehaptic_mj.experiments.pd_search.candidates` (Kp a
share of the largest joint stiffness that stays within the device's 1.86 N/mm in every
direction along the path, Kd a multiple of the default) on case 2's task (realistic
sensing, seeds 0-2, 12 s): the RMS tip error, the RMS torque step, the worst-direction
stiffness, saturation and the released-stylus check. Prints the table and the front, and
writes them to ``assets/pd_front.json``, which case ``3pf`` and ``telehaptic run`` read.

    python scripts/tune_pd.py
"""

from __future__ import annotations

import json

from telehaptic_mj.experiments.pd_search import FRONT_FILE, search


def main() -> None:
    result = search(lambda i, n: print(f"candidate {i}/{n}", flush=True))
    front = set(result["front"])
    print(f"{'#':>3} {'Kp [N m/rad]':>22} {'Kd [N m s/rad]':>20} {'tip [mm]':>9} "
          f"{'dtau [mNm]':>10} {'k worst':>8} {'sat %':>6} {'released':>8}")
    for i, p in enumerate(result["points"]):
        mark = " front" if i in front else ("" if p["feasible"] else " (out)")
        if i == result["best"]:
            mark += " best"
        kp = "/".join(f"{k:.1f}" for k in p["kp"])
        kd = "/".join(f"{k:.2f}" for k in p["kd"])
        print(f"{i:3d} {kp:>22} {kd:>20} {p['rms_tip_error_mm']:9.4f} "
              f"{1e3 * p['rms_torque_step_n_m']:10.2f} "
              f"{p['worst_direction_stiffness_n_per_mm']:8.3f} "
              f"{100 * p['saturated_fraction']:6.2f} "
              f"{str(p['released_stylus_limit_cycle_free']):>8}{mark}")
    FRONT_FILE.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {FRONT_FILE}")


if __name__ == "__main__":
    main()
