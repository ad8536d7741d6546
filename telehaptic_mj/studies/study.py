"""The thesis's user study in simulation (Figure 5.15): trainees exploring a curve alone.

* :class:`Explorer` — one population's trainee parameters (seeded spread per user);
* :data:`POPULATIONS` — experienced haptic explorers and novices;
* :func:`explore` — N users of one population on one condition (spheres, tube, or
  spheres with the magnetic field), as one batch: time to complete, losses of the
  curve, path deviation, shape error;
* :func:`dtw_distance` — the shape error: dynamic time warping between the traced path
  and the curve;
* :func:`run_study` — both populations on the three conditions, same seeds throughout.

The protocol (Section 5.4): the trainer guides the trainee to the start of the curve,
then releases the guidance and the trainee explores alone, from the start to the end.
With the guidance released the slave is not coupled to the master, so the study drops
the master and the loop: each user is the stylus plus hand as one point mass at the tip
(:data:`MASS`), moved by the hand's impedance toward an intent point, and touching the
curve's primitives through their exact (analytic) geometry with the loop's GHOST
spring-damper (K = 0.6 N/mm, B = 0.4 N s/mm, integrated implicitly); the field condition
adds :func:`telehaptic_mj.world.field.field_force`. 1 kHz, semi-implicit Euler.

The trainee (a deliberately small model, every parameter in :class:`Explorer`):

* *following*: while it feels the curve (the felt force, contact plus field, above a
  threshold) the intent moves at the user's speed along the line's direction as the hand
  perceives it (the true tangent turned by a slowly varying heading error), drifts across
  it (an Ornstein-Uhlenbeck offset) and presses along the felt force's direction;
* *lost*: after a reaction time without feeling anything, the user goes back toward the
  last place it felt the curve (remembered with an error) and circles around it with a
  radius that grows with time, until it feels the curve again;
* *done*: when the tip is within 2 mm of the curve's end; a user not done in
  :data:`TIME_LIMIT` is censored there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.errors import OptionError
from telehaptic_mj.world.curves import Curve, torus_sdf
from telehaptic_mj.world.field import FieldParams, RideLine, field_force

H = 1e-3
"""[s] Time step (the haptic loop's)."""
MASS = 0.6
"""[kg] The hand (0.554 kg, the hands module's source) plus the stylus's effective mass."""
CONTACT_K = 600.0
CONTACT_B = 400.0
"""[N/m], [N s/m] The GHOST spring-damper of the loop's contact (the thesis's values)."""
HAND_K = 135.0
HAND_B = 6.45
"""[N/m], [N s/m] The hand's impedance toward its intent (the hands module's source)."""
TIME_LIMIT = 90.0
"""[s] A user not done by then is censored (counted as not completed, at 90 s)."""
END_TOLERANCE = 0.002
"""[m] Done when the tip is this close to the curve's end point (its ride line's)."""
LOST_DISTANCE = 0.008
"""[m] A loss counts in the metrics while the tip is farther than this from the ride
line (the spheres' 8 mm width: no longer above the line)."""
LEAD = 0.005
"""[m] How far the hand's intent may run ahead of the tip (a hand that feels the stylus
stuck pushes harder, up to K x 5 mm = 0.68 N, and no more)."""
SEARCH_GROWTH = 0.004
"""[m/s] How fast the search circle's radius grows."""
SEARCH_RATE = 1.5
"""[1/s] Turns per second of the search circle."""
CONDITIONS = ("spheres", "tube", "field")
THESIS_REDUCTIONS = (19.0, 25.0)
"""[%] The thesis's Figure 5.15: the torus curve's average time to complete is 19 % and
25 % shorter than the sphere curve's (its two groups, 3 blind and 5 blindfolded
students; the text gives the two numbers)."""


@dataclass(frozen=True)
class Explorer:
    """One population's trainee: each parameter is a mean and a relative spread (each
    user draws mean x lognormal(0, spread), seeded). SI units."""

    name: str
    speed: float
    """[m/s] Following speed along the line."""
    drift: float
    """[m] Stationary std of the intent's drift across the line."""
    drift_time: float = 0.5
    """[s] Correlation time of the drift and of the heading error."""
    heading: float = 0.15
    """[rad] Std of the error in the perceived direction of the line."""
    press: float = 0.3
    """[N] How hard the user presses into what it feels."""
    reaction: float = 0.2
    """[s] Time without feeling the curve before the user starts searching."""
    memory: float = 0.002
    """[m] Std of the error of the remembered last contact point."""
    threshold: float = 0.02
    """[N] The smallest felt force (the hands module's value)."""
    spread: float = 0.25
    """Relative spread of speed, drift, reaction and memory across users."""

    def draw(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        """Per-user parameters (n,) each."""
        out = {}
        for key in ("speed", "drift", "reaction", "memory"):
            out[key] = getattr(self, key) * rng.lognormal(0.0, self.spread, n)
        return out


POPULATIONS: dict[str, Explorer] = {
    # Experienced haptic explorers (the blind students): faster, steadier. The values are
    # this model's assumptions, not measurements: raised-line tracing by touch runs at a
    # few cm/s (contour following, Lederman and Klatzky, 1987); the hands' press and
    # threshold are the hands module's.
    "experienced": Explorer("experienced", speed=0.02, drift=0.0015, heading=0.10,
                            reaction=0.15, memory=0.0015),
    # Novices (blindfolded sighted students): slower, more drift, slower to react.
    "novice": Explorer("novice", speed=0.012, drift=0.003, heading=0.20, reaction=0.3,
                       memory=0.003),
}


@dataclass
class UserResults:
    """Per user (n,) arrays of one population on one condition."""

    time: np.ndarray
    """[s] Time to complete (TIME_LIMIT if not done)."""
    done: np.ndarray
    losses: np.ndarray
    """Number of losses (the tip farther than LOST_DISTANCE from the ride line)."""
    loss_time: np.ndarray
    """[s] Total time lost."""
    rms_deviation: np.ndarray
    """[m] RMS distance of the tip from the ride line while exploring."""
    dtw: np.ndarray
    """[m] Mean DTW distance between the traced path and the ride line."""
    extra: dict[str, Any] = field(default_factory=dict)


def _contact(curve: Curve, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spring force [N] (n, 3) of the primitives on tips at ``x`` and the damping matrix
    sum B n n^T (n, 3, 3) of the touching ones (for the implicit step)."""
    rel = x[:, None, :] - curve.centres[None, :, :]  # (n, k, 3)
    if curve.primitive == "sphere":
        dist = np.linalg.norm(rel, axis=-1)
        depth = curve.radius + TIP_RADIUS - dist
        normal = rel / np.maximum(dist, 1e-12)[..., None]
    else:
        axis = curve.tangents[None, :, :]
        along = np.sum(rel * axis, axis=-1, keepdims=True)
        radial = rel - along * axis
        rho = np.linalg.norm(radial, axis=-1, keepdims=True)
        ring = curve.major_radius * radial / np.maximum(rho, 1e-12)
        q = rel - ring
        qn = np.linalg.norm(q, axis=-1)
        depth = TIP_RADIUS - torus_sdf(rel, axis, curve.major_radius, curve.minor_radius)
        normal = q / np.maximum(qn, 1e-12)[..., None]
    touch = depth > 0
    w = np.where(touch, depth, 0.0)
    f = CONTACT_K * np.einsum("nk,nkc->nc", w, normal)
    damp = CONTACT_B * np.einsum("nk,nki,nkj->nij", touch.astype(float), normal, normal)
    return f, damp


def _ou(rng: np.random.Generator, shape: tuple[int, ...], std: np.ndarray | float,
        tau: float) -> np.ndarray:
    """An Ornstein-Uhlenbeck series (steps, ...) of stationary std ``std`` (broadcast)."""
    a = math.exp(-H / tau)
    out = np.empty(shape)
    w = rng.standard_normal(shape[1:])
    noise = rng.standard_normal(shape) * math.sqrt(1 - a * a)
    for i in range(shape[0]):
        w = a * w + noise[i]
        out[i] = w
    return out * std


def explore(
    spheres: Curve,
    tube: Curve,
    condition: str,
    explorer: Explorer,
    seeds: tuple[int, ...],
    time_limit: float = TIME_LIMIT,
    field_params: FieldParams | None = None,
) -> UserResults:
    """Users (one per seed) of ``explorer`` on ``condition`` (:data:`CONDITIONS`): the
    sphere curve, its tube, or the sphere curve with the magnetic field. A user's draws
    depend only on its seed and population (not on the condition): the same users try
    every condition."""
    if condition not in CONDITIONS:
        raise OptionError(f"unknown condition {condition!r}; use one of {CONDITIONS}")
    curve = tube if condition == "tube" else spheres
    fp = field_params or FieldParams()
    line = RideLine(spheres, ribbon=False)  # the tip's line: the same for both curves
    field_line = RideLine(spheres) if condition == "field" else None
    n = len(seeds)
    steps = int(round(time_limit / H))
    rngs = [np.random.default_rng([s, 13]) for s in seeds]
    par = [explorer.draw(r, 1) for r in rngs]
    p = {k: np.concatenate([q[k] for q in par]) for k in par[0]}
    memory_err = np.stack([r.normal(0.0, 1.0, 3) for r in rngs]) * p["memory"][:, None]
    normal = np.asarray(spheres.touch_normal, float)
    end_s = spheres.length - END_TOLERANCE
    x = np.tile(spheres.start_point(), (n, 1))  # guided to the start by the trainer
    v = np.zeros((n, 3))
    s_int = np.zeros(n)
    last_touch = x.copy()
    since_touch = np.zeros(n)
    search_t = np.zeros(n)
    done_at = np.full(n, np.nan)
    # The trainer has guided the stylus onto the start, the trainee pressing on it.
    press = (-explorer.press * normal if curve.primitive == "sphere" else np.zeros(3)) + np.zeros(
        (n, 3))
    dev2 = np.zeros(n)
    count = np.zeros(n)
    lost = np.zeros(n, dtype=bool)
    losses = np.zeros(n, dtype=int)
    loss_time = np.zeros(n)
    path_log = []
    eye = np.eye(3)
    alpha_press = 1.0 - math.exp(-H / 0.1)
    chunk = 1000
    for i0 in range(0, steps, chunk):
        m = min(chunk, steps - i0)
        # Each user's noises from its own generator, chunk by chunk (same for every
        # condition: the draws do not depend on what happens in the run).
        drift = np.stack([_ou(r, (m,), 1.0, explorer.drift_time) for r in rngs], axis=1)
        head = np.stack([_ou(r, (m,), 1.0, explorer.drift_time) for r in rngs], axis=1)
        drift *= p["drift"][None, :]
        head *= explorer.heading
        for j in range(m):
            i = i0 + j
            active = np.isnan(done_at)
            if not active.any():
                break
            f_c, damp = _contact(curve, x, v)
            f_f = field_force(fp, field_line, x, v) if field_line is not None else 0.0
            felt = f_c + f_f
            mag = np.linalg.norm(felt, axis=1)
            touching = mag > explorer.threshold
            since_touch = np.where(touching, 0.0, since_touch + H)
            last_touch = np.where(touching[:, None], x, last_touch)
            searching = since_touch > p["reaction"]
            w, d, t, s_now = line.locate(x)
            across = np.cross(normal, t)
            # Following: the intent runs along the line at the user's speed, at most
            # LEAD ahead of the tip, in the perceived direction; across, the hand steers
            # toward the line as it feels it, plus the drift.
            s_int = np.where(searching, s_now, np.minimum(s_int + p["speed"] * H, s_now + LEAD))
            c, sn = np.cos(head[j]), np.sin(head[j])
            perceived = c[:, None] * t + sn[:, None] * across
            steer = ((s_int - s_now)[:, None] * perceived
                     + (drift[j] - np.sum(w * across, axis=1))[:, None] * across)
            # Searching: toward a circle round the remembered last contact, growing.
            search_t = np.where(searching, search_t + H, 0.0)
            ang = 2 * np.pi * SEARCH_RATE * search_t
            circle = (last_touch + memory_err + (SEARCH_GROWTH * search_t)[:, None]
                      * (np.cos(ang)[:, None] * across + np.sin(ang)[:, None] * t))
            to_circle = circle - x
            gap = np.linalg.norm(to_circle, axis=1, keepdims=True)
            to_circle *= np.minimum(1.0, LEAD / np.maximum(gap, 1e-12))
            target = np.where(searching[:, None], to_circle, steer)
            # The press: into the surface it touches (against the contact force); else
            # (the field's pull alone, searching) down onto where the surface was
            # (-touch_normal; a tube has no such side: none). The pull is followed, not
            # pressed against.
            down = -explorer.press * normal if curve.primitive == "sphere" else np.zeros(3)
            c_mag = np.linalg.norm(f_c, axis=1)
            want = np.where((c_mag > explorer.threshold)[:, None],
                            -explorer.press * f_c / np.maximum(c_mag, 1e-12)[:, None], down)
            press += alpha_press * (want - press)
            f_hand = HAND_K * target - HAND_B * v + press
            # Implicit contact damping: (M + h sum B n n^T) v+ = M v + h F.
            rhs = MASS * v + H * (f_hand + f_c + f_f)
            v_new = np.linalg.solve(MASS * eye[None] + H * damp, rhs[..., None])[..., 0]
            v = np.where(active[:, None], v_new, v)
            x = x + H * v * active[:, None]
            # Metrics.
            dev2 += np.where(active, d**2, 0.0)
            count += active
            now_lost = (d > LOST_DISTANCE) & active
            losses += now_lost & ~lost
            loss_time += np.where(now_lost, H, 0.0)
            lost = now_lost
            if i % 20 == 0:
                path_log.append(np.where(active[:, None], x, np.nan))
            finished = active & (s_now > end_s) & (d < LOST_DISTANCE)
            done_at = np.where(finished, (i + 1) * H, done_at)
        if not np.isnan(done_at).any():
            break
    done = ~np.isnan(done_at)
    paths = np.stack(path_log, axis=1)  # (n, k, 3)
    ride = spheres.ride_point_at(np.linspace(0.0, spheres.length, 200))
    dtw = np.array([dtw_distance(pth[~np.isnan(pth[:, 0])], ride) for pth in paths])
    return UserResults(
        time=np.where(done, done_at, time_limit), done=done, losses=losses,
        loss_time=loss_time, rms_deviation=np.sqrt(dev2 / np.maximum(count, 1)), dtw=dtw,
        extra={"seeds": seeds, "condition": condition, "population": explorer.name},
    )


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping between point sequences ``a`` (n, 3) and ``b`` (m, 3) [m]:
    the least total distance of a monotone alignment of both from start to end, divided
    by the alignment's length (a mean distance, m): how unlike the curve the traced shape
    is, whatever the timing (the training metric of e.g. Feygin et al., 2002)."""
    if len(a) == 0 or len(b) == 0:
        return math.nan
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    steps = np.zeros((n + 1, m + 1))
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        row = cost[i - 1]
        # The row's recursion acc[i, j] = c + min(acc[i-1, j-1], acc[i-1, j], acc[i, j-1])
        # has a running term; loop over j (the rows are short: the curve's 200 points).
        prev = acc[i - 1]
        cur = acc[i]
        sp, sc = steps[i - 1], steps[i]
        for j in range(1, m + 1):
            best, k = prev[j - 1], sp[j - 1]
            if prev[j] < best:
                best, k = prev[j], sp[j]
            if cur[j - 1] < best:
                best, k = cur[j - 1], sc[j - 1]
            cur[j] = row[j - 1] + best
            sc[j] = k + 1
    return float(acc[n, m] / steps[n, m])


def summarize(results: UserResults) -> dict[str, float]:
    """Mean and std over users of each measure (times in s, lengths in mm)."""
    out: dict[str, float] = {"n": float(len(results.time)),
                             "completed": float(results.done.mean())}
    for key, scale in (("time", 1.0), ("losses", 1.0), ("loss_time", 1.0),
                       ("rms_deviation", 1e3), ("dtw", 1e3)):
        v = np.asarray(getattr(results, key), dtype=float) * scale
        out[f"{key}_mean"] = float(np.nanmean(v))
        out[f"{key}_std"] = float(np.nanstd(v))
    return out


def run_study(
    spheres: Curve, tube: Curve, n_users: int = 8, seed: int = 0,
    populations: dict[str, Explorer] | None = None, time_limit: float = TIME_LIMIT,
    conditions: tuple[str, ...] = CONDITIONS,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, dict[str, dict[str, float]]]:
    """Summaries by population and condition; users seed, seed + 1, ... per population
    (population k offset by 1000 k), the same users on every condition.
    ``progress(done, total)`` is told after each population and condition."""
    pops = populations or POPULATIONS
    tick = progress or (lambda done, total: None)
    total = len(pops) * len(conditions)
    out: dict[str, dict[str, dict[str, float]]] = {}
    tick(0, total)
    for k, (name, explorer) in enumerate(pops.items()):
        seeds = tuple(seed + 1000 * k + u for u in range(n_users))
        out[name] = {}
        for cond in conditions:
            res = explore(spheres, tube, cond, explorer, seeds, time_limit)
            out[name][cond] = summarize(res)
            tick(k * len(conditions) + len(out[name]), total)
    return out


def reductions(summary: dict[str, dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Per population: how much shorter [%] the mean time is with the tube and with the
    field than with the spheres alone."""
    out = {}
    for name, by_cond in summary.items():
        base = by_cond["spheres"]["time_mean"]
        out[name] = {c: 100.0 * (1.0 - by_cond[c]["time_mean"] / base)
                     for c in by_cond if c != "spheres"}
    return out


def with_parameter(explorer: Explorer, name: str, factor: float) -> Explorer:
    """``explorer`` with one parameter scaled (for the sensitivity sweep)."""
    return replace(explorer, **{name: getattr(explorer, name) * factor})
