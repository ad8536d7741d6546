"""The fixed-gain PD couplings that a real slave could run, searched, and their Pareto front.

* :func:`tip_feasible_stiffness` — the largest multiple of K_max L_j^2 whose tip stiffness
  stays within K_max in every direction at every pose of the path;
* :func:`candidates` — the grid searched: Kp a share of it, Kd a multiple of the default;
* :func:`evaluate` — one candidate on case 2's task: RMS tip error, torque dither, the
  worst-direction stiffness along the path, saturation, the released-stylus check;
* :func:`pareto` — the non-dominated feasible candidates (lower error, dither, stiffness);
* :func:`search` — all of it, JSON-ready, which ``python scripts/tune_pd.py`` stores in
  :data:`FRONT_FILE` (case 3pf and ``telehaptic run`` read it).

A candidate is feasible when its worst-direction stiffness along the path is under the
device's 1.86 N/mm (:mod:`telehaptic_mj.control.budget`), its stylus rests when released
(friction on, :mod:`telehaptic_mj.experiments.released`) and it saturates in under 1 % of
the steps. The front is the set of feasible candidates no other feasible one beats on all
three of RMS tip error, RMS torque step and worst-direction stiffness; every compensator is
compared against it, not against one corner of the grid.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from telehaptic_mj.control.budget import largest_tip_stiffness, tip_capped_extra
from telehaptic_mj.control.coupling import CouplingGains
from telehaptic_mj.control.sensing import levers
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.metrics import case_metrics
from telehaptic_mj.experiments.cases import PD_FRONT_FILE, case_config
from telehaptic_mj.experiments.experiment import dominates
from telehaptic_mj.experiments.released import released_check

KP_SHARES = (0.6, 0.75, 0.9, 0.97)
"""Kp as shares of :func:`tip_feasible_stiffness`; the largest below 1 leaves the measured
stiffness room above the closed form (a PD's measured F/s along the stiffest direction
reads about 1 % above it: the realistic chain's quantisation and friction)."""
KD_SCALES = (1.0, 1.5, 2.0, 3.0)
"""Kd as multiples of the default coupling's."""
SEEDS = (0, 1, 2)
SATURATION = 0.01
"""A feasible candidate saturates in under this fraction of the steps."""
FRONT_FILE: Path = PD_FRONT_FILE
"""Where ``python scripts/tune_pd.py`` stores :func:`search`'s result (package data; read
by :func:`telehaptic_mj.experiments.cases.load_pd_front`)."""
COMMAND = "python scripts/tune_pd.py"


def tip_feasible_stiffness() -> np.ndarray:
    """s K_max L_j^2 [N m/rad], (3,), with the largest s <= 1 for which the tip stiffness
    matrix stays within K_max in every direction at every pose of case 2's path."""
    actors = build_actors(case_config("2", duration=0.01, seeds=(0,)))
    k = PHANTOM_15.max_stiffness * levers(PHANTOM_15) ** 2
    return tip_capped_extra(actors.path_jacobians(), np.zeros(3), k, PHANTOM_15.max_stiffness)


def candidates() -> list[CouplingGains]:
    """The grid: Kp = share x :func:`tip_feasible_stiffness`, Kd = scale x default."""
    k = tip_feasible_stiffness()
    kd = np.asarray(CouplingGains().kd, dtype=float)
    return [CouplingGains(kp=tuple(float(v) for v in share * k),
                          kd=tuple(float(v) for v in scale * kd))
            for share in KP_SHARES for scale in KD_SCALES]


def evaluate(gains: CouplingGains, seeds: Sequence[int] = SEEDS) -> dict[str, Any]:
    """One candidate on case 2's task (12 s, realistic sensing, ``seeds``): means over the
    seeds of the RMS tip error [mm] and the RMS torque step [N m], the worst seed's
    saturated fraction, the worst-direction stiffness along the path [N/mm] (closed form),
    the released-stylus check with friction, and whether it is feasible."""
    config = case_config("2", gains=gains, seeds=tuple(seeds))
    m = case_metrics(simulate(config))
    jac = build_actors(case_config("2", gains=gains, duration=0.01, seeds=(0,))).path_jacobians()
    k_worst = 1e-3 * float(largest_tip_stiffness(jac, np.asarray(gains.kp))[0].max())
    released = released_check(config, friction=True).limit_cycle_free
    sat = float(np.max(m["saturated_fraction"]))
    return {
        "kp": list(gains.kp), "kd": list(gains.kd),
        "rms_tip_error_mm": float(np.mean(m["rms_tip_error_mm"])),
        "rms_torque_step_n_m": float(np.mean(m["rms_torque_step_n_m"])),
        "worst_direction_stiffness_n_per_mm": k_worst,
        "saturated_fraction": sat,
        "released_stylus_limit_cycle_free": released,
        "feasible": bool(k_worst < 1e-3 * PHANTOM_15.max_stiffness and released
                         and sat < SATURATION),
    }


def pareto(points: Sequence[dict[str, Any]]) -> list[int]:
    """Indices of the feasible points that no other feasible point dominates."""
    ok = [i for i, p in enumerate(points) if p["feasible"]]
    return [i for i in ok if not any(dominates(points[j], points[i]) for j in ok if j != i)]


def search(progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Every candidate evaluated, the front, and its lowest-error member (JSON-ready)."""
    grid = candidates()
    points = []
    for i, gains in enumerate(grid):
        points.append(evaluate(gains))
        if progress is not None:
            progress(i + 1, len(grid))
    front = pareto(points)
    best = min(front, key=lambda i: points[i]["rms_tip_error_mm"]) if front else None
    return {"command": COMMAND, "task": "case 2's: the thesis's cubic, 12 s, seeds 0-2",
            "kp_shares": list(KP_SHARES), "kd_scales": list(KD_SCALES),
            "points": points, "front": front, "best": best}
