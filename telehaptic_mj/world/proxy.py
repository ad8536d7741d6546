"""The curve's objects rendered by the devices' own servos, through a proxy (god-object).

In the thesis the spheres and tori were GHOST objects: each servo sample computed a
spring-damper force from the device's measured position and the device's motors displayed
it. This module is that renderer, for both devices at once:

* :func:`object_distance` — the signed distance of a point to one object and its unit
  gradient: a torus of ring radius R and tube radius r,
  phi(x) = hypot(|q| - R, (x - c).a) - r with q the part of x - c across the axis a
  (:func:`telehaptic_mj.world.curves.torus_distance`); a sphere is the torus with R = 0,
  phi = |x - c| - r. Exact distances, so x - phi grad(phi) is the nearest surface point;
* :func:`proxy_step` — the proxy's update toward the tip (below);
* :func:`proxy_force` — the spring-damper between proxy and tip;
* :class:`ProxyRenderer` — the per-step form the 1 kHz loop calls; its record
  :class:`ProxyState`, stepped by :func:`proxy_kernel` (and :func:`report_kernel`);
  :class:`NoRender`, the record of a run whose objects are MuJoCo contacts.

The proxy method follows Zilles & Salisbury (1995), "A constraint-based god-object method
for haptic display", IROS, and Ruspini, Kolarov & Khatib (1997), "The haptic display of
complex graphical environments", SIGGRAPH: a point that never enters the objects, moved
each sample toward the device's tip as far as the objects let it, and the force a spring
(and damper) from the tip to it. The tip is a sphere of radius ``tip_radius``, so the
proxy is its centre and the objects are grown by that radius (Ruspini's finite proxy).
Where this departs from them:

* the surfaces are curved, not the planes of Zilles & Salisbury: each iteration takes
  their constrained step on the tangent planes of the surfaces the proxy rests on (at
  most two at once: the edge between them; three stop it), then projects it back onto
  those surfaces, q <- q - phi(q) grad(phi(q)) (exact: phi is a true distance), and out
  of any object the step entered (a few sweeps of alternating projections where grown
  objects overlap, as the tori of a tube do), a few iterations per sample. Each step is
  at most ``s_max``, under half the thinnest grown object, so no projection leaves by an
  object's far side (no pop-through, the god-object's point);
* the surfaces are frictionless (as the MuJoCo contacts, condim 1);
* the force is GHOST's spring-damper F = K (p - x) - B (v . n) n with n = (p - x)/|p - x|
  the contact normal and v the tip's velocity (the objects are static: the velocity
  relative to them), while the tip is inside (p != x), zero outside; it is not clipped at
  zero (GHOST's law, and the Z-width atlas's wall, :mod:`telehaptic_mj.studies.wall`).

The device knows its tip only through its sensors: x is the tip of the sensed angles and
v = J(theta) dtheta of the sensed rates; the force goes to the motors as tau = J^T F, on
the slave added to the coupling's command before its saturation and DAC, on the master to
its gravity compensation before its own, so the objects and the coupling share each
device's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import COPY, ROW, SHARED
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.dac import saturate_quantise
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.devices.params import DeviceParams
from telehaptic_mj.errors import OptionError

RENDERINGS = ("contact", "servo")
"""How the curve's objects push on the tips: MuJoCo's implicit contacts, or the devices'
servos through a proxy (this module)."""
STEP_MAX = 0.002
"""[m] The longest move of the proxy per iteration: under half the thinnest grown object
(the 6 mm grown tube of the built-in tori, the 8 mm grown spheres), so a projection never
leaves by the far side."""
FREE_STEP = 2e-4
"""[m] The longest move of a proxy in free space taken without the constrained search: a
chord that short sags at most FREE_STEP^2 / (8 r) = 0.8 um into a grown object of radius
r = 6 mm (the tube's), and a tip moves 0.02-0.1 mm a sample."""
ITERATIONS = 4
"""Moves of the proxy per sample (it starts each sample from the last one's, so it is
converged at a tip speed of up to ITERATIONS * STEP_MAX per ms)."""
SWEEPS = 3
"""Projection sweeps over the objects per move (where grown objects overlap)."""


@dataclass(frozen=True)
class ProxyParams:
    """How the proxy moves (:func:`proxy_step`); SI units."""

    step_max: float = STEP_MAX
    iterations: int = ITERATIONS
    sweeps: int = SWEEPS

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_max) and self.step_max > 0):
            raise OptionError(f"proxy step_max must be > 0 m, got {self.step_max!r}")
        if self.iterations < 1 or self.sweeps < 1:
            raise OptionError("proxy iterations and sweeps must be >= 1, got "
                              f"{self.iterations}, {self.sweeps}")


