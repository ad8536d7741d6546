"""Models of the two people: the trainer's hand on the master, the trainee's on the slave.

Both hands are the lumped second-order arm/hand model common in haptics: a mass welded to
the stylus (added to the scene as ``<role>/hand``, see :mod:`telehaptic_mj.world.scene`) and a
spring-damper to where the person means the stylus to be. The default values are one
participant's fit in Scientific Reports 5:18004 (2015), "Haptic perception of force
magnitude and its relation to postural arm dynamics in 3D", Fig. 3: M = 0.554 kg,
B = 6.45 N s/m, K = 135 N/m.

* The trainer moves the master's tip along the curve: the intent point runs along the path
  the tip rides on (see :meth:`telehaptic_mj.world.curves.Curve.ride_offset`), back and forth
  at a set speed with minimum-jerk timing over each pass (:class:`TrainerPlan`), pressed
  ``press_depth`` into the surface so the trainer feels the objects.
* The trainee holds the slave and goes with it, but wanders (a seeded Ornstein-Uhlenbeck
  offset of the intent) and now and then pushes off the path (seeded smooth force pulses
  across the path), as the thesis's blind users did (Section 5.2.4).

All per-step methods work on arrays with a leading axis of simulations and write into
preallocated outputs; the random parts are drawn once, before the run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from telehaptic_mj.errors import OptionError


@njit(cache=True)
def _impedance_kernel(
    k: float,
    b: float,
    target: np.ndarray,
    target_vel: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    out: np.ndarray,
) -> None:
    """out = K (target - x) + B (target_vel - v) for (n_sim, 3) tips; target (3,)."""
    for a in range(x.shape[0]):
        for c in range(3):
            out[a, c] = k * (target[c] - x[a, c]) + b * (target_vel[c] - v[a, c])


@njit(cache=True)
def _trainee_kernel(
    k: np.ndarray,
    b: np.ndarray,
    wander: np.ndarray,
    push: np.ndarray,
    v: np.ndarray,
    f_env: np.ndarray,
    press_force: float,
    press_alpha: float,
    threshold: float,
    press: np.ndarray,
    out: np.ndarray,
) -> None:
    """out = K w - B v + p + c for (n_sim, 3), with K ``k`` and B ``b`` per simulation
    (n_sim,): the trainee's wander, damping, pushes and contour-following press ``c``,
    which follows press_force * (-f_env / |f_env|) while the felt force |f_env| exceeds
    ``threshold`` (0 otherwise) with the first-order lag c += press_alpha (target - c)."""
    for a in range(v.shape[0]):
        mag = np.sqrt(f_env[a, 0] ** 2 + f_env[a, 1] ** 2 + f_env[a, 2] ** 2)
        scale = -press_force / mag if mag > threshold else 0.0
        for c in range(3):
            press[a, c] += press_alpha * (scale * f_env[a, c] - press[a, c])
            out[a, c] = k[a] * wander[a, c] - b[a] * v[a, c] + push[a, c] + press[a, c]


@dataclass(frozen=True)
class HandImpedance:
    """Mass [kg], stiffness [N/m] and damping [N s/m] of a hand holding a stylus."""

    mass: float = 0.554
    stiffness: float = 135.0
    damping: float = 6.45

    def __post_init__(self) -> None:
        for name in ("mass", "stiffness", "damping"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise OptionError(f"hand {name} must be finite and >= 0, got {v!r}")


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 10u^3 - 15u^4 + 6u^5 for u in [0, 1] (clipped)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u))


def min_jerk_rate(u: np.ndarray) -> np.ndarray:
    """d/du of :func:`min_jerk`."""
    inside = (u > 0.0) & (u < 1.0)
    return np.where(inside, 30.0 * u**2 * (1.0 - u) ** 2, 0.0)


PASS_TIME = 11.0
"""[s] One pass over the whole path at speed 1: the thesis's 12 s run (its Chapter 5
figures) less its 0.5 s rests at the two ends."""
MAX_SPEED = 10.0
"""Fastest trainer accepted, in units of the thesis's speed: a pass in 1.1 s, a peak
intent speed of 1.875 L / 1.1 s for a path of length L (minimum jerk)."""


@dataclass(frozen=True)
class TrainerPlan:
    """When and how fast the trainer's intent moves along the path. Times in [s].

    The intent rests ``hold_start`` at the path's start, then traces the whole path forward
    in ``pass_time`` = :data:`PASS_TIME` / ``speed`` with minimum-jerk timing, rests
    ``hold_turn`` at the end (a person reversing), traces it back in ``pass_time``, rests
    ``hold_turn`` at the start, and so on until ``duration`` ends, which may fall in the
    middle of a pass. ``speed`` is dimensionless: 1 is the thesis's trainer, one pass in
    11 s. With the defaults (12 s, speed 1) the plan is the thesis's: rest 0.5 s, one pass,
    rest 0.5 s.
    """

    duration: float = 12.0
    speed: float = 1.0
    hold_start: float = 0.5
    hold_turn: float = 0.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise OptionError(f"duration must be > 0 s, got {self.duration!r}")
        if not (np.isfinite(self.speed) and 0 < self.speed <= MAX_SPEED):
            raise OptionError(f"speed must be in (0, {MAX_SPEED:g}], got {self.speed!r}")
        for name in ("hold_start", "hold_turn"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise OptionError(f"trainer {name} must be finite and >= 0 s, got {v!r}")

    @property
    def pass_time(self) -> float:
        """Time of one pass over the whole path [s]."""
        return PASS_TIME / self.speed

    def progress(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the intent is at times ``t`` (k,) [s]: the fraction of the path done,
        s/L in [0, 1] (k,), its rate d(s/L)/dt [1/s] (k,), and the leg (k,) int: 0 before
        the first pass, 1, 2, ... for the passes (odd forward, even back) and the rest
        that follows each.

        With T the pass time, c = T + ``hold_turn`` and tau = t - ``hold_start``, the leg
        is floor(tau / c) + 1 and u = (tau - (leg - 1) c) / T; the progress is
        min_jerk(u) on a forward leg and 1 - min_jerk(u) on a way back (u > 1 is the
        rest, u < 0 the start's). Inside the first two legs tau is used unreduced, so
        the first pass is bit for bit (t - hold_start) / T, the thesis's formula.
        """
        t = np.asarray(t, dtype=float)
        span = self.pass_time
        cycle = span + self.hold_turn
        tau = t - self.hold_start
        leg = np.where(tau < 0.0, 0, np.floor(tau / cycle).astype(np.int64) + 1)
        # Local time in the leg; tau itself on the first leg (no rounding from reducing).
        local = np.where(leg <= 1, tau, tau - (leg - 1) * cycle)
        u = local / span
        back = (leg > 0) & (leg % 2 == 0)
        fwd_prog = min_jerk(u)
        prog = np.where(back, 1.0 - fwd_prog, fwd_prog)
        rate = min_jerk_rate(u) / span
        rate = np.where(back, -rate, rate)
        return prog, rate, leg


