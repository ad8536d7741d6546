"""Find the best fixed-gain PD coupling within the device's stiffness budget.

Sweeps the coupling's Kp (a fraction of the device's stiffness at each joint's lever,
K_max L_j^2) and Kd (a multiple of the default) on case 2 (spheres, no compensation,
realistic sensing, seeds 0-2, 12 s), probes each with
:func:`telehaptic_mj.experiments.probe.probe_stiffness`
and keeps the gains with the lowest mean RMS tip error among those that render at most
K_max in every direction, are stable against a stiff hand and chatter-free (saturated in
under 1 % of steps, RMS step-to-step torque change at most twice the default coupling's).
Prints the table and the winner; ``telehaptic_mj.experiments.cases.BEST_PD`` holds the winner.

    python scripts/tune_pd.py
"""

from __future__ import annotations

from telehaptic_mj.control.coupling import CouplingGains
from telehaptic_mj.control.sensing import levers
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.metrics import case_metrics
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.experiments.experiment import run_cases
from telehaptic_mj.experiments.probe import probe_stiffness

SEEDS = (0, 1, 2)
KP_FRACTIONS = (0.6, 0.7, 0.8, 0.9)
KD_SCALES = (0.5, 1.0, 1.5, 2.0)


def main() -> None:
    base = CouplingGains()
    k_joint = PHANTOM_15.max_stiffness * levers(PHANTOM_15) ** 2
    ref = case_metrics(run_cases(["2"], seeds=SEEDS)[0].result)
    dtau_ref = float(ref["rms_torque_step_n_m"].mean())
    print(f"default coupling: RMS tip {ref['rms_tip_error_mm'].mean():.4f} mm, "
          f"RMS step-to-step torque {dtau_ref:.4f} N m")
    print(f"{'Kp frac':>7} {'Kd x':>5} {'tip RMS [mm]':>12} {'max k [N/mm]':>12} "
          f"{'sat [%]':>7} {'dtau [N m]':>10} {'stiff hand':>10}")
    best = None
    for frac in KP_FRACTIONS:
        for scale in KD_SCALES:
            gains = CouplingGains(kp=tuple(float(k) for k in frac * k_joint),
                                  kd=tuple(scale * k for k in base.kd))
            m = case_metrics(run_cases(["2"], seeds=SEEDS, gains=gains)[0].result)
            probe = probe_stiffness(case_config("2", gains=gains))
            tip = float(m["rms_tip_error_mm"].mean())
            sat = float(m["saturated_fraction"].max())
            dtau = float(m["rms_torque_step_n_m"].mean())
            stable = probe.stiff_hand is not None and probe.stiff_hand.stable
            ok = probe.within_budget and stable and sat < 0.01 and dtau <= 2 * dtau_ref
            k_max = probe.max_rendered_stiffness_n_per_mm
            print(f"{frac:7.2f} {scale:5.1f} {tip:12.4f} {k_max:12.3f}"
                  f" {100 * sat:7.2f} {dtau:10.4f} {str(stable):>10}{'' if ok else '  (out)'}")
            if ok and (best is None or tip < best[0]):
                best = (tip, gains)
    if best is None:
        print("no gains within the budget")
    else:
        g = best[1]
        print(f"best: kp = {tuple(round(k, 2) for k in g.kp)}, "
              f"kd = {tuple(round(k, 3) for k in g.kd)} (RMS tip {best[0]:.4f} mm)")


if __name__ == "__main__":
    main()
