"""The master's model of the slave across the delay (a Smith predictor): its force against
the real slave's, the coefficients it gets from the slave's RLS, and passivity kept."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.experiments.probe import ProbeHand
from telehaptic_mj.net import lockstep
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import Inbox, LinkSettings
from telehaptic_mj.net.lockstep import run_lockstep
from telehaptic_mj.net.predict import SlavePredictor
from telehaptic_mj.net.side import MasterSide, SlaveSide

EXE = [sys.executable, "-m", "telehaptic_mj"]


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=-1))))


def test_the_masters_model_predicts_a_free_slaves_force_better_than_the_delayed_force() -> None:
    # The reference is the real slave: MuJoCo's PHANToM 1.5 with its sensing chain,
    # friction and DAC, following the master's sensed tip through a perfect link, with no
    # trainee force (a probe hand of zero push), so all it does is the servo's tracking,
    # what the model is of. The model is driven by the same sensed master tip; across a
    # round trip of D steps the Smith estimate F^(i) + F_s(i - D) - F^(i - D) of the
    # slave's force must beat the force D steps old that the master otherwise feels.
    cfg = case_config("3", duration=3.0, compensation="none")
    s = LinkSettings(coupling="position")
    act = build_actors(cfg)
    act.trainee = ProbeHand(np.zeros((act.n_steps, 1, 3)), act.start)
    tr = run_lockstep(cfg, s, actors=act).trace
    model = SlavePredictor(build_actors(cfg), s)
    inbox = Inbox(1, act.start)  # nothing received: the model alone, no correction
    for i in range(tr.steps_done):
        model.feedback(tr.x_master_sent[i], inbox)
    assert np.all(model.correction == 0.0)
    f_hat, f_s = model.force_hist[: tr.steps_done], tr.force_slave
    for d in (100, 1000):
        smith = f_hat[d:] + f_s[:-d] - f_hat[:-d]
        assert _rms(smith - f_s[d:]) < 0.9 * _rms(f_s[:-d] - f_s[d:]), d


def test_the_bracket_is_zero_when_the_slave_is_the_model() -> None:
    # Smith's identity: if the slave's packets carry exactly what the model said of those
    # steps, the master feels the model's force of now, F_fb = F^.
    cfg = case_config("3", duration=0.4, compensation="none")
    act = build_actors(cfg)
    s = LinkSettings(coupling="position-force", playout=0.012)
    model = SlavePredictor(act, s)
    inbox = Inbox(1, act.start)
    x = act.start + 0.004 * np.sin(np.arange(act.n_steps) * 1e-3 * 2 * np.pi)[:, None]
    lag = 12 + 30  # the playout and a backward delay
    for i in range(act.n_steps):
        k = i - 30
        if k >= 0:
            inbox.seq[:] = k
            inbox.f[:] = model.force_hist[k - 12] if k >= 12 else 0.0
        fb = model.feedback(x[i][None, :], inbox)
        if i > lag:
            assert np.array_equal(fb, model.force_hist[i]), i
    assert np.abs(model.force_hist[: act.n_steps]).max() > 0.01  # it did push


def test_with_rls_on_the_master_predicts_with_the_slaves_coefficients(monkeypatch) -> None:
    # The slave sends its filters' coefficients, joint seq mod 3 per packet; at the end of
    # a perfect-link run the master's model holds, for each joint, those of the last packet
    # of that joint it got (sent at the run's last three steps but one), bit for bit - if
    # its servo loop is stable with them (loop_radius < 1); if not, not those.
    from telehaptic_mj.net.predict import loop_radius

    sides: dict[str, object] = {}
    sent: list[np.ndarray] = []

    class M(MasterSide):
        def __init__(self, *a, **k) -> None:
            super().__init__(*a, **k)
            sides["master"] = self

    class S(SlaveSide):
        def compute(self, step: int) -> None:
            super().compute(step)
            sent.append(self.controller.compensator.coefficients().copy())

    monkeypatch.setattr(lockstep, "MasterSide", M)
    monkeypatch.setattr(lockstep, "SlaveSide", S)
    # Case 3's filters never leave their prior (their dead zone of two encoder counts holds
    # them); without the dead zone they adapt, and the coefficients sent must be theirs.
    cfg = case_config("3", duration=0.5, compensation="rls")
    cfg = dataclasses.replace(cfg, rls=dataclasses.replace(cfg.rls, dead_zone=0.0))
    res = run_lockstep(cfg, LinkSettings(coupling="tdpa", predict="model"))
    assert res.failure is None
    model = sides["master"].coupling.predictor
    n = res.trace.steps_done
    for k in (n - 2, n - 3, n - 4):
        j = k % 3
        stable = loop_radius(sent[k][:, j], model.kp[:, j], model.kd[:, j], model.alpha,
                             model.h)[0] < 1.0
        assert np.array_equal(model.coef[:, j], sent[k][:, j]) == stable, k
    # The model took sets of the slave's identified ones, not only its prior.
    assert res.predictor["accepted"][0] > 0
    assert not np.array_equal(model.coef, build_actors(cfg).rls_prior())


def test_tdpa_with_prediction_stays_passive_at_1s_round_trip() -> None:
    # The prediction changes the force the master is told to feel; the observers book the
    # real port flows and the controllers limit each port to the energy the other
    # reported, so the link's energy may not go below zero (1e-9 J: rounding over a few
    # thousand steps of ~1e-4 J) - and the prediction did change what the master felt.
    cfg = case_config("3", duration=2.5, compensation="none")
    ch = ChannelModel(delay=0.5, jitter=0.2, loss=0.05, burst=4.0)
    runs = {p: run_lockstep(cfg, LinkSettings(coupling="tdpa", playout=0.6, predict=p), ch, ch)
            for p in ("none", "model")}
    res = runs["model"]
    assert res.failure is None
    assert res.trace.energy().min() >= -1e-9
    assert res.trace.e_master_in[-1, 0] > 0.0
    assert not np.array_equal(res.trace.force_master, runs["none"].trace.force_master)
    # The same channel for both: the slave accepted the same packets.
    assert res.counts_slave[0] == runs["none"].counts_slave[0]


@pytest.mark.parametrize("argv, needle", [
    (["link", "run", "--coupling", "wave", "--predict", "model"], "--predict"),
    (["link", "run", "--coupling", "tdpa", "--predict", "model", "--delay", "100",
      "--no-jitter-buffer"], "jitter buffer"),
    (["link", "sweep", "--couplings", "position,wave", "--predict", "model"], "--predict"),
    (["link", "sweep", "--predict", "none,guess"], "--predict"),
])
def test_a_prediction_that_cannot_apply_is_refused_in_one_line(argv: list[str],
                                                                needle: str) -> None:
    p = subprocess.run(EXE + argv, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines and needle in lines[-1] and "Traceback" not in p.stderr


def test_loop_radius_is_the_models_own_rate_of_decay_and_unstable_sets_are_refused() -> None:
    # The reference for loop_radius is the predictor itself: its joints, pushed off a
    # reference held still, decay (or grow) by the loop's spectral radius per step. The
    # envelope over a 50-step window, 200 steps apart, gives r^200 (late enough for the
    # slowest mode to lead, early enough to stay far above rounding: r ~ 0.97 leaves
    # ~1e-4 of the push); 5e-3 on r is the window's share of an oscillation's envelope.
    from telehaptic_mj.net.predict import loop_radius

    cfg = case_config("3", duration=2.5, compensation="rls")
    act = build_actors(cfg)
    model = SlavePredictor(act, LinkSettings(coupling="tdpa", predict="model"))
    inbox = Inbox(1, act.start)
    x0 = act.start[None, :].copy()
    model.theta += 2e-4  # rad, far below the torque limits' reach
    model.theta_prev += 2e-4
    err = []
    for _ in range(400):
        model.feedback(x0, inbox)
        err.append(np.abs(model.theta - model.theta_ref)[0])
    err = np.array(err)
    rate = (err[350:400].max(axis=0) / err[150:200].max(axis=0)) ** (1 / 200)
    r = loop_radius(model.coef[0], model.kp[0], model.kd[0], model.alpha, model.h)
    assert np.all(r < 1.0)
    assert np.allclose(rate, r, atol=5e-3), (rate, r)
    # A set the slave's filters reached under a delayed link (b2 a hundred times b1, a2
    # above one): its loop runs away, and the model keeps the joint's last set.
    bad = np.array([-1.982, 1.01518, -2.2015e-4, 3.0954e-3])
    assert loop_radius(bad[None], model.kp[0, :1], model.kd[0, :1], model.alpha,
                       model.h)[0] > 1.0
    before = model.coef.copy()
    inbox.seq[:] = 3  # joint 0
    inbox.w[:] = bad[:3]
    inbox.e_wave[:] = bad[3]
    f = model.feedback(x0, inbox)
    assert np.array_equal(model.coef, before) and model.rejected[0] == 1
    assert np.all(np.isfinite(f))
    # A model that runs off all the same (here: pushed 0.5 rad away) goes back on its
    # reference, with the prior, in the same step.
    model.theta[0, 1] += 0.5
    model.coef[0, 2, 3] = 1.0
    model.feedback(x0, inbox)
    assert model.resets[0] == 1
    assert np.array_equal(model.theta, model.theta_ref)
    assert np.array_equal(model.coef, model.prior)
