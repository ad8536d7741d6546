"""The trainer's speed and long runs: ``duration`` is how long a run lasts, ``speed`` how
fast the trainer moves (:class:`telehaptic_mj.world.hands.TrainerPlan`).

The plan tests build the intent only (no physics). The long-run tests are shorter proxies
for 600 s (``python scripts/long_runs.py`` runs the full length): 60 s at speed 1 (five
passes, back and forth) against 12 s, and a slow pass (speed 0.1, 110 s a pass) cut short
at 60 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from telehaptic_mj.control.rls import physical_arx
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.engine.loop import TelehapticLoop, simulate
from telehaptic_mj.engine.metrics import tip_error
from telehaptic_mj.errors import OptionError
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.world.curve_files import builtin_curve
from telehaptic_mj.world.hands import PASS_TIME, HandImpedance, TrainerHand, TrainerPlan
from telehaptic_mj.world.trainee import TraineeBehaviour, TraineeHand

H = 0.001
PRESS = 0.005


@pytest.fixture(scope="module")
def spheres():
    return builtin_curve("cubic_spheres")


def _intent(curve, plan: TrainerPlan, press: float = PRESS) -> TrainerHand:
    n = int(round(plan.duration / H))
    return TrainerHand.along_curve(curve, plan, n, H, TIP_RADIUS, press, HandImpedance())


def _thesis_intent(curve, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's trainer, written out: rest 0.5 s, one minimum-jerk pass over the
    whole path in the remaining 11 s of a 12 s run, rest; 5 mm inside the surface."""
    t = np.arange(n_steps) * H
    span = 12.0 - 0.5 - 0.5
    u = (t - 0.5) / span
    uc = np.clip(u, 0.0, 1.0)
    prog = uc**3 * (10.0 + uc * (-15.0 + 6.0 * uc))
    inside = (u > 0.0) & (u < 1.0)
    rate = np.where(inside, 30.0 * u**2 * (1.0 - u) ** 2, 0.0) / span
    pts, tan = curve.point_and_tangent_at(prog * curve.length)
    normal = np.asarray(curve.touch_normal, dtype=float)
    pts = pts + (curve.ride_offset(TIP_RADIUS) - PRESS) * normal
    return pts, tan * (rate * curve.length)[:, None]


def test_the_default_plan_is_the_thesis_trainer_bit_for_bit(spheres) -> None:
    actors = build_actors(case_config("2"))
    target, vel = _thesis_intent(spheres, actors.n_steps)
    assert actors.config.duration == 12.0 and actors.config.speed == 1.0
    assert np.array_equal(actors.trainer.target, target)
    assert np.array_equal(actors.trainer.target_vel, vel)


def test_free_space_uses_the_same_plan_in_the_air(spheres) -> None:
    actors = build_actors(case_config("1", duration=30.0))
    # No surface to press into: the intent rides the path at the tip's ride offset.
    plan = case_config("1", duration=30.0).plan()
    ref = _intent(spheres, plan, press=0.0)
    assert np.array_equal(actors.trainer.target, ref.target)
    assert actors.trainer.leg.max() == 3  # forward, back, forward


def test_back_and_forth_reverses_at_the_ends_of_the_curve_with_the_stated_holds(
    spheres,
) -> None:
    plan = TrainerPlan(duration=50.0, speed=1.0, hold_start=0.5, hold_turn=0.5)
    hand = _intent(spheres, plan)
    t = np.arange(len(hand.target)) * H
    start, end = hand.target[0], hand.target[11500]
    at_start = np.linalg.norm(hand.target - start, axis=1) < 1e-12
    at_end = np.linalg.norm(hand.target - end, axis=1) < 1e-12
    moving = np.linalg.norm(hand.target_vel, axis=1) > 0
    # Rest 0.5 s, pass (11 s), rest 0.5 s at the end, pass back, rest 0.5 s at the start...
    cycle = PASS_TIME + 0.5
    for k, (lo, hi) in enumerate([(0.0, 0.5), (11.5, 12.0), (23.0, 23.5), (34.5, 35.0)]):
        rest = (t >= lo + 1e-9) & (t <= hi - 1e-9)
        assert (at_start if k % 2 == 0 else at_end)[rest].all(), (lo, hi)
        assert not moving[rest].any(), (lo, hi)
        assert np.isclose(hi, 0.5 + k * cycle)
    # It moves between the rests, monotonically along the path, forward then back.
    s = np.cumsum(np.r_[0.0, np.linalg.norm(np.diff(hand.target, axis=0), axis=1)])
    fwd = (t > 0.5 + 1e-9) & (t < 11.5 - 1e-9)
    back = (t > 12.0 + 1e-9) & (t < 23.0 - 1e-9)
    assert moving[fwd].all() and moving[back].all()
    assert (np.einsum("ij,ij->i", hand.target_vel, hand.tangent)[fwd] > 0).all()
    assert (np.einsum("ij,ij->i", hand.target_vel, hand.tangent)[back] < 0).all()
    # The way back retraces the way forward, point for point, mirrored in time.
    i0, n = 12000, 11000
    assert np.allclose(hand.target[i0 : i0 + n + 1], hand.target[500 : 500 + n + 1][::-1],
                       atol=1e-9)
    assert s[11500] == pytest.approx(s[23000] - s[11500], rel=1e-6)
    assert list(np.unique(hand.leg)) == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize("speed", [0.25, 1.0, 2.0, 5.0])