@njit(cache=True)
def object_distance(c0: float, c1: float, c2: float, a0: float, a1: float, a2: float,
                    major: float, minor: float, x0: float, x1: float, x2: float
                    ) -> tuple[float, float, float, float]:
    """Signed distance [m] of the point x from the torus of centre c, unit axis a, ring
    radius ``major`` and tube radius ``minor`` (a sphere of radius ``minor`` for
    ``major`` = 0), and its unit gradient (pointing out of the object).

    With r = x - c, s = r - (r.a) a and w = s (1 - R/|s|) + (r.a) a (the vector from the
    ring circle's nearest point to x): phi = |w| - minor, grad phi = w / |w|
    (:func:`telehaptic_mj.world.curves.torus_distance`). On the axis (|s| = 0) w = r.a a,
    on the ring circle (|w| = 0) the gradient is taken as zero."""
    r0, r1, r2 = x0 - c0, x1 - c1, x2 - c2
    along = r0 * a0 + r1 * a1 + r2 * a2
    s0, s1, s2 = r0 - along * a0, r1 - along * a1, r2 - along * a2
    radial = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    k = 1.0 - major / radial if radial > 0.0 else 0.0
    w0, w1, w2 = k * s0 + along * a0, k * s1 + along * a1, k * s2 + along * a2
    wl = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if wl == 0.0:
        return -minor, 0.0, 0.0, 0.0
    return wl - minor, w0 / wl, w1 / wl, w2 / wl


MAX_ACTIVE = 8
"""Objects the proxy may rest on at once (the grown tori of a tube overlap: up to ~6)."""
ACTIVE_TOL = 1e-7
"""[m] The proxy rests on an object when it is within this of its surface."""
BISECTIONS = 32
"""Halvings of a move to find where it first enters an object (2 mm / 2^32 < 1e-12 m)."""


@njit(cache=True)
def constrained_direction(d0: float, d1: float, d2: float, normals: np.ndarray, m: int
                          ) -> tuple[float, float, float]:
    """The move nearest d that does not enter the ``m`` surfaces the proxy rests on, of
    outward unit normals ``normals[:m]`` (Zilles & Salisbury's constrained step): d if it
    leaves them all, else the smallest change that slides it along one of them or along
    the edge of two (n_i x n_j) and enters none, else zero (a corner)."""
    if m == 0:
        return d0, d1, d2
    inward = False
    for i in range(m):
        if d0 * normals[i, 0] + d1 * normals[i, 1] + d2 * normals[i, 2] < 0.0:
            inward = True
    if not inward:
        return d0, d1, d2
    best, b0, b1, b2 = 1e300, 0.0, 0.0, 0.0
    for i in range(m):
        dn = d0 * normals[i, 0] + d1 * normals[i, 1] + d2 * normals[i, 2]
        if dn >= 0.0:
            continue
        c0, c1, c2 = d0 - dn * normals[i, 0], d1 - dn * normals[i, 1], d2 - dn * normals[i, 2]
        ok = True
        for j in range(m):
            if c0 * normals[j, 0] + c1 * normals[j, 1] + c2 * normals[j, 2] < -1e-12:
                ok = False
        if ok and -dn < best:
            best, b0, b1, b2 = -dn, c0, c1, c2
    if best < 1e300:
        return b0, b1, b2
    for i in range(m):
        for j in range(i + 1, m):
            e0 = normals[i, 1] * normals[j, 2] - normals[i, 2] * normals[j, 1]
            e1 = normals[i, 2] * normals[j, 0] - normals[i, 0] * normals[j, 2]
            e2 = normals[i, 0] * normals[j, 1] - normals[i, 1] * normals[j, 0]
            el = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if el < 1e-9:
                continue
            e0, e1, e2 = e0 / el, e1 / el, e2 / el
            de = d0 * e0 + d1 * e1 + d2 * e2
            c0, c1, c2 = de * e0, de * e1, de * e2
            ok = True
            for k in range(m):
                if c0 * normals[k, 0] + c1 * normals[k, 1] + c2 * normals[k, 2] < -1e-12:
                    ok = False
            lost = (d0 - c0) ** 2 + (d1 - c1) ** 2 + (d2 - c2) ** 2
            if ok and lost < best:
                best, b0, b1, b2 = lost, c0, c1, c2
    return b0, b1, b2


