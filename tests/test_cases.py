"""The four cases: what the telehaptic loop must show (issue: the design's CI tests on the
reduction of tracking error).

Each fixture runs full 12 s cases (the thesis's figures' length) with three trainee seeds
as one batch; every claim is checked per seed.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from telehaptic_mj.cases import curve_pair
from telehaptic_mj.cli import main
from telehaptic_mj.curves import builtin_curve
from telehaptic_mj.experiment import run_cases
from telehaptic_mj.metrics import case_metrics, rms_joint_error
from telehaptic_mj.models import replay

SEEDS = (0, 1, 2)


def _mean_rel(metrics: dict) -> np.ndarray:
    """Mean over joints of the relative tracking error, per seed (n_sim,)."""
    return metrics["relative_tracking_error"].mean(axis=1)


def _run(keys, curves):
    outcomes = run_cases(keys, curves, seeds=SEEDS)
    return {o.key: (o, case_metrics(o.result)) for o in outcomes}


@pytest.fixture(scope="module")
def thesis():
    """Cases 1-4 and 3ff on the thesis's cubic (39 spheres / 60 tori), seeds 0-2."""
    return _run(("1", "2", "3", "4", "3ff"), curve_pair())


@pytest.fixture(scope="module", params=["sine_spheres", "arc_spheres"])
def other_curve(request):
    """Cases 2-4 on a curve that is not the thesis's, seeds 0-2."""
    return _run(("2", "3", "4"), curve_pair(builtin_curve(request.param)))


def test_runs_are_stable_everywhere(thesis):
    for _, (outcome, _) in thesis.items():
        assert outcome.result.failure is None
        assert outcome.result.trace.steps_done == 12000


def test_case1_slave_tip_rms_error_under_half_a_millimetre(thesis):
    _, m = thesis["1"]
    assert (m["rms_tip_error_mm"] < 0.5).all(), m["rms_tip_error_mm"]


@pytest.mark.parametrize("case", ["2", "3"])
def test_master_touches_the_spheres_at_least_80_percent_of_the_run(thesis, case):
    _, m = thesis[case]
    assert (m["contact_fraction"] >= 0.8).all(), m["contact_fraction"]


def test_case3_cuts_mean_relative_tracking_error_by_60_percent(thesis):
    r = 1 - _mean_rel(thesis["3"][1]) / _mean_rel(thesis["2"][1])
    assert (r >= 0.6).all(), r


def test_case3_cuts_rms_tip_error_by_60_percent(thesis):
    r = 1 - thesis["3"][1]["rms_tip_error_mm"] / thesis["2"][1]["rms_tip_error_mm"]
    assert (r >= 0.6).all(), r


def test_case4_cuts_case3_relative_tracking_error_by_a_further_20_percent(thesis):
    r = 1 - _mean_rel(thesis["4"][1]) / _mean_rel(thesis["3"][1])
    assert (r >= 0.2).all(), r


def test_slave_tip_never_leaves_the_tube(thesis):
    _, m = thesis["4"]
    # tube_escape: largest distance of the tip centre beyond the bore (<= 0: inside).
    assert (m["max_tube_escape_mm"] <= 0.0).all(), m["max_tube_escape_mm"]


def test_rls_beats_the_non_adaptive_feedforward(thesis):
    """The comparison the table shows: same information (the measured environment
    torque), no adaptation. It must exist and the RLS must do better."""
    ff, rls = _mean_rel(thesis["3ff"][1]), _mean_rel(thesis["3"][1])
    assert (rls < ff).all()


def test_no_nan_torques_within_limits_penetration_under_2mm(thesis):
    for key, (outcome, m) in thesis.items():
        tr = outcome.result.trace
        for name in ("theta_slave", "theta_master", "tau_slave", "tip_slave"):
            assert np.isfinite(getattr(tr, name)).all(), (key, name)
        # Saturation clips at the limit exactly: the ratio is <= 1 up to rounding.
        assert (m["max_torque_ratio"] <= 1.0 + 1e-12).all(), key
        assert (m["max_penetration_mm"] < 2.0).all(), (key, m["max_penetration_mm"])


