"""The stiffness probe: it measures what it claims, and case 2's coupling stays in budget.

Each probe is one batch of six simulations (one per direction) of about 1.3 s (the
stiffness probe) or 2.5 s (the stiff-hand check).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from telehaptic_mj.control.coupling import CouplingGains
from telehaptic_mj.control.sensing import Sensing
from telehaptic_mj.devices.params import PHANTOM_15, PHANTOM_DESKTOP
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.experiments.probe import (
    DIRECTIONS,
    STABLE_RATIO,
    ProbeHand,
    _pulsed_run,
    _unit_directions,
    closed_form_stiffness,
    probe_stiffness,
    raised_cosine_pulse,
    stiff_hand_check,
)

KNOWN_KP = (20.0, 60.0, 25.0)
"""Unequal joint stiffnesses [N m/rad], so that each direction sees a different mix."""


@pytest.fixture(scope="module")
def case2():
    """The probe of case 2's coupling, default gains, with the stiff-hand check."""
    return probe_stiffness(case_config("2"))


def test_device_stiffness_budget_is_the_thesis_1_86_n_per_mm():
    assert PHANTOM_15.max_stiffness == pytest.approx(1860.0)
    assert PHANTOM_DESKTOP.max_stiffness == pytest.approx(1860.0)


def test_pulse_rises_holds_and_falls_as_raised_cosines():
    h = 0.001
    p = raised_cosine_pulse(1000, h, start=0.1, rise=0.08, hold=0.2, fall=0.05)
    t = np.arange(1000) * h
    assert np.all(p[t < 0.1] == 0.0)
    assert np.allclose(p[(t >= 0.18) & (t <= 0.38)], 1.0)
    assert np.all(p[t >= 0.43 + h] == 0.0)
    assert p[140] == pytest.approx(0.5, abs=1e-9)  # half-way up, t = 0.14 s
    assert np.abs(np.diff(p)).max() < np.pi / 2 * h / 0.05 + 1e-12  # no step anywhere


def test_probe_hand_is_a_force_source_plus_its_spring_damper():
    push = np.zeros((3, 2, 3))
    push[1, :, 0] = 0.7
    hand = ProbeHand(push, np.array([0.0, 0.01, 0.0]), stiffness=100.0, damping=2.0)
    x = np.array([[0.0, 0.01, 0.0], [0.001, 0.01, 0.0]])
    v = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    out = np.empty((2, 3))
    hand.force(1, x, v, np.zeros((2, 3)), out)
    assert np.allclose(out, [[0.7, 0.0, 0.0], [0.7 - 0.1, 0.0, -1.0]])


def test_master_is_held_and_the_slave_rests_at_the_start_before_the_pulse():
    dirs = _unit_directions({"+x": (1.0, 0.0, 0.0)})
    # Exact sensing: with the realistic chain the master's rounded gravity torque and its
    # friction let it settle micrometres away.
    config = case_config("2", sensing=Sensing("ideal"))
    actors, res = _pulsed_run(config, dirs, 1.0, 0.075, 0.2, 0.075, 0.3, 0.1)
    tr = res.trace
    assert np.abs(tr.tip_master - actors.start).max() < 1e-6
    assert np.abs(tr.tip_slave[:300] - actors.start).max() < 1e-6


def test_probe_recovers_the_closed_form_tip_stiffness_of_a_known_pd_coupling():
    # The fit's model, k s + b s' + m s'' + c along d, takes up the coupling's damping
    # and the hand's and device's mass; what it leaves is the projection of three coupled
    # degrees of freedom onto one direction and the Jacobian's change over the ~1 mm
    # displacement (1 mm over a ~0.2 m lever): each well under 1 %, hence 2 %. The static
    # stiffness F / s has only the second, hence 0.5 %. Exact sensing and no friction:
    # the method is checked against the closed form, not the device.
    config = case_config("2", gains=CouplingGains(kp=KNOWN_KP, kd=(1.2, 1.2, 0.9)),
                         sensing=Sensing("ideal"))
    result = probe_stiffness(config, stiff_hand=False)
    expected = closed_form_stiffness(config)
    assert result.failure is None and result.max_saturated_fraction == 0.0
    for key in DIRECTIONS:
        k_mm = 1e-3 * expected[key]
        assert result.rendered_stiffness_n_per_mm[key] == pytest.approx(k_mm, rel=0.02), key
        assert result.static_stiffness_n_per_mm[key] == pytest.approx(k_mm, rel=0.005), key


