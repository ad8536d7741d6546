"""A virtual wall rendered on one device, for the Z-width atlas
(:mod:`telehaptic_mj.studies.zwidth`), over (n_sim,) rows of walls:

* :func:`wall_kernel` — one servo sample: the wall's force from the sensed state, through
  J^T and the DAC to the motors;
* :func:`physics_kernel` — after each physics step: the wall port's energy accounting, the
  watch, the hand's force.
"""

from __future__ import annotations

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.dac import saturate_quantise


@njit(cache=True)
def wall_kernel(
    l1: float, l2: float, c2: float, c3: float,
    normal: np.ndarray, origin: np.ndarray,
    k_wall: np.ndarray, b_wall: np.ndarray, off: np.ndarray,
    limit: np.ndarray, quantum: np.ndarray,
    theta: np.ndarray, dtheta: np.ndarray,
    act: np.ndarray, ctrl: np.ndarray, tau_wall: np.ndarray,
) -> None:
    """One servo sample for (n_sim,) rows: the wall's force from the sensed angles
    ``theta`` and estimated rates ``dtheta`` (n_sim, 3).

    Penetration d = n . (fk(theta) - origin), normal rate v = n . J(theta) dtheta; inside
    (d > 0) the force is F = -(K d + B v) n, outside 0; the motors get
    tau = sat_dac(N(theta) + J^T F) (gravity compensation at the sensed angles, as the
    loop's), held as ``ctrl`` over the sample; ``tau_wall`` = tau - N(theta) is the
    wall's share, whose work the accounting sums. Rows with ``off`` render no wall."""
    for a in range(theta.shape[0]):
        t1, t2, t3 = theta[a, 0], theta[a, 1], theta[a, 2]
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = closedform.jac_entries(l1, l2, t1, t2, t3)
        px, py, pz = closedform.tip_point(l1, l2, t1, t2, t3)
        d = (normal[0] * (px - origin[0]) + normal[1] * (py - origin[1])
             + normal[2] * (pz - origin[2]))
        w0, w1, w2 = dtheta[a, 0], dtheta[a, 1], dtheta[a, 2]
        v = (normal[0] * (j00 * w0 + j01 * w1 + j02 * w2)
             + normal[1] * (j10 * w0 + j11 * w1 + j12 * w2)
             + normal[2] * (j20 * w0 + j21 * w1 + j22 * w2))
        f = 0.0
        if d > 0.0 and not off[a]:
            f = -(k_wall[a] * d + b_wall[a] * v)
        fx, fy, fz = f * normal[0], f * normal[1], f * normal[2]
        g1, g2 = closedform.gravity_kernel(c2, c3, t2, t3)
        g = (0.0, g1, g2)
        tw = (j00 * fx + j10 * fy + j20 * fz,
              j01 * fx + j11 * fy + j21 * fz,
              j02 * fx + j12 * fy + j22 * fz)
        for j in range(3):
            t = saturate_quantise(g[j] + tw[j], limit[j], quantum[j])
            ctrl[a, act[j]] = t
            tau_wall[a, j] = t - g[j]


@njit(cache=True)
def physics_kernel(
    step: int, h: float, early_steps: int, late_from: int,
    qpos: np.ndarray, qvel: np.ndarray, site_xpos: np.ndarray,
    theta_q: np.ndarray, theta_v: np.ndarray, tip: int, hand: int,
    damping: np.ndarray, normal: np.ndarray, origin: np.ndarray,
    k_wall: np.ndarray, eta: float,
    push: float, k_hand: float, b_hand: float,
    theta_prev: np.ndarray, tip_prev: np.ndarray, tau_wall: np.ndarray,
    acc: np.ndarray, flag: np.ndarray, off: np.ndarray, xfrc: np.ndarray,
) -> None:
    """After physics step ``step``: the energy accounting, the watch, and the hand's force
    for the next step, for (n_sim,) rows.

    ``acc`` (n_sim, 9) accumulates: 0 W, the wall's work on the device,
    sum tau_wall . (theta+ - theta) [J] (the held torque and the true motion); 1 D, the
    joints' viscous dissipation sum h sum_j c_j dq_j+^2 [J] (implicit damping acts with the
    end-of-step rate, and dq = h dq+, so this is exact); 2 the largest
    G - eta D seen, G = W + K max(d, 0)^2 / 2 - D the energy the wall generated beyond what
    it stores and the damping dissipated [J]; 3 the most energy the wall held, max(-W) [J];
    4, 5 the sums of the true normal tip speed squared over the first and last windows;
    6, 7 the least and largest true penetration d [m]; 8 the largest |dq| [rad/s].
    ``flag`` (n_sim,) int: why a row left the test (0: it did not); a flagged row's wall
    is switched off (``off``) so that it cannot disturb the batch.

    The hand: F = push n + K_h (origin - x) - B_h v on the tip (its mass is the scene's,
    welded there), v the backward difference of the tip positions; applied as
    ``xfrc_applied`` on the hand body, whose centre of mass is the tip."""
    for a in range(qpos.shape[0]):
        w = 0.0
        dis = 0.0
        top = 0.0
        for j in range(3):
            q = qpos[a, theta_q[j]]
            w += tau_wall[a, j] * (q - theta_prev[a, j])
            theta_prev[a, j] = q
        for k in range(qvel.shape[1]):
            dq = qvel[a, k]
            dis += damping[k] * dq * dq
            if abs(dq) > top:
                top = abs(dq)
        acc[a, 0] += w
        acc[a, 1] += h * dis
        d = 0.0
        vn = 0.0
        for c in range(3):
            x = site_xpos[a, tip, c]
            v = (x - tip_prev[a, c]) / h
            tip_prev[a, c] = x
            d += normal[c] * (x - origin[c])
            vn += normal[c] * v
            # The hand's force for the next step, written now: nothing below reads xfrc.
            xfrc[a, hand, c] = push * normal[c] + k_hand * (origin[c] - x) - b_hand * v
        dd = d if d > 0.0 else 0.0
        g = acc[a, 0] + 0.5 * k_wall[a] * dd * dd - acc[a, 1]
        excess = g - eta * acc[a, 1]
        if excess > acc[a, 2]:
            acc[a, 2] = excess
        if -acc[a, 0] > acc[a, 3]:
            acc[a, 3] = -acc[a, 0]
        if step < early_steps:
            acc[a, 4] += vn * vn
        if step >= late_from:
            acc[a, 5] += vn * vn
        if d < acc[a, 6]:
            acc[a, 6] = d
        if d > acc[a, 7]:
            acc[a, 7] = d
        if top > acc[a, 8]:
            acc[a, 8] = top
        if flag[a] == 0:
            if not (np.isfinite(d) and np.isfinite(top)):
                flag[a] = 1
            elif top > 50.0:
                flag[a] = 2
            elif d > 0.010:
                flag[a] = 3
            elif d < -0.002:
                flag[a] = 4
            if flag[a] != 0:
                off[a] = True
