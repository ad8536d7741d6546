"""Claims about the closed-form Chapter 3 model, checked against independent references.

The references are finite differences (of fk and of mass_matrix), the Christoffel symbols of
M(theta), and the thesis's printed spatial Jacobian (3.22) where it is an
erratum. Comparisons with MuJoCo live in test_device_models.py.
"""

from __future__ import annotations

import numpy as np

from telehaptic_mj.devices import closedform as cf
from telehaptic_mj.devices.params import DeviceParams

N_POSES = 500
FD_STEP = 1e-6
"""Central-difference step [rad]: truncation ~ h^2 and round-off ~ eps/h are both < 1e-10."""


def _poses(p: DeviceParams, n: int = N_POSES, seed: int = 0) -> np.ndarray:
    return p.sample_in_limits(np.random.default_rng(seed), n)


def _rho(p: DeviceParams, theta: np.ndarray) -> np.ndarray:
    """Horizontal distance of the tip in front of the theta1 axis [m] (rho of eq. 3.10)."""
    return p.l1 * np.cos(theta[..., 1]) + p.l2 * np.sin(theta[..., 2])


def _central_difference(f, theta: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    """d f / d theta_k stacked on a new last axis: shape f(theta).shape + (3,)."""
    steps = np.eye(3) * h
    return np.stack([(f(theta + e) - f(theta - e)) / (2.0 * h) for e in steps], axis=-1)


# --- kinematics ------------------------------------------------------------------------


def test_ik_inverts_fk_where_the_tip_is_in_front_of_the_base_axis(device_params):
    p = device_params
    theta = _poses(p, 2000)
    # The thesis's IK (3.11) takes theta1 = atan2(x, z + l1): it assumes the tip lies in
    # front of the vertical theta1 axis (rho > 0), its stated "physical workspace".
    theta = theta[_rho(p, theta) > 1e-3]
    err = np.abs(cf.ik(p, cf.fk(p, theta)) - theta).max()
    # 1e-9 rad: both maps are closed form; observed ~1e-14 (1e-12 near the elbow limits).
    assert err < 1e-9


def test_ik_inverts_fk_everywhere_inside_the_limits(device_params):
    p = device_params
    theta = _poses(p, 20000)
    err = np.abs(cf.ik(p, cf.fk(p, theta)) - theta).max(axis=-1)
    assert err.max() < 1e-9, f"{(err >= 1e-9).sum()} of {len(theta)} poses not inverted"


def test_jac_tip_equals_central_differences_of_fk(device_params):
    p = device_params
    theta = _poses(p)
    numeric = _central_difference(lambda t: cf.fk(p, t), theta)
    # 1e-7 m/rad: the FD error is ~1e-10 here; a wrong term would be ~0.01-0.3 m/rad.
    assert np.abs(cf.jac_tip(p, theta) - numeric).max() < 1e-7


def _printed_spatial_jacobian_linear_rows(p: DeviceParams, theta: np.ndarray) -> np.ndarray:
    """The first three rows of the thesis's printed J^S (3.22), shape (..., 3, 3)."""
    t1, t2 = theta[..., 0], theta[..., 1]
    l1, l2 = p.l1, p.l2
    s1, c1, s2, c2 = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2)
    zero = np.zeros_like(t1)
    return np.stack(
        [
            np.stack([l1 + zero, -l1 * s1 * s2, s1 * (l2 + l1 * s2)], axis=-1),
            np.stack([zero, l1 * c2, l1 * (c1 - c2)], axis=-1),
            np.stack([zero, -l1 * c1 * s2, c1 * (l2 + l1 * s2)], axis=-1),
        ],
        axis=-2,
    )


def test_printed_spatial_jacobian_columns_1_and_3_are_not_dp_dtheta(device_params):
    """Erratum: (3.22), and so the thesis's torque map (4.3)/(4.5), is not dp/dtheta.

    Column 2 agrees; columns 1 and 3 differ at every sampled pose, so tau = J^T F with the
    printed matrix is not the torque that produces the tip force F. We use jac_tip instead.
    """
    p = device_params
    theta = _poses(p, 200)
    printed = _printed_spatial_jacobian_linear_rows(p, theta)
    ours = cf.jac_tip(p, theta)
    col_diff = np.linalg.norm(ours - printed, axis=-2)  # (n, 3) [m/rad]
    assert np.abs(col_diff[:, 1]).max() < 1e-12
    # Differences of at least 1 mm/rad: observed minimum ~20 mm/rad over these poses.
    assert col_diff[:, 0].min() > 1e-3
    assert col_diff[:, 2].min() > 1e-3