class TrainerHand:
    """Impedance from the trainer's intent to the master tip, along the curve.

    ``target`` (n_steps, 3) and ``target_vel`` (n_steps, 3) are the intent point and its
    velocity [m, m/s], computed once for the whole run.
    """

    def __init__(
        self,
        path_points: np.ndarray,
        path_vel: np.ndarray,
        impedance: HandImpedance,
    ) -> None:
        self.target = np.ascontiguousarray(path_points, dtype=float)
        self.target_vel = np.ascontiguousarray(path_vel, dtype=float)
        self.k = impedance.stiffness
        self.b = impedance.damping
        self.tangent: np.ndarray | None = None
        """Unit path tangent at the intent point per step (n_steps, 3), for a curve, in
        the direction of increasing arc length (on the way back too)."""
        self.leg: np.ndarray | None = None
        """The plan's leg per step (n_steps,) int (:meth:`TrainerPlan.progress`): 0 the
        first rest, odd forward passes, even passes back, each with the rest after it."""

    @classmethod
    def along_curve(
        cls,
        curve: object | None,
        plan: TrainerPlan,
        n_steps: int,
        timestep: float,
        tip_radius: float,
        press_depth: float,
        impedance: HandImpedance,
        free_path: np.ndarray | None = None,
    ) -> TrainerHand:
        """The intent for a run of ``n_steps``: along ``curve`` (or ``free_path`` (k, 3)),
        timed by ``plan`` (:meth:`TrainerPlan.progress`).

        For a sphere curve the intent rides ``press_depth`` [m] inside the surface the tip
        touches; for a tube it runs along the tube's centre line. ``tangent`` is the
        path's unit tangent at the intent point, in the direction of increasing arc
        length whichever way the intent travels (``leg``): what lies across the path is
        the same both ways.
        """
        t = np.arange(n_steps) * timestep
        prog, prog_rate, leg = plan.progress(t)
        if curve is not None:
            length = curve.length
            s = prog * length
            pts, tan = curve.point_and_tangent_at(s)
            offset = curve.ride_offset(tip_radius)
            normal = np.asarray(curve.touch_normal, dtype=float)
            if offset > 0.0:
                pts = pts + (offset - press_depth) * normal
            vel = tan * (prog_rate * length)[:, None]
            hand = cls(pts, vel, impedance)
            hand.tangent = tan
            hand.leg = leg
            return hand
        else:
            if free_path is None:
                raise OptionError("a free-space run needs a path for the trainer to follow")
            # Piecewise-linear path in free space, by arc length.
            seg = np.linalg.norm(np.diff(free_path, axis=0), axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            s = prog * cum[-1]
            pts = np.stack([np.interp(s, cum, free_path[:, i]) for i in range(3)], axis=1)
            vel = np.gradient(pts, timestep, axis=0)
        hand = cls(pts, vel, impedance)
        hand.leg = leg
        return hand

    def force(self, step: int, x_tip: np.ndarray, v_tip: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Force of the hand on the master tip [N], shape (n_sim, 3), written to ``out``.

        ``x_tip``, ``v_tip``: (n_sim, 3) tip position [m] and velocity [m/s].
        """
        _impedance_kernel(self.k, self.b, self.target[step], self.target_vel[step], x_tip, v_tip,
                          out)
        return out


@dataclass(frozen=True)
class TraineeBehaviour:
    """How the trainee wanders and pushes (seeded).

    ``wander_std`` [m] and ``wander_time`` [s]: stationary std and correlation time of the
    intent's offset from the stylus. A run holds round(``push_rate`` x duration) pushes
    ([1/s]; a fixed count, so every run meets them) at seeded uniform times, one at a time
    (they never overlap); each is a raised-cosine force pulse of peak ``push_force`` [N]
    (scaled by a uniform factor in [0.75, 1]) and length ``push_time`` [s], across the path
    with a random sign.
    """

    wander_std: float = 0.001
    wander_time: float = 0.4
    push_rate: float = 0.25
    push_force: float = 1.2
    push_time: float = 0.6
    press_force: float = 0.3
    """[N] How hard the trainee presses into a surface it feels (contour following)."""
    press_time: float = 0.1
    """[s] Time constant of the press following what the hand feels (a reaction time)."""
    press_threshold: float = 0.02
    """[N] The smallest contact force the hand reacts to."""

    def __post_init__(self) -> None:
        for name in ("wander_std", "wander_time", "push_rate", "push_force", "push_time",
                     "press_force", "press_time", "press_threshold"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise OptionError(f"trainee {name} must be finite and >= 0, got {v!r}")
        if self.wander_time == 0 or self.push_time == 0 or self.press_time == 0:
            raise OptionError("trainee wander_time, push_time and press_time must be > 0")


class TraineeHand:
    """The trainee's hand on the slave tip: goes along, wanders, pushes off the path.

    Force on the tip: F = K w(t) - B v_tip + p(t), with w the wander offset of the intent
    from the stylus (the trainee goes with the guidance) and p the push pulses; both are
    drawn up front: ``wander`` and ``push`` of shape (n_steps, n_sim, 3) [m], [N].
    ``impedance`` is the hand of every simulation, or one per simulation (a batch whose
    rows differ in the trainee's stiffness and damping; the mass is the scene's).
    """

    def __init__(
        self,
        wander: np.ndarray,
        push: np.ndarray,
        impedance: HandImpedance | Sequence[HandImpedance],
        behaviour: TraineeBehaviour | None = None,
        timestep: float = 0.001,
    ) -> None:
        b = behaviour or TraineeBehaviour()
        self.wander = wander
        self.push = push
        n_sim = wander.shape[1]
        rows = [impedance] * n_sim if isinstance(impedance, HandImpedance) else list(impedance)
        if len(rows) != n_sim:
            raise OptionError(f"{len(rows)} trainee hands for a batch of {n_sim} simulations")
        self.k = np.array([r.stiffness for r in rows], dtype=float)
        """[N/m] per simulation, (n_sim,)."""
        self.b = np.array([r.damping for r in rows], dtype=float)
        """[N s/m] per simulation, (n_sim,)."""
        self.press_force = b.press_force
        self.press_alpha = 1.0 - np.exp(-timestep / b.press_time)
        self.press_threshold = b.press_threshold
        self.press = np.zeros(wander.shape[1:])
        """The contour-following press [N], (n_sim, 3): the hand's state."""

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        n_steps: int,
        n_sim: int,
        timestep: float,
        behaviour: TraineeBehaviour,
        impedance: HandImpedance,
        across: np.ndarray,
    ) -> TraineeHand:
        """Draw a run's wander and pushes. ``across`` (n_steps, 3): unit vectors across the
        path at each step (the directions a push takes, with a random sign per push)."""
        # Ornstein-Uhlenbeck, exact discretisation: w+ = a w + s sqrt(1 - a^2) xi.
        a = np.exp(-timestep / behaviour.wander_time)
        scale = behaviour.wander_std * np.sqrt(1 - a * a)
        noise = rng.standard_normal((n_steps, n_sim, 3))
        noise *= scale  # in place: a long run's draw is tens of MB
        wander = np.empty((n_steps, n_sim, 3))
        w = rng.standard_normal((n_sim, 3)) * behaviour.wander_std
        for i in range(n_steps):  # once per run, not per control step
            w = a * w + noise[i]
            wander[i] = w
        push = np.zeros((n_steps, n_sim, 3))
        duration = n_steps * timestep
        width = int(round(behaviour.push_time / timestep))
        pulse = 0.5 * (1.0 - np.cos(2.0 * np.pi * np.arange(width) / max(width - 1, 1)))
        for sim in range(n_sim):
            # One push at a time (a hand does not start a second push mid-push): the
            # starts are sorted uniform draws over the time the pushes leave free, each
            # shifted by the pushes before it, so pulses never overlap.
            n_push = min(int(round(behaviour.push_rate * duration)), n_steps // width)
            free = n_steps - n_push * width
            starts = np.sort(rng.integers(0, free + 1, size=n_push)) + width * np.arange(n_push)
            for start in starts:
                sign = rng.choice((-1.0, 1.0))
                peak = behaviour.push_force * rng.uniform(0.75, 1.0)
                stop = min(start + width, n_steps)
                shape = sign * peak * pulse[: stop - start]
                push[start:stop, sim] += shape[:, None] * across[start:stop]
        return cls(wander, push, impedance, behaviour, timestep)

    def force(
        self,
        step: int,
        x_tip: np.ndarray,
        v_tip: np.ndarray,
        f_env: np.ndarray,
        out: np.ndarray,
    ) -> np.ndarray:
        """Force of the hand on the slave tip [N], shape (n_sim, 3), written to ``out``.

        ``x_tip``, ``v_tip``: (n_sim, 3) tip position [m] and velocity [m/s]; ``f_env``
        (n_sim, 3): the environment's force on the tip [N], what the hand feels of the
        surfaces."""
        _trainee_kernel(self.k, self.b, self.wander[step], self.push[step], v_tip, f_env,
                        self.press_force, self.press_alpha, self.press_threshold, self.press, out)
        return out
