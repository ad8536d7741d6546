"""The RLS correction kernel on its own: prediction, weighting, the stiffness cap, the sign
guard and the projection, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from telehaptic_mj.control.compensators import RLSCompensation, RLSSettings
from telehaptic_mj.control.rls import joint_arx_prior

H = 0.001
INERTIA = np.array([2e-3, 3e-3, 1e-3])  # kg m^2, the order of the slave's joints


def _compensator(settings: RLSSettings, k_avail=None, n_sim: int = 1) -> RLSCompensation:
    prior = np.broadcast_to(joint_arx_prior(INERTIA, H), (n_sim, 3, 4))
    return RLSCompensation(n_sim, settings, prior, k_avail=k_avail)


def _run(comp: RLSCompensation, errors: list[np.ndarray], tau_servo: np.ndarray) -> np.ndarray:
    tau_env = np.zeros_like(tau_servo)
    out = None
    for e in errors:
        out = comp.update(e, tau_env, tau_servo).copy()
        comp.applied(out, tau_servo)
    return out


def test_frozen_model_predicts_the_double_integrator_and_corrects_as_weighted_deadbeat():
    """With the model frozen at [-2, 1, b1, 0] and no disturbance term, the first
    correction (no history: e(t-1) = d(t-1) = 0) is -b1 e0/(b1^2 + rho) with
    e0 = 2 e(t) + b1 tau_servo."""
    rho = 1e-9
    comp = _compensator(RLSSettings(adapt=False, disturbance=False, rho=rho))
    e = np.array([[1e-4, -2e-4, 5e-5]])
    tau_servo = np.array([[0.01, -0.02, 0.005]])
    out = _run(comp, [e], tau_servo)
    b1 = -(H**2) / INERTIA
    e0 = 2.0 * e[0] + b1 * tau_servo[0]
    np.testing.assert_allclose(out[0], -b1 * e0 / (b1**2 + rho), rtol=1e-12)


def test_the_cap_holds_the_corrections_gain_within_the_stiffness_available():
    """A deadbeat weighting (rho = 0) would give a gain of 1/|b1| ~ 1e3-3e3 N m/rad; the
    cap raises each joint's weighting so that |tau_c| / |e0| = k_avail."""
    k_avail = np.array([40.0, 20.0, 10.0])
    comp = _compensator(RLSSettings(adapt=False, disturbance=False, rho=0.0), k_avail)
    e = np.array([[1e-4, 1e-4, 1e-4]])
    tau_servo = np.zeros((1, 3))
    out = _run(comp, [e], tau_servo)
    e0 = 2.0 * e[0]
    np.testing.assert_allclose(np.abs(out[0]) / e0, k_avail, rtol=1e-12)
    assert (np.sign(out[0]) == np.sign(e[0])).all()  # it pushes the error down


def test_no_available_stiffness_means_no_correction():
    comp = _compensator(RLSSettings(adapt=False), k_avail=np.array([0.0, -5.0, 10.0]))
    out = _run(comp, [np.full((1, 3), 1e-4)] * 3, np.zeros((1, 3)))
    assert out[0, 0] == 0.0 and out[0, 1] == 0.0 and out[0, 2] != 0.0


def test_a_wrong_sign_b1_gives_no_correction():
    """A torque must reduce the error (b1 < 0); an estimate of the other sign would turn
    the correction into positive feedback, so the kernel acts only while b1 < -b1_min."""
    prior = joint_arx_prior(INERTIA, H)[None].copy()
    prior[..., 2] *= -1.0  # b1 > 0
    comp = RLSCompensation(1, RLSSettings(adapt=False), prior)
    out = _run(comp, [np.full((1, 3), 1e-4)] * 3, np.zeros((1, 3)))
    np.testing.assert_array_equal(out, 0.0)


def test_projection_keeps_b1_at_or_below_a_tenth_of_the_prior():
    """Drive the filters with data that pull b1 towards zero and past it: the projection
    holds b1 <= b1_floor x the prior's (both negative)."""
    s = RLSSettings(b1_floor=0.1)
    comp = _compensator(s)
    rng = np.random.default_rng(3)
    for _ in range(400):
        e = rng.normal(0.0, 1e-4, (1, 3))  # errors that the torques do not explain
        tau = comp.update(e, np.zeros((1, 3)), rng.normal(0.0, 0.05, (1, 3))).copy()
        comp.applied(tau, np.zeros((1, 3)))
    b1 = comp.coefficients()[0, :, 2]
    prior = joint_arx_prior(INERTIA, H)[:, 2]
    assert (b1 <= 0.1 * prior + 1e-18).all(), b1
    assert (b1 >= 10.0 * prior - 1e-18).all(), b1


def test_the_dead_zone_stops_updates_on_errors_within_it():
    """Prediction errors within the dead zone leave the filters where they are; larger
    ones move them."""
    rng = np.random.default_rng(5)
    small = RLSCompensation(1, RLSSettings(), joint_arx_prior(INERTIA, H)[None],
                            dead_zone=np.full(3, 1e-3))
    for _ in range(50):
        e = rng.normal(0.0, 1e-5, (1, 3))  # always inside the 1 mrad zone
        tau = small.update(e, np.zeros((1, 3)), np.zeros((1, 3))).copy()
        small.applied(tau, np.zeros((1, 3)))
    np.testing.assert_array_equal(small.coefficients()[0], joint_arx_prior(INERTIA, H))
    moved = _compensator(RLSSettings())
    for _ in range(50):
        e = rng.normal(0.0, 1e-5, (1, 3))
        tau = moved.update(e, np.zeros((1, 3)), np.zeros((1, 3))).copy()
        moved.applied(tau, np.zeros((1, 3)))
    assert not np.array_equal(moved.coefficients()[0], joint_arx_prior(INERTIA, H))


def test_disturbance_term_adds_the_last_prediction_error():
    """With the disturbance estimate on, a constant error the model cannot explain makes
    the correction larger than without it (integral action)."""
    e = [np.full((1, 3), 1e-4)] * 6
    with_d = _run(_compensator(RLSSettings(disturbance=True)), e, np.zeros((1, 3)))
    without = _run(_compensator(RLSSettings(disturbance=False)), e, np.zeros((1, 3)))
    assert (np.abs(with_d) > np.abs(without)).all()


@pytest.mark.parametrize("n_sim", [1, 4])
def test_rows_are_independent(n_sim: int):
    """Batch-first: a row's correction does not depend on the other rows."""
    rng = np.random.default_rng(0)
    errors = [rng.normal(0.0, 1e-4, (n_sim, 3)) for _ in range(20)]
    batch = _run(_compensator(RLSSettings(), n_sim=n_sim), errors, np.zeros((n_sim, 3)))
    alone = _run(_compensator(RLSSettings(), n_sim=1), [e[-1:] for e in errors],
                 np.zeros((1, 3)))
    np.testing.assert_allclose(batch[-1], alone[0], rtol=1e-12, atol=0.0)