def _forearm_rotation(theta: np.ndarray) -> np.ndarray:
    """Orientation of the forearm (tip) frame, Ry(theta1) Rx(-theta3), shape (..., 3, 3).

    The forearm turns with theta1 about +y and with the absolute angle theta3 about -x;
    theta2 does not rotate it (the parallelogram keeps it at theta3).
    """
    t1, t3 = theta[..., 0], theta[..., 2]
    c1, s1, c3, s3 = np.cos(t1), np.sin(t1), np.cos(t3), np.sin(t3)
    zero, one = np.zeros_like(t1), np.ones_like(t1)
    ry = np.stack(
        [np.stack([c1, zero, s1], -1), np.stack([zero, one, zero], -1),
         np.stack([-s1, zero, c1], -1)], -2)
    rx = np.stack(
        [np.stack([one, zero, zero], -1), np.stack([zero, c3, s3], -1),
         np.stack([zero, -s3, c3], -1)], -2)
    return ry @ rx


def test_body_jacobian_is_the_tip_frame_twist_per_joint_rate(device_params):
    """(3.24): v_b = R^T dp/dtheta and w_b = (R^T dR/dtheta)^vee, R the forearm frame."""
    p = device_params
    theta = _poses(p, 200)
    rot = _forearm_rotation(theta)
    rot_t = np.swapaxes(rot, -1, -2)
    v_body = rot_t @ cf.jac_tip(p, theta)
    d_rot = _central_difference(_forearm_rotation, theta)  # [..., 3, 3, k]
    w_hat = np.einsum("...ij,...jlk->...ilk", rot_t, d_rot)
    w_body = np.stack([w_hat[..., 2, 1, :], w_hat[..., 0, 2, :], w_hat[..., 1, 0, :]], axis=-2)
    jb = cf.jac_body(p, theta)
    np.testing.assert_allclose(jb[..., :3, :], v_body, atol=1e-12)
    # FD of R: ~1e-10 error on entries of order 1.
    np.testing.assert_allclose(jb[..., 3:, :], w_body, atol=1e-8)


# --- dynamics --------------------------------------------------------------------------


def test_mass_matrix_is_symmetric_positive_definite_inside_the_limits(device_params):
    p = device_params
    m = cf.mass_matrix(p, _poses(p))
    np.testing.assert_array_equal(m, np.swapaxes(m, -1, -2))
    assert np.linalg.eigvalsh(m).min() > 0.0


def _christoffel_velocity_product(p: DeviceParams, theta: np.ndarray, dtheta: np.ndarray):
    """c_i = sum_jk Gamma_ijk dth_j dth_k from finite differences of mass_matrix [N m].

    Gamma_ijk = (dM_ij/dth_k + dM_ik/dth_j - dM_jk/dth_i) / 2; also returns M_dot.
    """
    dm = _central_difference(lambda t: cf.mass_matrix(p, t), theta)  # [..., i, j, k]
    gamma = 0.5 * (dm + np.swapaxes(dm, -1, -2) - np.moveaxis(dm, -1, -3))
    c = np.einsum("...ijk,...j,...k->...i", gamma, dtheta, dtheta)
    m_dot = np.einsum("...ijk,...k->...ij", dm, dtheta)
    return c, m_dot


def test_coriolis_times_dtheta_equals_christoffel_symbols_of_mass_matrix(device_params):
    p = device_params
    rng = np.random.default_rng(1)
    theta = _poses(p, 300, seed=1)
    dtheta = rng.uniform(-3.0, 3.0, theta.shape)
    reference, _ = _christoffel_velocity_product(p, theta, dtheta)
    ours = np.einsum("...ij,...j->...i", cf.coriolis(p, theta, dtheta), dtheta)
    scale = np.abs(reference).max(axis=-1, keepdims=True)
    # 1e-6 relative: FD of M is good to ~1e-9; a wrong term is O(1).
    assert (np.abs(ours - reference) / scale).max() < 1e-6