@njit(cache=True)
def proxy_step(centres: np.ndarray, axis: np.ndarray, major: float, minor: float,
               reach: float, step_max: float, iterations: int, sweeps: int,
               x0: float, x1: float, x2: float, p0: float, p1: float, p2: float,
               normals: np.ndarray, resting: np.ndarray) -> tuple[float, float, float]:
    """The proxy's new position [m] from its last one p toward the tip x (module
    docstring), among the objects of ``centres`` (m, 3) and unit ``axis`` (m, 3), grown:
    ring radius ``major``, tube radius ``minor`` (the object's and the tip's radii).
    ``reach`` [m]: the grown objects' bounding radius (major + minor), beyond which (and
    :data:`ACTIVE_TOL`) an object is not looked at; ``normals`` (:data:`MAX_ACTIVE`, 3) and
    ``resting`` (:data:`MAX_ACTIVE`,) int: scratch.

    Each iteration: the objects p rests on (within :data:`ACTIVE_TOL`), the move toward x
    constrained by them (:func:`constrained_direction`), shortened to ``step_max`` and
    stopped where it first enters another object, then ``sweeps`` of projections: onto
    the surfaces p rested on that x is still behind (the surfaces are curved: the slide
    along a tangent leaves them), out of any object it is in."""
    cap = normals.shape[0]
    reach2 = (reach + 2.0 * ACTIVE_TOL) ** 2
    # Free space, the common case: a tip outside every object and within FREE_STEP of the
    # proxy is where the proxy goes (the move cuts into a grown object's surface by at
    # most FREE_STEP^2 / (8 radius), under 1 um).
    d0, d1, d2 = x0 - p0, x1 - p1, x2 - p2
    if d0 * d0 + d1 * d1 + d2 * d2 <= FREE_STEP * FREE_STEP:
        free = True
        for k in range(centres.shape[0]):
            e0, e1, e2 = x0 - centres[k, 0], x1 - centres[k, 1], x2 - centres[k, 2]
            if e0 * e0 + e1 * e1 + e2 * e2 >= reach2:
                continue
            if object_distance(centres[k, 0], centres[k, 1], centres[k, 2], axis[k, 0],
                               axis[k, 1], axis[k, 2], major, minor, x0, x1, x2)[0] < 0.0:
                free = False
                break
        if free:
            return x0, x1, x2
    for _ in range(iterations):
        m = 0
        for k in range(centres.shape[0]):
            e0, e1, e2 = p0 - centres[k, 0], p1 - centres[k, 1], p2 - centres[k, 2]
            if e0 * e0 + e1 * e1 + e2 * e2 >= reach2:
                continue
            phi, g0, g1, g2 = object_distance(
                centres[k, 0], centres[k, 1], centres[k, 2], axis[k, 0], axis[k, 1],
                axis[k, 2], major, minor, p0, p1, p2)
            if phi <= ACTIVE_TOL and m < cap:
                normals[m, 0], normals[m, 1], normals[m, 2] = g0, g1, g2
                resting[m] = k
                m += 1
        d0, d1, d2 = constrained_direction(x0 - p0, x1 - p1, x2 - p2, normals, m)
        dl = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dl == 0.0:
            break
        f = min(1.0, step_max / dl)
        q0, q1, q2 = p0 + f * d0, p1 + f * d1, p2 + f * d2
        # The first object the move enters stops it there (the god-object's first
        # constraint), found by bisection on the move (to ~1e-12 m).
        t_hit = 1.0
        for k in range(centres.shape[0]):
            e0, e1, e2 = q0 - centres[k, 0], q1 - centres[k, 1], q2 - centres[k, 2]
            if e0 * e0 + e1 * e1 + e2 * e2 >= reach2:
                continue
            known = False
            for i in range(m):
                if resting[i] == k:
                    known = True
            if known:
                continue
            c0, c1, c2 = centres[k, 0], centres[k, 1], centres[k, 2]
            a0, a1, a2 = axis[k, 0], axis[k, 1], axis[k, 2]
            if object_distance(c0, c1, c2, a0, a1, a2, major, minor, q0, q1, q2)[0] >= 0.0:
                continue
            lo, hi = 0.0, 1.0
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo + hi)
                if object_distance(c0, c1, c2, a0, a1, a2, major, minor, p0 + mid * (q0 - p0),
                                   p1 + mid * (q1 - p1), p2 + mid * (q2 - p2))[0] < 0.0:
                    hi = mid
                else:
                    lo = mid
            t_hit = min(t_hit, lo)
        if t_hit < 1.0:
            q0, q1, q2 = p0 + t_hit * (q0 - p0), p1 + t_hit * (q1 - p1), p2 + t_hit * (q2 - p2)
        for _ in range(sweeps):
            moved = False
            for k in range(centres.shape[0]):
                e0, e1, e2 = q0 - centres[k, 0], q1 - centres[k, 1], q2 - centres[k, 2]
                if e0 * e0 + e1 * e1 + e2 * e2 >= reach2:
                    continue
                c0, c1, c2 = centres[k, 0], centres[k, 1], centres[k, 2]
                a0, a1, a2 = axis[k, 0], axis[k, 1], axis[k, 2]
                phi, g0, g1, g2 = object_distance(c0, c1, c2, a0, a1, a2, major, minor,
                                                  q0, q1, q2)
                stay = False
                if phi > 0.0:
                    for i in range(m):
                        if resting[i] == k:
                            stay = object_distance(c0, c1, c2, a0, a1, a2, major, minor,
                                                   x0, x1, x2)[0] < 0.0
                if phi < 0.0 or (stay and phi > ACTIVE_TOL):
                    q0, q1, q2 = q0 - phi * g0, q1 - phi * g1, q2 - phi * g2
                    moved = True
            if not moved:
                break
        p0, p1, p2 = q0, q1, q2
    return p0, p1, p2


