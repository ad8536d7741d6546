"""Every case and baseline under both renderings of the objects, as one Markdown table.

Runs cases 1-4, the baselines and 3field (12 s, seed 0, realistic sensing) three times: the
objects as MuJoCo contacts with the thesis's K = 0.6 N/mm, B = 0.4 N s/mm; rendered by the
devices' servos (``render="servo"``, :mod:`telehaptic_mj.world.proxy`) with the same K and
B; and by the servos with :data:`telehaptic_mj.experiments.cases.SERVO_SURFACE`, the
stiffest surface they render stably. Prints the table docs/rendering.md holds.

    python scripts/render_table.py
"""

from __future__ import annotations

import os

from telehaptic_mj.experiments.cases import CASES, SERVO_SURFACE
from telehaptic_mj.experiments.experiment import chatter, run_cases
from telehaptic_mj.world.contact import ContactParams

SETTINGS = (
    ("contact", ContactParams(), "contact, K 0.6, B 0.4"),
    ("servo", ContactParams(), "servo, K 0.6, B 0.4"),
    ("servo", SERVO_SURFACE, f"servo, K {SERVO_SURFACE.stiffness / 1e3:g}, "
                             f"B {SERVO_SURFACE.damping / 1e3:g}"),
)


def _f(x: float | None, spec: str, scale: float = 1.0) -> str:
    return "-" if x is None else format(scale * x, spec)


def main() -> None:
    keys = list(CASES)
    head = ("| case | rendering (N/mm, N s/mm) | RMS tip error [mm] | rel. error [%] | "
            "sat. [%] | dtau [mN m] | contact master / slave [%] | tube: out / max dev. "
            "[mm] | stability |")
    print(head)
    print("|" + "|".join(["---"] * 9) + "|")
    rows: dict[str, list[str]] = {k: [] for k in keys}
    for render, contact, label in SETTINGS:
        outcomes = run_cases(keys, render=render, contact=contact, bounded=True)
        free = chatter(outcomes)
        for o in outcomes:
            m = o.summary
            rel = m["relative_tracking_error"]
            rel = None if rel is None or None in rel else sum(rel) / 3
            fail = o.result.failure
            lc = m["limit_cycle_s"]
            stab = ("watchdog: " + str(fail).split(":")[0] if fail is not None
                    else f"limit cycle at {lc:.2f} s" if lc is not None
                    else "stable, chatter-free" if free[o.key] else "stable, chatters")
            tube = (f"{_f(m['max_tube_escape_mm'], '.2f')} / "
                    f"{_f(m['max_path_deviation_mm'], '.2f')}"
                    if CASES[o.key].surface == "tube" else "-")
            rows[o.key].append(
                f"| {o.key} | {label} | {_f(m['rms_tip_error_mm'], '.3f')} | "
                f"{_f(rel, '.2f', 100.0)} | {_f(m['saturated_fraction'], '.2f', 100.0)} | "
                f"{_f(m['rms_torque_step_n_m'], '.1f', 1e3)} | "
                f"{_f(m['contact_fraction'], '.0f', 100.0)} / "
                f"{_f(m['slave_contact_fraction'], '.0f', 100.0)} | {tube} | {stab} |")
    for k in keys:
        print("\n".join(rows[k]))
    print(f"\n(load: {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