def test_mdot_minus_2c_is_skew_symmetric(device_params):
    p = device_params
    rng = np.random.default_rng(2)
    theta = _poses(p, 300, seed=2)
    dtheta = rng.uniform(-3.0, 3.0, theta.shape)
    _, m_dot = _christoffel_velocity_product(p, theta, dtheta)
    n = m_dot - 2.0 * cf.coriolis(p, theta, dtheta)
    scale = np.abs(m_dot).max(axis=(-1, -2), keepdims=True)
    assert (np.abs(n + np.swapaxes(n, -1, -2)) / scale).max() < 1e-6


def test_gravity_coefficients_are_the_amplitudes_of_gravity(device_params):
    p = device_params
    theta = _poses(p)
    c2, c3 = cf.gravity_coefficients(p)
    expected = np.stack(
        [np.zeros(len(theta)), c2 * np.cos(theta[:, 1]), c3 * np.sin(theta[:, 2])], axis=-1
    )
    np.testing.assert_allclose(cf.gravity(p, theta), expected, rtol=1e-14, atol=1e-16)


def test_forward_dynamics_satisfies_the_damped_equation_of_motion(device_params):
    """M ddth + (C + K) dth + N = tau (3.124), for the accelerations forward_dynamics returns."""
    p = device_params
    rng = np.random.default_rng(3)
    theta = _poses(p, 300, seed=3)
    dtheta = rng.uniform(-3.0, 3.0, theta.shape)
    tau = rng.uniform(-1.0, 1.0, theta.shape) * p.torque_limit_array
    acc = cf.forward_dynamics(p, theta, dtheta, tau, damping=p.damping_array)
    lhs = (
        np.einsum("...ij,...j->...i", cf.mass_matrix(p, theta), acc)
        + np.einsum("...ij,...j->...i", cf.coriolis(p, theta, dtheta), dtheta)
        + p.damping_array * dtheta
        + cf.gravity(p, theta)
    )
    np.testing.assert_allclose(lhs, tau, atol=1e-12 * np.abs(tau).max())


def test_state_derivative_orders_states_as_angle_then_rate_per_joint(device_params):
    p = device_params
    rng = np.random.default_rng(4)
    theta = _poses(p, 50, seed=4)
    dtheta = rng.uniform(-1.0, 1.0, theta.shape)
    tau = rng.uniform(-0.1, 0.1, theta.shape)
    x = np.empty((len(theta), 6))
    x[:, 0::2], x[:, 1::2] = theta, dtheta
    xdot = cf.state_derivative(p, x, tau, damping=p.damping_array)
    np.testing.assert_array_equal(xdot[:, 0::2], dtheta)
    np.testing.assert_allclose(
        xdot[:, 1::2], cf.forward_dynamics(p, theta, dtheta, tau, p.damping_array), rtol=1e-15
    )


def test_closed_form_broadcasts_over_leading_axes(device_params):
    """A (2, 5, 3) batch gives, pose by pose, what single-pose calls give."""
    p = device_params
    rng = np.random.default_rng(5)
    theta = _poses(p, 10, seed=5).reshape(2, 5, 3)
    dtheta = rng.uniform(-1.0, 1.0, theta.shape)
    tau = rng.uniform(-0.1, 0.1, theta.shape)
    batched = {
        "fk": cf.fk(p, theta),
        "ik": cf.ik(p, cf.fk(p, theta)),
        "jac_tip": cf.jac_tip(p, theta),
        "jac_body": cf.jac_body(p, theta),
        "mass_matrix": cf.mass_matrix(p, theta),
        "coriolis": cf.coriolis(p, theta, dtheta),
        "gravity": cf.gravity(p, theta),
        "forward_dynamics": cf.forward_dynamics(p, theta, dtheta, tau, p.damping_array),
    }
    for i, j in np.ndindex(2, 5):
        t, v, u = theta[i, j], dtheta[i, j], tau[i, j]
        single = {
            "fk": cf.fk(p, t),
            "ik": cf.ik(p, cf.fk(p, t)),
            "jac_tip": cf.jac_tip(p, t),
            "jac_body": cf.jac_body(p, t),
            "mass_matrix": cf.mass_matrix(p, t),
            "coriolis": cf.coriolis(p, t, v),
            "gravity": cf.gravity(p, t),
            "forward_dynamics": cf.forward_dynamics(p, t, v, u, p.damping_array),
        }
        for name, value in single.items():
            assert batched[name].shape[:2] == (2, 5), name
            np.testing.assert_allclose(batched[name][i, j], value, rtol=1e-13, atol=1e-15,
                                       err_msg=name)


