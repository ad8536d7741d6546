"""The trainee's felt stiffness in the link's delay sweep: the one-process probe at zero
delay, and what a bilateral coupling makes of it across a long delay."""

from __future__ import annotations

import numpy as np

from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.experiments.probe import DIRECTIONS, probe_stiffness
from telehaptic_mj.net.sweep import delay_sweep


def test_sweep_felt_stiffness_is_the_probes_at_zero_delay_and_not_a_wave_links_at_1s() -> None:
    # The reference is the project's probe in one scene and one loop. The sweep's rows go
    # through the sweep's channel (+-20 % jitter, 5 % loss in bursts of 4): at zero delay
    # the jitter is zero and the master is held at rest, so a lost packet leaves the
    # position link's slave the same constant reference and the fit must agree to the
    # rounding of two scenes against one (~1e-10 relative); 1e-6 still catches any change
    # of timing, pulse, fit or a reference that moves.
    cfg = case_config("3", duration=0.3, compensation="none")
    ref = probe_stiffness(cfg, stiff_hand=False).rendered_stiffness_n_per_mm
    rows = delay_sweep(cfg, ("position", "wave"), (0.0, 1.0))
    by = {(r["coupling"], r["round_trip_s"]): r for r in rows}
    pos0 = by[("position", 0.0)]
    assert pos0["felt_failure"] is None
    for k, v in ref.items():
        assert abs(pos0["felt_n_per_mm"][k] - v) <= 1e-6 * abs(v), k
    assert pos0["felt_mean_n_per_mm"] == np.mean([pos0["felt_n_per_mm"][k] for k in DIRECTIONS])
    assert abs(pos0["felt_min_n_per_mm"] - min(ref.values())) <= 1e-6 * min(ref.values())
    # Wave variables at 1 s round trip: the slave's reference moves with the wave the push
    # sends (impedance b = 10 N s/m, a damper, not a spring), and what the trainer's side
    # sends back arrives only after the round trip, past the probe's 0.5 s hold: the
    # fitted spring is near zero, far from the servo's ~0.8 N/mm. 5 % of the probe's
    # softest direction is a margin over the fit's noise (a few 1e-3 N/mm).
    wave1 = by[("wave", 1.0)]
    assert wave1["felt_failure"] is None
    for k in ref:
        assert abs(wave1["felt_n_per_mm"][k]) < 0.05 * min(ref.values()), k
    # The unilateral link across the same delay feels its servo: within 5 % of the probe's
    # (its reference is the held master's tip a round trip late, not quite constant;
    # measured within 1 %).
    pos1 = by[("position", 1.0)]
    for k, v in ref.items():
        assert abs(pos1["felt_n_per_mm"][k] - v) <= 0.05 * v, k


def test_sweep_skips_the_felt_stiffness_when_told() -> None:
    cfg = case_config("3", duration=0.2, compensation="none")
    (row,) = delay_sweep(cfg, ("position",), (0.0,), felt=False)
    assert "felt_mean_n_per_mm" not in row
