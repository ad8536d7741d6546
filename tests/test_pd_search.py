"""The PD search: its Pareto front is what the definition says, every point on it is
feasible when recomputed independently, and case 3pf runs the front's lowest-error gains."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from telehaptic_mj.control.budget import largest_tip_stiffness
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.metrics import case_metrics
from telehaptic_mj.experiments.cases import CASES, FRONT_PD, PD_FRONT, case_config
from telehaptic_mj.experiments.experiment import PD_OBJECTIVES
from telehaptic_mj.experiments.pd_search import SEEDS, pareto, tip_feasible_stiffness
from telehaptic_mj.world.curve_files import builtin_curve

pytestmark = pytest.mark.skipif(PD_FRONT is None, reason="assets/pd_front.json not written")


def _path_jacobians(n: int) -> np.ndarray:
    curve = builtin_curve("cubic_spheres")
    pts = curve.ride_point_at(np.linspace(0.0, curve.length, n), TIP_RADIUS)
    return closedform.jac_tip(PHANTOM_15, closedform.ik(PHANTOM_15, pts))


def test_the_front_is_exactly_the_feasible_points_nothing_beats_on_all_three() -> None:
    rng = np.random.default_rng(2)
    points = [{"feasible": bool(rng.random() < 0.8),
               **{k: float(v) for k, v in zip(PD_OBJECTIVES, rng.random(3), strict=True)}}
              for _ in range(40)]
    front = set(pareto(points))
    for i, p in enumerate(points):
        beaten = any(q["feasible"] and all(q[k] <= p[k] for k in PD_OBJECTIVES)
                     and any(q[k] < p[k] for k in PD_OBJECTIVES)
                     for j, q in enumerate(points) if j != i)
        assert (i in front) == (p["feasible"] and not beaten), i
    for i, j in itertools.combinations(front, 2):  # no front point beats another
        assert any(points[i][k] < points[j][k] for k in PD_OBJECTIVES)


def test_the_feasible_joint_stiffness_renders_at_most_k_max_along_the_path() -> None:
    k = tip_feasible_stiffness()
    worst = largest_tip_stiffness(_path_jacobians(2000), k)[0].max()
    assert worst <= PHANTOM_15.max_stiffness * (1 + 1e-3)
    assert worst >= PHANTOM_15.max_stiffness * (1 - 1e-3)  # the largest share, not less


def test_every_stored_front_point_is_within_the_budget_recomputed_in_closed_form() -> None:
    jac = _path_jacobians(2000)
    for i in PD_FRONT["front"]:
        p = PD_FRONT["points"][i]
        assert p["feasible"] and p["released_stylus_limit_cycle_free"]
        assert p["saturated_fraction"] < 0.01
        worst = 1e-3 * largest_tip_stiffness(jac, np.asarray(p["kp"]))[0].max()
        assert worst < 1e-3 * PHANTOM_15.max_stiffness
        assert worst == pytest.approx(p["worst_direction_stiffness_n_per_mm"], rel=2e-3)


def test_case_3pf_runs_the_fronts_lowest_error_gains() -> None:
    best = PD_FRONT["points"][PD_FRONT["best"]]
    front_tips = [PD_FRONT["points"][i]["rms_tip_error_mm"] for i in PD_FRONT["front"]]
    assert best["rms_tip_error_mm"] == min(front_tips)
    assert CASES["3pf"].gains == FRONT_PD
    assert tuple(FRONT_PD.kp) == tuple(best["kp"]) and tuple(FRONT_PD.kd) == tuple(best["kd"])


@pytest.fixture(scope="module")
def on_the_task() -> dict:
    """Cases 3pf and 3g on the front's task (the thesis's cubic, 12 s, seeds 0-2)."""
    return {key: case_metrics(simulate(case_config(key, seeds=SEEDS))) for key in ("3pf", "3g")}


def test_the_stored_front_is_current(on_the_task) -> None:
    """3pf reruns the front's best point: the stored figures are this code's (a stale
    assets/pd_front.json fails here; rerun python scripts/tune_pd.py)."""
    best = PD_FRONT["points"][PD_FRONT["best"]]
    m = on_the_task["3pf"]
    assert float(np.mean(m["rms_tip_error_mm"])) == pytest.approx(best["rms_tip_error_mm"],
                                                                  rel=1e-9)
    assert float(np.mean(m["rms_torque_step_n_m"])) == pytest.approx(
        best["rms_torque_step_n_m"], rel=1e-9)


def test_at_the_same_stiffness_the_guarded_rls_does_no_better_than_the_pd_front(
        on_the_task) -> None:
    """Case 3g renders at most 0.9 K_max in every direction, as the front's 0.9 point: its
    RMS tip error is no lower than that PD's (by more than the 2 % spread over seeds), and
    its torque dither is higher."""
    same = [PD_FRONT["points"][i] for i in PD_FRONT["front"]
            if PD_FRONT["points"][i]["worst_direction_stiffness_n_per_mm"]
            == pytest.approx(0.9 * 1e-3 * PHANTOM_15.max_stiffness, rel=1e-3)]
    assert len(same) == 1
    m = on_the_task["3g"]
    assert float(np.mean(m["rms_tip_error_mm"])) >= 0.98 * same[0]["rms_tip_error_mm"]
    assert float(np.mean(m["rms_torque_step_n_m"])) > same[0]["rms_torque_step_n_m"]