def test_the_trainers_speed_along_the_path_is_speed_times_the_thesiss(spheres, speed) -> None:
    pass_time = PASS_TIME / speed
    plan = TrainerPlan(duration=0.5 + pass_time + 0.2, speed=speed)
    hand = _intent(spheres, plan)
    # The thesis's trainer covers the path in 11 s: mean speed L / 11 s, peak 1.875 times
    # that (minimum jerk).
    thesis_mean = spheres.length / PASS_TIME
    along = np.linalg.norm(hand.target_vel, axis=1)
    moving = along > 0
    assert moving.sum() * H == pytest.approx(pass_time, abs=2 * H)
    assert along[moving].mean() == pytest.approx(speed * thesis_mean, rel=1e-3)
    assert along.max() == pytest.approx(1.875 * speed * thesis_mean, rel=1e-4)
    # And the intent points themselves travel the path's length in that time.
    step = np.linalg.norm(np.diff(hand.target, axis=0), axis=1)
    assert step.sum() == pytest.approx(spheres.length, rel=1e-4)


def test_a_run_shorter_than_a_pass_stops_part_way(spheres) -> None:
    hand = _intent(spheres, TrainerPlan(duration=6.0))
    done = np.linalg.norm(hand.target[-1] - hand.target[0])
    whole = np.linalg.norm(_intent(spheres, TrainerPlan()).target[-1] - hand.target[0])
    assert 0.1 * whole < done < 0.9 * whole
    assert np.linalg.norm(hand.target_vel[-1]) > 0  # still moving when the run ends


def test_pushes_go_across_the_path_on_the_way_back_too() -> None:
    actors = build_actors(case_config("3", duration=40.0, seeds=(0, 1, 2)))
    vel = actors.trainer.target_vel
    push = actors.trainee.push  # (n_steps, n_sim, 3)
    pushing = np.linalg.norm(push, axis=2) > 1e-6
    moving = np.linalg.norm(vel, axis=1) > 1e-6
    back = (actors.trainer.leg % 2 == 0) & (actors.trainer.leg > 0)
    for sim in range(3):
        sel = pushing[:, sim] & moving
        cos = np.einsum("ij,ij->i", push[sel, sim], vel[sel]) / (
            np.linalg.norm(push[sel, sim], axis=1) * np.linalg.norm(vel[sel], axis=1)
        )
        assert np.abs(cos).max() < 1e-9
    assert (pushing & (back & moving)[:, None]).any()


@pytest.mark.parametrize(
    "bad", [{"speed": 0.0}, {"speed": -1.0}, {"speed": float("nan")}, {"speed": 11.0},
            {"hold": -0.1}, {"turn_hold": float("inf")}]
)
def test_a_bad_speed_or_hold_is_refused_by_name(bad: dict) -> None:
    name = next(iter(bad))
    with pytest.raises(OptionError, match=f"^{name} must"):
        RunConfig(**bad)


# --- long runs -----------------------------------------------------------------------------

SEEDS = (0, 1, 2)
NO_PUSH = TraineeBehaviour(push_rate=0.0)


def _max_tip_error(case: str, **overrides: object) -> np.ndarray:
    """Largest tip error per seed [m], (n_seeds,)."""
    result = simulate(case_config(case, seeds=SEEDS, **overrides))
    assert result.failure is None
    return tip_error(result.trace.tip_master, result.trace.tip_slave).max(axis=0)