def test_linear_model_with_rls_leaves_under_1_percent_of_case2_joint_error(thesis):
    """Section 4.11: the slave as the linearised plant, same controller and filters."""
    tr2 = thesis["2"][0].result.trace
    case2 = rms_joint_error(tr2.theta_ref, tr2.theta_slave)
    rep = replay(thesis["3"][0].result, "linear")
    lin = rms_joint_error(rep.theta_ref, rep.theta_slave)
    assert (lin < 0.01 * case2).all(), lin / case2


def test_nonlinear_closed_form_replay_reproduces_mujoco_case2(thesis):
    """The closed-form slave (Chapter 3 + hand mass) replaying case 2 gives MuJoCo's RMS
    joint error to 1 %: the two models agree in closed loop, not just at rest."""
    tr = thesis["2"][0].result.trace
    mj = rms_joint_error(tr.theta_ref, tr.theta_slave)
    rep = replay(thesis["2"][0].result, "nonlinear")
    cf = rms_joint_error(rep.theta_ref, rep.theta_slave)
    np.testing.assert_allclose(cf, mj, rtol=0.01)


def test_reductions_hold_with_half_the_margin_on_other_curves(other_curve):
    m2, m3, m4 = (other_curve[k][1] for k in ("2", "3", "4"))
    r32 = 1 - _mean_rel(m3) / _mean_rel(m2)
    t32 = 1 - m3["rms_tip_error_mm"] / m2["rms_tip_error_mm"]
    r43 = 1 - _mean_rel(m4) / _mean_rel(m3)
    assert (r32 >= 0.3).all(), r32
    assert (t32 >= 0.3).all(), t32
    assert (r43 >= 0.1).all(), r43
    assert (m2["contact_fraction"] >= 0.8).all() and (m3["contact_fraction"] >= 0.8).all()
    assert (m4["max_tube_escape_mm"] <= 0.0).all()
    for m in (m2, m3, m4):
        assert (m["max_penetration_mm"] < 2.0).all()


def test_same_seed_gives_the_same_numbers_bit_for_bit():
    a = run_cases(["3"], duration=1.0, seeds=(7,))[0].result.trace
    b = run_cases(["3"], duration=1.0, seeds=(7,))[0].result.trace
    for name in ("theta_slave", "tau_slave", "rls_coefficients", "tau_env_slave"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_a_seed_gives_the_same_run_alone_or_in_a_batch():
    """Rows are independent: the physics is bit-identical (mujoco.batch), the draws are per
    seed. numpy's transcendental ufuncs take SIMD paths that depend on the array length, so
    a row may differ in its last bit (seen: 6e-17 rad in the IK after 162 steps); the
    controller's feedback keeps that at the rounding level (seen: 8e-13 rad after 1 s)."""
    alone = run_cases(["3"], duration=1.0, seeds=(2,))[0].result.trace
    batch = run_cases(["3"], duration=1.0, seeds=(0, 2))[0].result.trace
    np.testing.assert_allclose(batch.theta_slave[:, 1], alone.theta_slave[:, 0], rtol=0, atol=1e-10)


def test_run_json_has_the_required_keys(tmp_path):
    out = tmp_path / "run.json"
    assert main(["run", "--case", "3", "--duration", "0.3", "--json", str(out), "--quiet"]) == 0
    case = json.loads(out.read_text())["cases"]["3"]
    for key in (
        "relative_tracking_error",
        "rms_joint_error_rad",
        "rms_tip_error_mm",
        "max_tip_error_mm",
        "contact_fraction",
        "max_torque_ratio",
        "realtime_factor",
        "rls_coefficients",
    ):
        assert key in case, key
    assert len(case["relative_tracking_error"]) == 3
    assert len(case["rms_joint_error_rad"]) == 3
    assert np.shape(case["rls_coefficients"]["per_joint"]) == (3, 4)