def test_compiled_ik_kernel_equals_the_closed_form_ik(device_params):
    """The loop's compiled IK (IKKernel) and :func:`ik` are the same equations: equal to
    rounding (1e-12 rad; observed ~1e-15) over poses inside the limits."""
    p = device_params
    theta = p.sample_in_limits(np.random.default_rng(40), 1000)
    pos = cf.fk(p, theta)
    out = np.empty_like(pos)
    cf.IKKernel(p, len(pos))(pos, out)
    np.testing.assert_allclose(out, cf.ik(p, pos), rtol=0, atol=1e-12)


# --- the compiled kernels: one copy of FK, the Jacobian, J^T F and J^-T tau ---------------


def test_the_batched_jacobian_kernel_is_the_jacobian_of_the_fk_kernel(device_params):
    p = device_params
    theta = _poses(p, 300, seed=3)
    out = np.empty((len(theta), 3, 3))
    cf.jac_tip_kernel(p.l1, p.l2, theta, out)

    def fk_compiled(th: np.ndarray) -> np.ndarray:
        x = np.empty(th.shape)
        cf.fk_kernel(p.l1, p.l2, np.ascontiguousarray(th), x)
        return x

    assert np.allclose(out, _central_difference(fk_compiled, theta), rtol=0, atol=1e-9)
    assert np.array_equal(cf.jac_tip(p, theta), out)  # the numpy API is the kernel
    assert np.array_equal(cf.fk(p, theta), fk_compiled(theta))


def test_tip_torque_kernel_is_the_transpose_of_the_jacobian_kernel(device_params):
    p = device_params
    rng = np.random.default_rng(4)
    theta = _poses(p, 300, seed=4)
    force = rng.normal(size=(len(theta), 3))
    jac = cf.jac_tip(p, theta)
    a, b = np.empty_like(force), np.empty_like(force)
    cf.tip_torque_kernel(p.l1, p.l2, theta, force, a)
    cf.transpose_times_kernel(jac, force, b)
    assert np.array_equal(a, b)
    assert np.allclose(a, np.einsum("sji,sj->si", jac, force), rtol=0, atol=1e-14)


def test_tip_force_kernel_inverts_j_transpose_and_gives_none_at_a_singular_pose(device_params):
    p = device_params
    rng = np.random.default_rng(5)
    theta = _poses(p, 300, seed=5)
    force = rng.normal(size=(len(theta), 3))
    tau = np.empty_like(force)
    cf.tip_torque_kernel(p.l1, p.l2, theta, force, tau)
    jac = cf.jac_tip(p, theta)
    back = np.empty_like(force)
    cf.tip_force_kernel(jac, tau, 0.0, np.zeros((3, 3)), back)
    assert np.allclose(back, force, rtol=0, atol=1e-8)
    assert np.allclose(back, cf.tip_force(p, theta, tau), rtol=0, atol=1e-8)
    # Arm and forearm lined up (theta3 - theta2 = pi/2, the fully stretched arm): det J = 0.
    stretched = np.array([[0.1, 0.2, 0.2 + np.pi / 2]])
    one = np.empty((1, 3))
    cf.tip_force_kernel(cf.jac_tip(p, stretched), np.ones((1, 3)), 0.0, np.zeros((3, 3)), one)
    assert np.array_equal(one, np.zeros((1, 3)))


def test_tip_stiffness_kernel_is_j_inverse_transpose_kp_j_inverse(device_params):
    p = device_params
    theta = _poses(p, 100, seed=6)
    kp = np.random.default_rng(6).uniform(10.0, 50.0, size=(len(theta), 3))
    jac = cf.jac_tip(p, theta)
    out = np.empty((len(theta), 3, 3))
    cf.tip_stiffness_kernel(jac, kp, np.zeros((3, 3)), out)
    jinv = np.linalg.inv(jac)
    want = np.swapaxes(jinv, -1, -2) @ (kp[:, :, None] * jinv)
    assert np.allclose(out, want, rtol=1e-9, atol=0)