def test_unequal_joint_stiffness_renders_unequal_tip_stiffness():
    # The closed form's directions differ by a factor ~3 for KNOWN_KP: the fit must see it.
    config = case_config("2", gains=CouplingGains(kp=KNOWN_KP, kd=(1.2, 1.2, 0.9)))
    k = probe_stiffness(config, stiff_hand=False).rendered_stiffness_n_per_mm
    assert k["+y"] > 2.5 * k["+x"]


def test_case2_coupling_renders_less_than_the_device_budget_in_every_direction(case2):
    assert case2.failure is None
    for key, k in case2.rendered_stiffness_n_per_mm.items():
        assert 0.0 < k < case2.device_max_stiffness_n_per_mm, key
    assert case2.within_budget


def test_case2_probe_of_one_newton_does_not_saturate(case2):
    assert case2.max_saturated_fraction == 0.0


def test_case2_pd_coupling_gives_little_back_during_the_hold(case2):
    # No integral action: the tip stays where the force put it, give or take the PD's
    # overshoot (a damping ratio ~0.7 overshoots by a few percent).
    for key, drift in case2.hold_drift.items():
        assert abs(drift) < 0.15, key
        assert case2.displacement_steady[key] > 0.5e-3, key  # ~1 mm for 1 N at ~1 N/mm


def test_doubled_gains_exceed_the_budget_in_some_direction():
    # Exact sensing: the fit's friction-free model reads a Coulomb-damped push low.
    config = case_config("2", gains=CouplingGains(kp=(80.0, 80.0, 60.0), kd=(1.2, 1.2, 0.9)),
                         sensing=Sensing("ideal"))
    result = probe_stiffness(config, stiff_hand=False)
    assert not result.within_budget
    assert result.max_rendered_stiffness_n_per_mm > 1.86


def test_stiff_hand_probe_of_case2_is_stable(case2):
    check = case2.stiff_hand
    assert check is not None and check.failure is None
    # Quiet, or dithering below one encoder count at the tip.
    quiet = check.ratio <= STABLE_RATIO and check.late_peak_ratio <= STABLE_RATIO
    assert quiet or check.amplitude_last < check.resolution
    assert check.stable


def test_stiff_hand_check_flags_a_hand_that_feeds_energy_in():
    # A damper of -60 N s/m outweighs the coupling's ~25-30 N s/m at the tip: the grasp
    # is active, the oscillation grows, and the check must say so.
    check = stiff_hand_check(case_config("2"), {"+x": (1.0, 0.0, 0.0)}, damping=-60.0)
    assert not check.stable


def test_probe_result_is_json_ready(case2):
    d = json.loads(json.dumps(case2.to_dict()))
    assert set(d["rendered_stiffness_n_per_mm"]) == set(DIRECTIONS)
    assert d["device_max_stiffness_n_per_mm"] == pytest.approx(1.86)
    assert d["stiff_hand"]["stable"] is True


@pytest.mark.parametrize("case", ["3", "3pd"])
def test_compensated_controllers_stay_within_the_budget_and_stable_under_a_stiff_hand(case):
    """Case 3's coupling plus its capped RLS correction, and the best fixed PD, on the
    realistic chain: every direction under 1.86 N/mm (the fit and the static F/s), and
    stable when a stiff hand grasps the stylus."""
    result = probe_stiffness(case_config(case))
    assert result.failure is None and result.within_budget, result.rendered_stiffness_n_per_mm
    assert max(result.static_stiffness_n_per_mm.values()) < result.device_max_stiffness_n_per_mm
    assert result.stiff_hand is not None and result.stiff_hand.stable


def test_a_2_n_push_along_y_saturates_the_command_and_the_probe_counts_it():
    """The probe counts saturation on the command before the DAC, as a run does: the
    applied torque is a whole number of 12-bit DAC counts, below the limit, so a count on
    it can never fire. 2 N along +y is above the slave's 1.4 N continuous force: the
    command sits at a joint's limit for most of the hold (ideal sensing gives 0.72)."""
    config = case_config("2")
    dirs = _unit_directions({"+y": (0.0, 1.0, 0.0)})
    _, res = _pulsed_run(config, dirs, 2.0, 0.075, 0.5, 0.075, 0.3, 0.3)
    limit = res.scene.slave.params.torque_limit_array
    assert (np.abs(res.trace.tau_slave) < limit).all()  # the applied torque never reaches it
    cmd_at_limit = (np.abs(res.trace.tau_slave_cmd) >= limit).any(axis=-1).mean()
    result = probe_stiffness(config, {"+y": (0.0, 1.0, 0.0)}, force=2.0, stiff_hand=False)
    assert result.saturated_fraction["+y"] == pytest.approx(cmd_at_limit, abs=1e-3)
    assert result.max_saturated_fraction > 0.5