@pytest.mark.parametrize("case", ["2", "3"])
def test_five_passes_back_and_forth_keep_the_largest_tip_error_within_2x_of_one(case) -> None:
    # The trainee wanders but does not push (see the next test): what is left is the
    # trainer's motion, the turns, the contact and the filters over a long run.
    short = _max_tip_error(case, behaviour=NO_PUSH)
    long = _max_tip_error(case, duration=60.0, behaviour=NO_PUSH)
    assert (long <= 2.0 * short).all(), (long / short)


def test_five_passes_with_the_trainees_pushes_keep_the_largest_tip_error_within_2x() -> None:
    short = _max_tip_error("3")
    long = _max_tip_error("3", duration=60.0)
    assert (long <= 2.0 * short).all(), (long / short)


def test_the_trainees_pushes_never_exceed_their_stated_peak() -> None:
    behaviour = TraineeBehaviour()
    n = 600_000
    across = np.tile([1.0, 0.0, 0.0], (n, 1))
    hand = TraineeHand.draw(np.random.default_rng(0), n, 1, H, behaviour, HandImpedance(),
                            across)
    assert np.linalg.norm(hand.push, axis=2).max() <= behaviour.push_force * (1 + 1e-12)


def test_a_slow_pass_keeps_the_estimator_bounded_and_the_trainee_near_the_path() -> None:
    # Speed 0.1: 110 s a pass, cut short at 60 s; the intent moves at a tenth of the
    # thesis's speed, poor excitation for the filters.
    config = case_config("3", duration=60.0, speed=0.1, seeds=SEEDS)
    actors = build_actors(config)
    result = TelehapticLoop(actors).run()
    assert result.failure is None
    # trace(P) never exceeds the wind-up guard, the trace of P(0) = 1e4 I: the largest
    # over the run, as the compiled step keeps it per simulation and joint (0 before the
    # first step, so reaching P(0)'s trace shows the step kept it).
    trace_p = result.covariance_trace_max
    assert trace_p.shape == (len(SEEDS), 3)
    assert (trace_p >= 4 * config.rls.p0 * (1 - 1e-9)).all()
    assert trace_p.max() <= config.rls.p_max * (1 + 1e-9)
    # The coefficients: test_a_slow_pass_keeps_the_coefficients_near_the_prior.
    # The trainee does not drift: the wander is as wide at the end as at the start, and the
    # slave keeps to the master as well in the last quarter as in the first.
    wander = actors.trainee.wander
    q = actors.n_steps // 4
    for part in (wander[:q], wander[-q:]):
        assert part.std() == pytest.approx(config.behaviour.wander_std, rel=0.25)
    err = tip_error(result.trace.tip_master, result.trace.tip_slave)
    first, last = np.percentile(err[:q], 90, axis=0), np.percentile(err[-q:], 90, axis=0)
    assert (last <= 2.0 * first).all(), (last, first)


def _call(argv: list[str]) -> int:
    """``telehaptic`` with ``argv``: its exit code (argparse's errors exit)."""
    from telehaptic_mj.cli import main

    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.parametrize("command", ["run", "report", "sweep", "bench"])
def test_every_command_with_a_duration_takes_a_speed_and_refuses_a_bad_one(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    extra = {"run": ["--case", "1"], "report": ["--out", "unused"], "sweep": ["--out", "x.csv"],
             "bench": []}[command]
    assert _call([command, *extra, "--speed", "0"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--speed" in err
    assert _call([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--duration" in text and "how long" in text and "how fast the trainer moves" in text


def test_a_sweep_takes_the_speed_once(capsys: pytest.CaptureFixture[str]) -> None:
    assert _call(["sweep", "--speed", "2", "--param", "speed=1,2", "--out", "x.csv"]) == 2
    assert "speed once" in capsys.readouterr().err


def test_a_slow_pass_leaves_the_guarded_filters_physical() -> None:
    """Speed 0.1 for 60 s, poor excitation: case 3g's filters (case 3's, kept physical)
    end on every seed and joint with poles within the unit circle and a static gain of the
    prior's sign, b1 within the projection's decade, as the kernel that runs reports."""
    config = case_config("3g", duration=60.0, speed=0.1, seeds=SEEDS)
    actors = build_actors(config)
    result = TelehapticLoop(actors).run()
    assert result.failure is None
    est = result.estimator
    th = est["theta_end"]
    assert all(physical_arx(*th[s, j]) for s in range(len(SEEDS)) for j in range(3)), th
    ratio = th[..., 2] / actors.rls_prior()[..., 2]
    assert ratio.min() >= 0.1 - 1e-9 and ratio.max() <= 10.0 + 1e-9
    np.testing.assert_array_equal(est["theta0"], actors.rls_prior())
