"""The released-stylus check: with nobody holding the stylus, does the slave's controller
rest within two encoder counts, with the joints' friction and without it?"""

from __future__ import annotations

import json

import numpy as np
import pytest

from telehaptic_mj.errors import OptionError
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.experiments.released import RELEASED_COUNTS, released_check

ONE = {"+x": (1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0)}


@pytest.mark.parametrize("case", ["2", "3"])
def test_the_thesis_coupling_and_case_3_rest_when_released_with_friction(case):
    check = released_check(case_config(case), friction=True, directions=ONE)
    assert check.failure is None
    assert max(check.amplitude_last.values()) <= RELEASED_COUNTS * check.resolution
    assert check.limit_cycle_free


def test_the_budget_pd_buzzes_when_released_even_with_friction():
    """3pd (Kp at 0.9 K_max L^2, Kd doubled) without the hand's 0.554 kg and 6.45 N s/m
    keeps oscillating by tenths of a millimetre: the check fails it."""
    check = released_check(case_config("3pd"), friction=True, directions=ONE)
    assert not check.limit_cycle_free
    assert min(check.rms_last.values()) > 5 * check.resolution


def test_without_friction_the_thesis_coupling_buzzes_when_released():
    """The honest shortfall: case 2's default coupling, on the realistic chain with no hand
    and no friction, limit-cycles (tenths of a mm): the device's friction is what holds it."""
    check = released_check(case_config("2"), friction=False, directions=ONE)
    assert not check.limit_cycle_free
    assert min(check.rms_last.values()) > 5 * check.resolution


def test_the_released_check_is_json_ready_and_refuses_a_short_rest():
    check = released_check(case_config("2"), directions={"+z": (0.0, 0.0, 1.0)})
    d = json.loads(json.dumps(check.to_dict()))
    assert d["limit_cycle_free"] is True and d["bound_counts"] == RELEASED_COUNTS
    assert np.isfinite(d["amplitude_last_second_mm"]["+z"])
    with pytest.raises(OptionError, match="rest"):
        released_check(case_config("2"), rest=0.5)