@njit(cache=True)
def proxy_force(k: float, b: float, x0: float, x1: float, x2: float, p0: float, p1: float,
                p2: float, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """F = K (p - x) - B (v . n) n [N], n = (p - x) / |p - x|; 0 when p = x (the tip
    outside every object)."""
    d0, d1, d2 = p0 - x0, p1 - x1, p2 - x2
    dl = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if dl == 0.0:
        return 0.0, 0.0, 0.0
    n0, n1, n2 = d0 / dl, d1 / dl, d2 / dl
    damp = b * (v0 * n0 + v1 * n1 + v2 * n2)
    return k * d0 - damp * n0, k * d1 - damp * n1, k * d2 - damp * n2


@njit(cache=True)
def proxy_kernel(render: ProxyState, theta_m: np.ndarray, dtheta_m: np.ndarray,
                 theta_s: np.ndarray, dtheta_s: np.ndarray, tau_cmd: np.ndarray,
                 tau_slave: np.ndarray, tau_master: np.ndarray) -> None:
    """One servo sample on both devices (record ``render``): each device's sensed tip and
    its velocity from the sensed angles and rates (n_sim, 3) [rad, rad/s], its proxy
    (:func:`proxy_step`), the force (:func:`proxy_force`) and its torques J^T F into
    ``render.tau`` (n_sim, 6) [N m] (the master's, then the slave's); the master's into
    ``tau_master`` (n_sim, 3) (added to its gravity compensation before its saturation);
    the slave's torques ``tau_slave`` (n_sim, 3) become dac(sat(``tau_cmd`` + J^T F)), the
    coupling's command before saturation plus the object's, and ``tau_cmd`` becomes that
    sum."""
    r = render
    for a in range(theta_s.shape[0]):
        for d in range(2):
            th = theta_m if d == 0 else theta_s
            dth = dtheta_m if d == 0 else dtheta_s
            l1, l2 = r.lengths[d, 0], r.lengths[d, 1]
            t1, t2, t3 = th[a, 0], th[a, 1], th[a, 2]
            x0, x1, x2 = closedform.tip_point(l1, l2, t1, t2, t3)
            j = closedform.jac_entries(l1, l2, t1, t2, t3)
            w1, w2, w3 = dth[a, 0], dth[a, 1], dth[a, 2]
            v0 = j[0] * w1 + j[1] * w2 + j[2] * w3
            v1 = j[3] * w1 + j[4] * w2 + j[5] * w3
            v2 = j[6] * w1 + j[7] * w2 + j[8] * w3
            p0, p1, p2 = proxy_step(r.centres, r.axis, r.major, r.minor, r.reach,
                                    r.step_max, r.iterations, r.sweeps, x0, x1, x2,
                                    r.proxy[a, d, 0], r.proxy[a, d, 1], r.proxy[a, d, 2],
                                    r.normals, r.resting)
            f0, f1, f2 = proxy_force(r.stiffness, r.damping, x0, x1, x2, p0, p1, p2,
                                     v0, v1, v2)
            r.tip[a, d, 0], r.tip[a, d, 1], r.tip[a, d, 2] = x0, x1, x2
            r.proxy[a, d, 0], r.proxy[a, d, 1], r.proxy[a, d, 2] = p0, p1, p2
            r.force[a, d, 0], r.force[a, d, 1], r.force[a, d, 2] = f0, f1, f2
            for c in range(3):
                r.tau[a, 3 * d + c] = j[c] * f0 + j[3 + c] * f1 + j[6 + c] * f2
        for c in range(3):
            tau_master[a, c] = r.tau[a, c]
            t = tau_cmd[a, c] + r.tau[a, 3 + c]
            tau_cmd[a, c] = t
            tau_slave[a, c] = saturate_quantise(t, r.limit[c], r.quantum[c])


@njit(cache=True)
def report_kernel(render: ProxyState, f_env: np.ndarray, tau_env: np.ndarray) -> None:
    """What the loop reads as the environment's force on each tip ``f_env``
    (n_sim, 2, 3) [N] and its joint torques ``tau_env`` (n_sim, 6) [N m]: the objects'
    force and torques the servos rendered over the step that just ended (with no MuJoCo
    contact, the force the objects put on the tips), as a contact's is read after the step
    it acted over."""
    for a in range(f_env.shape[0]):
        for d in range(2):
            for c in range(3):
                f_env[a, d, c] = render.force[a, d, c]
        for k in range(6):
            tau_env[a, k] = render.tau[a, k]


class ProxyState(NamedTuple):
    """The servo renderer's record (:class:`ProxyRenderer`) for ``n_sim`` simulations;
    device 0 the master, 1 the slave; SI units."""

    lengths: np.ndarray
    """Each device's l1, l2 (2, 2) [m]."""
    centres: np.ndarray
    """The objects' centres (m, 3) [m]."""
    axis: np.ndarray
    """Their unit axes (m, 3) (a torus's; any for spheres)."""
    major: float
    """The grown objects' ring radius [m] (0: spheres)."""
    minor: float
    """Their tube (sphere) radius [m]: the object's and the tip's."""
    reach: float
    """major + minor [m]: no point farther from a centre is inside that object."""
    stiffness: float
    """K [N/m]."""
    damping: float
    """B [N s/m]."""
    step_max: float
    """[m] (:data:`STEP_MAX`)."""
    iterations: int
    sweeps: int
    limit: np.ndarray
    """The slave's torque limits (3,) [N m]."""
    quantum: np.ndarray
    """Its DAC's step (3,) [N m] (0: exact)."""
    tip: np.ndarray
    """The sensed tips (n_sim, 2, 3) [m]."""
    proxy: np.ndarray
    """The proxies (n_sim, 2, 3) [m]."""
    force: np.ndarray
    """The objects' force on each tip (n_sim, 2, 3) [N]."""
    tau: np.ndarray
    """Its joint torques J^T F (n_sim, 6) [N m], before saturation."""
    normals: np.ndarray
    """Scratch (:data:`MAX_ACTIVE`, 3) of :func:`proxy_step`."""
    resting: np.ndarray
    """Scratch (:data:`MAX_ACTIVE`,) int."""

    axes = {"lengths": SHARED, "centres": SHARED, "axis": SHARED, "major": SHARED,
            "minor": SHARED, "reach": SHARED, "stiffness": SHARED, "damping": SHARED,
            "step_max": SHARED, "iterations": SHARED, "sweeps": SHARED, "limit": SHARED,
            "quantum": SHARED, "tip": ROW, "proxy": ROW, "force": ROW, "tau": ROW,
            "normals": COPY, "resting": COPY}
    kernel = proxy_kernel
    report = report_kernel


@njit(cache=True)
def no_render_kernel(render: NoRender, theta_m: np.ndarray, dtheta_m: np.ndarray,
                     theta_s: np.ndarray, dtheta_s: np.ndarray, tau_cmd: np.ndarray,
                     tau_slave: np.ndarray, tau_master: np.ndarray) -> None:
    """Objects rendered as MuJoCo contacts: the servos add nothing."""


@njit(cache=True)
def no_report_kernel(render: NoRender, f_env: np.ndarray, tau_env: np.ndarray) -> None:
    """Objects rendered as MuJoCo contacts: the contact sensors' readings stand."""


class NoRender(NamedTuple):
    """No servo rendering: a record without state whose kernels do nothing (the compiled
    loop for it has no rendering step at all)."""

    axes = {}
    kernel = no_render_kernel
    report = no_report_kernel


def grown_objects(curve: object, tip_radius: float = TIP_RADIUS
                  ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """A curve's objects grown by the tip's radius, as :func:`object_distance` takes
    them: centres (m, 3) [m], unit axes (m, 3), ring radius and tube radius [m]."""
    centres = np.ascontiguousarray(curve.centres, dtype=float)
    axis = np.ascontiguousarray(curve.tangents, dtype=float)
    if curve.primitive == "sphere":
        return centres, axis, 0.0, float(curve.radius) + tip_radius
    return centres, axis, float(curve.major_radius), float(curve.minor_radius) + tip_radius


class ProxyRenderer:
    """The curve's objects as both devices' servos render them each step (preallocated,
    no per-step allocation): a proxy per device and simulation, starting at ``start``
    (3,) [m] (the run's start point, outside every object)."""

    def __init__(self, curve: object, stiffness: float, damping: float,
                 devices: tuple[DeviceParams, DeviceParams], n_sim: int, start: np.ndarray,
                 quantum: np.ndarray, params: ProxyParams | None = None,
                 proxy: np.ndarray | None = None, force: np.ndarray | None = None) -> None:
        """``proxy``, ``force`` (n_sim, 2, 3): where the proxies and the objects' forces
        go (views into the loop's log row); None: arrays of its own."""
        p = params or ProxyParams()
        centres, axis, major, minor = grown_objects(curve)
        lengths = np.array([[d.l1, d.l2] for d in devices], dtype=float)
        proxy = np.empty((n_sim, 2, 3)) if proxy is None else proxy
        proxy[:] = np.asarray(start, dtype=float)
        force = np.zeros((n_sim, 2, 3)) if force is None else force
        force[:] = 0.0
        self.state = ProxyState(
            lengths, centres, axis, major, minor, major + minor, float(stiffness),
            float(damping), float(p.step_max), int(p.iterations), int(p.sweeps),
            np.asarray(devices[1].torque_limit_array, dtype=float),
            np.asarray(quantum, dtype=float), np.zeros((n_sim, 2, 3)), proxy, force,
            np.zeros((n_sim, 6)), np.zeros((MAX_ACTIVE, 3)),
            np.zeros(MAX_ACTIVE, dtype=np.int64))
        """The renderer's record, which the compiled loop steps."""

    def step(self, theta_m: np.ndarray, dtheta_m: np.ndarray, theta_s: np.ndarray,
             dtheta_s: np.ndarray, tau_cmd: np.ndarray, tau_slave: np.ndarray,
             tau_master: np.ndarray) -> None:
        """One sample (:func:`proxy_kernel`): all arrays (n_sim, 3)."""
        proxy_kernel(self.state, theta_m, dtheta_m, theta_s, dtheta_s, tau_cmd, tau_slave,
                     tau_master)
