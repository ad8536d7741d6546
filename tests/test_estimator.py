"""What the RLS filters do, as the kernel that runs counts it: updates kept and undone,
the largest move from the prior, and whether the identified model stays physical (a stable
plant, the static gain of the prior's sign) on a 120 s run."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from telehaptic_mj.control.compensators import RLSCompensation, RLSSettings
from telehaptic_mj.control.rls import POLE_RADIUS, joint_arx_prior, physical_arx
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import GUARDED, case_config
from telehaptic_mj.experiments.experiment import estimator_dict

H = 0.001
INERTIA = np.array([2e-3, 3e-3, 1e-3])  # kg m^2, the order of the slave's joints
SEEDS = (0, 1, 2)


def _steps(comp: RLSCompensation, errors: np.ndarray, tau_servo: np.ndarray) -> list[np.ndarray]:
    """Step ``comp`` through ``errors`` (n, n_sim, 3); theta after each step."""
    seen = []
    zero = np.zeros_like(tau_servo)
    for e in errors:
        tau = comp.update(e, zero, tau_servo).copy()
        comp.applied(tau, tau_servo)
        seen.append(comp.coefficients().copy())
    return seen


def _oracle_physical(a1: float, a2: float, b1: float, b2: float) -> bool:
    """numpy's roots of z^2 + a1 z + a2, an independent check of the Jury test."""
    return bool(np.abs(np.roots([1.0, a1, a2])).max() <= POLE_RADIUS and b1 + b2 < 0.0)


def test_the_physical_test_agrees_with_the_roots_of_the_model_polynomial() -> None:
    rng = np.random.default_rng(3)
    # Around the double integrator [-2, 1] (where the models live) and far from it.
    a = np.concatenate([rng.normal([-2.0, 1.0], 0.05, (4000, 2)),
                        rng.uniform(-2.5, 2.5, (4000, 2))])
    b = rng.normal(-1e-5, 2e-5, (8000, 2))
    agree = [physical_arx(*a[i], *b[i]) == _oracle_physical(*a[i], *b[i]) for i in range(8000)]
    # Exact ties at the boundary aside (the roots' rounding), the two agree everywhere.
    assert np.mean(agree) > 0.999
    assert physical_arx(-2.0, 1.0, -1e-5, 0.0)  # the prior, poles at 1
    damped = np.exp(-H * 5.0)
    assert physical_arx(-(1.0 + damped), damped, -1e-5, 0.0)
    assert not physical_arx(-2.08, 1.08, -1e-5, 0.0)  # a pole at 1.08
    assert not physical_arx(-2.0, 1.0, -1e-5, 2e-5)  # static gain of the wrong sign


def test_the_kernel_counts_every_update_and_none_when_the_filters_are_frozen() -> None:
    prior = np.broadcast_to(joint_arx_prior(INERTIA, H), (2, 3, 4))
    rng = np.random.default_rng(0)
    errors = rng.normal(0.0, 1e-4, (60, 2, 3))
    tau = np.full((2, 3), 0.01)
    live = RLSCompensation(2, RLSSettings(), prior)
    _steps(live, errors, tau)
    act = live.activity()
    # The regressor needs two steps of history: every step from the third updates.
    np.testing.assert_array_equal(act["updates"], np.full((2, 3), 58))
    assert (act["move_max"] > 0).all()
    frozen = RLSCompensation(2, RLSSettings(adapt=False), prior)
    _steps(frozen, errors, tau)
    act = frozen.activity()
    np.testing.assert_array_equal(act["updates"], 0)
    np.testing.assert_array_equal(act["move_max"], 0.0)


def test_the_largest_move_is_the_largest_distance_from_the_prior_over_the_steps() -> None:
    prior = np.broadcast_to(joint_arx_prior(INERTIA, H), (1, 3, 4))
    comp = RLSCompensation(1, RLSSettings(), prior)
    rng = np.random.default_rng(1)
    seen = _steps(comp, rng.normal(0.0, 1e-4, (80, 1, 3)), np.full((1, 3), -0.02))
    expected = np.max([np.abs(th - prior) for th in seen], axis=0)
    np.testing.assert_array_equal(comp.activity()["move_max"], expected)


