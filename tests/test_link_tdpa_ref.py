"""The reference-energy TDPA coupling (``tdpa-ref``): its gain follows the energy reserve,
its controller never gives out more than came in, and at 1 s round trip with jitter and
loss its slave holds no limit cycle where the plain TDPA's does."""

from __future__ import annotations

import numpy as np
import pytest

from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.metrics import limit_cycle_time
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings, ReserveGain
from telehaptic_mj.net.lockstep import run_lockstep

H = 1e-3


def test_reserve_gain_rises_with_its_time_constant_and_falls_to_the_reserve_at_once() -> None:
    # Closed form of a first-order rise from 0 toward 1: 1 - exp(-t / rise). The discrete
    # filter's pole exp(-h / rise) makes it exact at the steps (rounding only: 1e-12).
    rise, e_ref = 0.1, 1e-4
    gain = ReserveGain(1, H, e_ref, rise)
    f = np.array([[1.0, 0.0, 0.0]])
    v = np.zeros((1, 3))  # no output: the hard controller stays out of it
    big = np.array([1.0])  # a reserve far above e_ref: the target is 1
    n = 100
    for _ in range(n):
        out = gain.apply(f, v, np.zeros(1), big, H)
    assert abs(gain.g[0] - (1.0 - np.exp(-n * H / rise))) < 1e-12
    np.testing.assert_allclose(out, gain.g[0] * f, rtol=0, atol=1e-15)
    # The reserve drops to a quarter of e_ref: the gain follows within the same step.
    gain.apply(f, v, np.zeros(1), np.array([0.25 * e_ref]), H)
    assert gain.g[0] == pytest.approx(0.25, abs=1e-15)


def test_reserve_gain_never_lets_a_port_give_out_more_than_came_in() -> None:
    # Random forces, velocities (up to 1 m/s: output powers far beyond what the gain alone
    # bounds, so the hard controller behind it must act) and a budget that grows in random
    # steps: the cumulative output may never exceed the budget. 1e-15 J: rounding.
    rng = np.random.default_rng(7)
    n = 64
    gain = ReserveGain(n, H, 1e-4, 0.1)
    e_out = np.zeros(n)
    budget = np.zeros(n)
    for _ in range(3000):
        budget += rng.exponential(2e-6, n) * (rng.random(n) < 0.5)
        f = rng.normal(0.0, 2.0, (n, 3))
        v = rng.normal(0.0, 0.3, (n, 3))
        f2 = gain.apply(f, v, e_out, budget, H)
        e_out += H * np.maximum(np.einsum("ij,ij->i", f2, v), 0.0)
        assert np.all(e_out <= budget + 1e-15)
    assert e_out.sum() > 0.1 * budget.sum()  # it does pass energy on, not just block it


def _run(coupling: str):
    cfg = case_config("3", duration=3.0, compensation="none")
    ch = ChannelModel(delay=0.5, jitter=0.2, loss=0.05, burst=4.0)
    return run_lockstep(cfg, LinkSettings(coupling=coupling, playout=0.6), ch, ch)


def test_reference_energy_tdpa_is_passive_and_holds_no_limit_cycle_at_1s_round_trip() -> None:
    # 1 s round trip, +-20 % jitter, 5 % loss in bursts of 4, the sweep's jitter buffer.
    # The plain TDPA on the same run is the control: its controller's switching swings
    # the slave's torque past the cases' limit-cycle threshold; tdpa-ref's must not.
    # Energy tolerance 1e-9 J: floating-point rounding over 3000 steps of ~1e-5 J.
    plain, ref = _run("tdpa"), _run("tdpa-ref")
    lim = PHANTOM_15.torque_limit_array
    lc_plain = limit_cycle_time(plain.trace.tau_slave, lim, H)[0]
    lc_ref = limit_cycle_time(ref.trace.tau_slave, lim, H)[0]
    assert np.isfinite(lc_plain), "the control run should cycle"
    assert ref.failure is None
    assert np.isnan(lc_ref), lc_ref
    e = ref.trace.energy()
    assert e.min() >= -1e-9, e.min()
    assert ref.trace.e_master_in[-1, 0] > 0.0  # the trainer did put energy in
    assert ref.trace.e_slave_out[-1, 0] > 0.0  # and the slave was driven with it
