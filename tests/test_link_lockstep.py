"""The networked link in lockstep: reproducible, the one-process loop at zero delay, and a
silent peer's force ramped down and back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.lockstep import run_lockstep
from telehaptic_mj.world.scene import build_scene


def test_one_device_scene_holds_only_its_device_and_the_curve() -> None:
    cfg = case_config("3", duration=0.1)
    both = build_scene(cfg.curve)
    for role in ("master", "slave"):
        one = build_scene(cfg.curve, roles=(role,))
        names = {one.model.body(i).name.split("/")[0] for i in range(1, one.model.nbody)}
        assert names == {role}
        assert getattr(one, "slave" if role == "master" else "master") is None
        assert one.curve_geoms.size == both.curve_geoms.size
        assert one.model.nq == both.model.nq // 2


def test_lockstep_runs_are_bit_identical_with_jitter_loss_and_duplicates() -> None:
    cfg = case_config("3", duration=0.6, seeds=(3,))
    ch = ChannelModel(delay=0.05, jitter=0.2, loss=0.05, burst=4.0, duplicate=0.05)
    runs = [run_lockstep(cfg, LinkSettings(coupling="tdpa"), ch, ch) for _ in range(2)]
    a, b = (r.trace for r in runs)
    for key in a.arrays:
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert runs[0].counts_slave[0] == runs[1].counts_slave[0]
    # The channel really did something: losses, duplicates and reordering were dropped.
    c = runs[0].counts_slave[0]
    assert c.duplicate > 0 and c.out_of_order > 0 and c.accepted < 600


def test_a_different_channel_seed_gives_a_different_run() -> None:
    ch = ChannelModel(delay=0.05, jitter=0.2, loss=0.05)
    a = run_lockstep(case_config("3", duration=0.6, seeds=(3,)), LinkSettings(), ch, ch)
    b = run_lockstep(case_config("3", duration=0.6, seeds=(4,)), LinkSettings(), ch, ch)
    assert not np.array_equal(a.trace.tip_slave, b.trace.tip_slave)


def test_zero_delay_position_link_tracks_as_the_one_process_loop_case_3() -> None:
    # The same case 3 (RLS on), once in one scene and one loop, once as two one-device
    # scenes through a perfect channel. Each side reads, computes and applies as the loop
    # does, and the master's packet reaches the slave in the same step, so the only
    # difference is MuJoCo solving each device's constraints in its own model: rounding,
    # ~1e-12 m here. 1e-9 m is a thousand times that and still far below an encoder step
    # (~1e-5 m at the tip).
    cfg = case_config("3", duration=1.5)
    one = simulate(cfg).trace
    link = run_lockstep(cfg, LinkSettings(coupling="position"))
    tr = link.trace
    assert link.failure is None
    assert np.abs(tr.tip_master - one.tip_master).max() < 1e-9
    assert np.abs(tr.tip_slave - one.tip_slave).max() < 1e-9
    assert np.abs(tr.theta_ref - one.theta_ref).max() < 1e-9
    # Torques: the same DAC steps, or one step apart where rounding meets a boundary.
    assert np.abs(tr.tau_slave - one.tau_slave).max() < 1e-4
    assert link.counts_slave[0].accepted == 1500
    assert link.counts_slave[0].dropped() == 0


def test_silent_master_ramps_the_slaves_link_force_to_zero_and_back() -> None:
    cfg = case_config("3", duration=1.6)
    s = LinkSettings(coupling="position", silence=0.1, ramp=0.1)
    res = run_lockstep(cfg, s, master_outage=(0.6, 1.0))
    tr = res.trace
    h = 1e-3
    ramp = tr.ramp_slave[:, 0]
    # Full force until the silence is noticed (0.6 s + 0.1 s), zero once the ramp is done
    # (+ 0.1 s), never a jump larger than one step's share of the ramp.
    assert np.all(ramp[: int(0.7 / h)] == 1.0)
    assert np.all(ramp[int(0.8 / h) + 1 : int(1.0 / h)] == 0.0)
    assert np.abs(np.diff(ramp)).max() <= h / s.ramp + 1e-12
    assert ramp[-1] == 1.0  # resumed
    f = np.linalg.norm(tr.force_slave[:, 0], axis=-1)
    assert f[int(0.81 / h) : int(1.0 / h)].max() == 0.0
    assert f[int(0.5 / h)] > 0.0
    kinds = [(side, ev) for _, side, _, ev in res.events]
    assert ("slave", "silent") in kinds and ("slave", "resumed") in kinds
    silent_at = next(st for st, side, _, ev in res.events if side == "slave" and ev == "silent")
    assert abs(silent_at * h - 0.7) <= 2 * h


@pytest.mark.parametrize("coupling", ["tdpa", "tdpa-ref", "wave"])
def test_passive_couplings_never_generate_energy_at_1s_round_trip(coupling: str) -> None:
    # 1 s round trip, +-20 % uniform jitter, 5 % bursty loss: the energy observers'
    # bookkeeping (both ports, sensed velocities) may not go below zero. The tolerance
    # 1e-9 J is floating-point rounding over a few thousand steps of ~1e-4 J.
    cfg = case_config("3", duration=2.5, compensation="none")
    ch = ChannelModel(delay=0.5, jitter=0.2, loss=0.05, burst=4.0)
    res = run_lockstep(cfg, LinkSettings(coupling=coupling), ch, ch)
    assert res.failure is None
    e = res.trace.energy()
    assert e.min() >= -1e-9, e.min()
    assert res.trace.e_master_in[-1, 0] > 0.0  # the trainer did put energy in


def test_position_force_link_generates_energy_at_1s_round_trip() -> None:
    # The same channel without the passivity controller: the observer sees the link
    # generate energy (what the passivity approach is there to stop).
    cfg = case_config("3", duration=2.5, compensation="none")
    ch = ChannelModel(delay=0.5, jitter=0.2, loss=0.05, burst=4.0)
    res = run_lockstep(cfg, LinkSettings(coupling="position-force"), ch, ch)
    assert res.trace.energy().min() < -1e-3


def test_link_settings_refuse_unknown_couplings() -> None:
    from telehaptic_mj.errors import OptionError

    with pytest.raises(OptionError, match="unknown coupling"):
        LinkSettings(coupling="telepathy")
    with pytest.raises(OptionError, match="ramp"):
        dataclasses.replace(LinkSettings(), ramp=0.0)


def test_felt_stiffness_across_a_perfect_link_is_the_one_process_probes() -> None:
    # The project's probe (one scene, one loop) is the reference: across a perfect channel
    # the position link's slave sees the same constant reference, so the fit must agree to
    # the rounding of two scenes (~1e-11 relative here; 1e-6 leaves room and would still
    # catch any change of timing, pulse or fit).
    from telehaptic_mj.experiments.probe import probe_stiffness
    from telehaptic_mj.net.felt import felt_stiffness

    cfg = case_config("3")
    ref = probe_stiffness(cfg, stiff_hand=False).rendered_stiffness_n_per_mm
    got = felt_stiffness(cfg, LinkSettings(coupling="position"))
    assert got["failure"] is None
    for k, v in ref.items():
        assert abs(got[k] - v) <= 1e-6 * abs(v), k
