"""The stiffness budget at the tip: what a joint stiffness renders there, in every direction.

* :func:`tip_stiffness` — the tip stiffness matrix of a joint stiffness, K_x = J^-T K_q J^-1;
* :func:`largest_tip_stiffness` — its largest eigenvalue and direction (the stiffest push);
* :func:`tip_capped_extra` — the largest share of an extra joint stiffness that keeps the
  largest eigenvalue within a bound at every pose given.

A device's stable stiffness (1.86 N/mm for the PHANToM 1.5, :attr:`DeviceParams.max_stiffness
<telehaptic_mj.devices.params.DeviceParams>`) bounds what it renders along any direction:
the largest eigenvalue of K_x, not its diagonal. A per-joint bound K_max L_j^2 maps K_max to
the joints at the nominal pose only and ignores the Jacobian's cross-coupling.
"""

from __future__ import annotations

import numpy as np

CAP_ITERATIONS = 60
"""Bisection steps of :func:`tip_capped_extra` (the share to 2^-60, the float's resolution)."""


def tip_stiffness(jac: np.ndarray, k_joint: np.ndarray) -> np.ndarray:
    """K_x = J^-T diag(k_joint) J^-1 [N/m], (..., 3, 3), for tip Jacobians ``jac``
    (..., 3, 3) [m/rad] (dp/dtheta) and joint stiffness ``k_joint`` (..., 3) [N m/rad]:
    tau = K_q dtheta and F = J^-T tau with dtheta = J^-1 dx (the virtual work, Craig,
    "Introduction to Robotics", 3rd ed., Sec. 5.9, and Salisbury's stiffness control)."""
    inv = np.linalg.inv(jac)
    return np.einsum("...ji,...j,...jk->...ik", inv, np.asarray(k_joint, float), inv)


def largest_tip_stiffness(jac: np.ndarray,
                          k_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The largest eigenvalue of :func:`tip_stiffness` [N/m], (...,), and its unit
    eigenvector (..., 3): the stiffest direction to push, sign chosen with a positive
    largest component."""
    w, v = np.linalg.eigh(tip_stiffness(jac, k_joint))
    d = v[..., :, -1]
    idx = np.argmax(np.abs(d), axis=-1)[..., None]
    sign = np.sign(np.take_along_axis(d, idx, axis=-1))
    return w[..., -1], d * np.where(sign == 0, 1.0, sign)


def tip_capped_extra(jac: np.ndarray, kp: np.ndarray, extra: np.ndarray,
                     limit: float) -> np.ndarray:
    """s * ``extra`` (3,) [N m/rad] with the largest s in [0, 1] for which the joint
    stiffness kp + s extra renders at most ``limit`` [N/m] in every direction at every pose
    of ``jac`` (n_pose, 3, 3): the largest eigenvalue of K_x grows monotonically with s
    (K_q grows in the positive semi-definite order), so bisection finds it. 0 when kp
    alone exceeds the limit somewhere."""
    kp = np.asarray(kp, float)
    extra = np.maximum(np.asarray(extra, float), 0.0)

    def worst(s: float) -> float:
        return float(largest_tip_stiffness(jac, kp + s * extra)[0].max())

    if worst(1.0) <= limit:
        return extra.copy()
    lo, hi = 0.0, 1.0
    if worst(0.0) > limit:
        return np.zeros(3)
    for _ in range(CAP_ITERATIONS):
        mid = 0.5 * (lo + hi)
        if worst(mid) <= limit:
            lo = mid
        else:
            hi = mid
    return lo * extra