def _unstable_errors(n: int) -> np.ndarray:
    """An error that grows by 5 % a step: no damped double integrator makes it."""
    return (1e-4 * 1.05 ** np.arange(n))[:, None, None] * np.ones((1, 1, 3))


def test_the_thesis_filter_identifies_an_unstable_model_and_the_guard_undoes_it() -> None:
    prior = np.broadcast_to(joint_arx_prior(INERTIA, H), (1, 3, 4))
    errors, tau = _unstable_errors(40), np.full((1, 3), 0.01)
    plain = RLSCompensation(1, RLSSettings(), prior)
    _steps(plain, errors, tau)
    th = plain.coefficients()[0]
    assert not all(physical_arx(*th[j]) for j in range(3))
    kept = RLSCompensation(1, dataclasses.replace(RLSSettings(), **dict(GUARDED)), prior)
    _steps(kept, errors, tau)
    th, act = kept.coefficients()[0], kept.activity()
    assert all(physical_arx(*th[j]) for j in range(3))
    assert (act["rejected"] > 0).all()
    np.testing.assert_array_equal(act["updates"] + act["rejected"], 38)


def test_the_start_covariance_is_the_priors_spread_over_the_noise() -> None:
    prior = np.broadcast_to(joint_arx_prior(INERTIA, H), (1, 3, 4))
    s = dataclasses.replace(RLSSettings(), **dict(GUARDED))
    comp = RLSCompensation(1, s, prior)
    sd_a, sd_b = s.start_sd
    b1 = prior[0, :, 2]
    expected = np.zeros((3, 4, 4))
    for j in range(3):
        expected[j] = np.diag([sd_a, sd_a, sd_b * b1[j], sd_b * b1[j]]) ** 2 / s.noise_sd**2
    np.testing.assert_allclose(comp.rls.P[0], expected, rtol=1e-15)


@pytest.fixture(scope="module")
def long_runs() -> dict[str, dict]:
    """Cases 3 and 3g for 120 s at speed 1 (ten passes), seeds 0-2: their estimators."""
    out = {}
    for key in ("3", "3g"):
        result = simulate(case_config(key, duration=120.0, seeds=SEEDS), bounded=True)
        assert result.failure is None
        out[key] = estimator_dict(result.estimator)
    return out


def test_over_120_s_the_thesis_filters_jump_to_a_model_that_is_not_physical(long_runs) -> None:
    """The rare updates of case 3 (P still at 1e4 I when they come) leave, on some seed, a
    pole outside the unit circle or a static gain of the wrong sign: the runaway case 3g
    is built against (what this asserts fails the day case 3 stops running away)."""
    e = long_runs["3"]
    assert not all(all(row) for row in e["physical_end"]), e["physical_end"]
    assert max(max(row) for row in e["largest_move_from_prior"]["b1_over_prior_b1"]) > 1.0


def test_over_120_s_the_guarded_filters_update_and_stay_physical(long_runs) -> None:
    """Case 3g's filters do update (this fails with the filters frozen) and every model
    they end on is physical, b1 within the projection's decade (fails on a runaway)."""
    e = long_runs["3g"]
    assert sum(map(sum, e["updates"])) > 0, e["updates"]
    assert sum(map(sum, e["updates_undone"])) > 0, e["updates_undone"]
    assert all(all(row) for row in e["physical_end"]), e["physical_end"]
    assert max(map(max, e["largest_pole_end"])) <= POLE_RADIUS
    # No forgetting: P only shrinks, so trace(P) never exceeds its start.
    start = build_actors(case_config("3g", seeds=SEEDS)).make_controller().compensator
    np.testing.assert_allclose(e["trace_p_max"], start.covariance_trace(), rtol=1e-12)
    assert (np.array(e["trace_p_end"]) <= start.covariance_trace() * (1 + 1e-12)).all()
    assert max(map(max, e["largest_move_from_prior"]["b1_over_prior_b1"])) <= 9.0 + 1e-9
