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
preallocated outputs. The plans (the trainer's intent, the trainee's wander and pushes) are
made :data:`PLAN_CHUNK` steps at a time as the run reaches them, so a run's memory does not
grow with its length; the random streams are drawn in the order a whole-run draw takes them,
so the numbers are the same whatever the chunk.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.errors import OptionError
from telehaptic_mj.world.curves import _CHUNK as _CURVE_CHUNK

PLAN_CHUNK = _CURVE_CHUNK
"""Steps of a hand's plan made at a time (8.2 s at 1 kHz; the first chunk is made before
the first step, so its size is start-up time). The curve's arc-length inversion batch, so
every step's inversion runs in the same batch of steps as in a whole-run evaluation
(numpy's vectorised loops then see the same arrays)."""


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


@njit(cache=True)
def slave_hand_kernel(step: int, args: tuple, x: np.ndarray, v: np.ndarray, f_env: np.ndarray,
                      out: np.ndarray) -> None:
    """The force of the hand on the slave tip at ``step`` [N] (n_sim, 3), written to
    ``out``, for the laws of :func:`slave_hand_args` (``x``, ``v``, ``f_env``: the tip's
    position [m], velocity [m/s] and the environment's force on it [N], (n_sim, 3))."""
    (mode, k, b, wander, push, c0, press_force, press_alpha, press_threshold, press, anchor,
     k_s, b_s) = args
    r = step - c0
    if mode == 0:
        _trainee_kernel(k, b, wander[r], push[r], v, f_env, press_force, press_alpha,
                        press_threshold, press, out)
    else:
        for a in range(x.shape[0]):
            for c in range(3):
                f = k_s * (anchor[c] - x[a, c]) + b_s * (0.0 - v[a, c])
                out[a, c] = f + push[r, a, c]


def slave_hand_args(
    mode: int,
    *,
    push: np.ndarray,
    c0: int = 0,
    k: np.ndarray | None = None,
    b: np.ndarray | None = None,
    wander: np.ndarray | None = None,
    press_force: float = 0.0,
    press_alpha: float = 0.0,
    press_threshold: float = 0.0,
    press: np.ndarray | None = None,
    anchor: np.ndarray | None = None,
    k_s: float = 0.0,
    b_s: float = 0.0,
) -> tuple:
    """The arguments of :func:`slave_hand_kernel`, one layout for every slave-side hand
    (the compiled loop is compiled once for all of them). ``push`` (L, n_sim, 3) [N]: the
    pushes of steps [c0, c0 + L).

    * mode 0, the trainee (:class:`TraineeHand`): F = K w - B v + p + c with ``k``, ``b``
      (n_sim,), the wander ``wander`` (L, n_sim, 3) [m] and the press state ``press``
      (n_sim, 3), updated in place;
    * mode 1, a probe: F = K_s (anchor - x) - B_s v + p, ``anchor`` (3,) [m].

    Unused arrays are empty placeholders of the right type."""
    n = push.shape[1]
    f = np.float64

    def arr(a: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
        return np.zeros(shape) if a is None else np.ascontiguousarray(a, dtype=f)

    return (int(mode), arr(k, (n,)), arr(b, (n,)), arr(wander, (1, n, 3)),
            np.ascontiguousarray(push, dtype=f), int(c0), float(press_force),
            float(press_alpha), float(press_threshold),
            press if press is not None else np.zeros((n, 3)), arr(anchor, (3,)),
            float(k_s), float(b_s))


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

    The intent point and its velocity [m, m/s] per step come from a plan of the whole run
    (``target``, ``target_vel`` (n_steps, 3)), or, for :meth:`along_curve`, are made
    :data:`PLAN_CHUNK` steps at a time as :meth:`force` reaches them (the attributes then
    make the whole run's on demand: for inspection, not for the loop).
    """

    def __init__(
        self,
        path_points: np.ndarray,
        path_vel: np.ndarray,
        impedance: HandImpedance,
    ) -> None:
        target = np.ascontiguousarray(path_points, dtype=float)
        vel = np.ascontiguousarray(path_vel, dtype=float)
        self.k = impedance.stiffness
        self.b = impedance.damping
        self.n_steps = target.shape[0]
        self._make: Callable[[int, int], tuple[np.ndarray, ...]] | None = None
        # The chunk held: steps [_c0, _c1) of the intent, its velocity, tangent and leg.
        self._c0, self._c1 = 0, self.n_steps
        self._chunk: tuple[np.ndarray, ...] = (target, vel, None, None)

    @classmethod
    def _planned(
        cls, make: Callable[[int, int], tuple[np.ndarray, ...]], n_steps: int,
        impedance: HandImpedance,
    ) -> TrainerHand:
        """A hand whose plan ``make(c0, c1)`` (intent, velocity, tangent, leg of steps
        [c0, c1)) is made chunk by chunk."""
        hand = cls(np.zeros((0, 3)), np.zeros((0, 3)), impedance)
        hand.n_steps, hand._make = n_steps, make
        hand._c0 = hand._c1 = 0
        return hand

    def chunk(self, step: int) -> tuple[np.ndarray, ...]:
        """The plan's chunk holding ``step``: (first step, intent (k, 3) [m], its velocity
        (k, 3) [m/s], unit tangent (k, 3) or None, leg (k,) or None)."""
        if not self._c0 <= step < self._c1:
            if self._make is None:
                raise IndexError(f"step {step} is outside the plan's {self.n_steps} steps")
            c0 = step - step % PLAN_CHUNK
            c1 = min(c0 + PLAN_CHUNK, self.n_steps)
            self._chunk = self._make(c0, c1)
            self._c0, self._c1 = c0, c1
        return (self._c0, *self._chunk)

    def tangent_between(self, c0: int, c1: int) -> np.ndarray | None:
        """The unit tangents of steps [c0, c1) (k, 3) (None: no curve): the chunk held
        when it is that one, made afresh otherwise."""
        if (c0, c1) == (self._c0, self._c1):
            return self._chunk[2]
        if self._make is None:
            tan = self._chunk[2]
            return None if tan is None else tan[c0:c1]
        return self._make(c0, c1)[2]

    def _whole(self, k: int) -> np.ndarray | None:
        if self._make is None:
            return self._chunk[k]
        return self._make(0, self.n_steps)[k]

    @property
    def target(self) -> np.ndarray:
        """The intent point of every step (n_steps, 3) [m]."""
        return self._whole(0)

    @property
    def target_vel(self) -> np.ndarray:
        """The intent's velocity at every step (n_steps, 3) [m/s]."""
        return self._whole(1)

    @property
    def tangent(self) -> np.ndarray | None:
        """Unit path tangent at the intent point per step (n_steps, 3), for a curve, in the
        direction of increasing arc length (on the way back too)."""
        return self._whole(2)

    @property
    def leg(self) -> np.ndarray | None:
        """The plan's leg per step (n_steps,) int (:meth:`TrainerPlan.progress`): 0 the
        first rest, odd forward passes, even passes back, each with the rest after it."""
        return self._whole(3)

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
        the same both ways. Along a curve every step's values depend on its time alone,
        so the plan is made in chunks; along ``free_path`` (velocities by central
        differences over the whole path) it is made whole.
        """
        if curve is not None:
            length = curve.length
            offset = curve.ride_offset(tip_radius)
            normal = np.asarray(curve.touch_normal, dtype=float)

            def make(c0: int, c1: int) -> tuple[np.ndarray, ...]:
                t = np.arange(c0, c1) * timestep
                prog, prog_rate, leg = plan.progress(t)
                pts, tan = curve.point_and_tangent_at(prog * length)
                if offset > 0.0:
                    pts = pts + (offset - press_depth) * normal
                vel = tan * (prog_rate * length)[:, None]
                return pts, vel, tan, leg

            return cls._planned(make, n_steps, impedance)
        if free_path is None:
            raise OptionError("a free-space run needs a path for the trainer to follow")
        t = np.arange(n_steps) * timestep
        prog, _, leg = plan.progress(t)
        # Piecewise-linear path in free space, by arc length.
        seg = np.linalg.norm(np.diff(free_path, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s = prog * cum[-1]
        pts = np.stack([np.interp(s, cum, free_path[:, i]) for i in range(3)], axis=1)
        vel = np.gradient(pts, timestep, axis=0)
        hand = cls(pts, vel, impedance)
        hand._chunk = (hand._chunk[0], hand._chunk[1], None, leg)
        return hand

    def kernel_args(self, step: int) -> tuple[tuple, int]:
        """What the compiled loop needs from ``step`` to the end of the plan's chunk that
        holds it: ((K [N/m], B [N s/m], the chunk's intent (L, 3) [m] and its velocity
        (L, 3) [m/s], the chunk's first step), the step after the chunk). The compiled
        loop applies :meth:`force`'s law (``telehaptic_mj.engine.loop``)."""
        if not self._c0 <= step < self._c1:
            self.chunk(step)
        target = np.ascontiguousarray(self._chunk[0], dtype=float)
        vel = np.ascontiguousarray(self._chunk[1], dtype=float)
        return (float(self.k), float(self.b), target, vel, int(self._c0)), int(self._c1)

    def force(self, step: int, x_tip: np.ndarray, v_tip: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Force of the hand on the master tip [N], shape (n_sim, 3), written to ``out``.

        ``x_tip``, ``v_tip``: (n_sim, 3) tip position [m] and velocity [m/s].
        """
        if not self._c0 <= step < self._c1:
            self.chunk(step)
        target, vel = self._chunk[0], self._chunk[1]
        k = step - self._c0
        _impedance_kernel(self.k, self.b, target[k], vel[k], x_tip, v_tip, out)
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


class TraineeDraw:
    """One generator's share of the trainee: the wander and pushes of ``n_sim``
    simulations, made chunk by chunk in the order a whole-run draw takes its numbers.

    A whole-run draw takes, from ``rng``: the wander's noise (n_steps, n_sim, 3) standard
    normals, the wander's start (n_sim, 3), then each simulation's push starts, and each
    push's sign and peak. Splitting a draw of standard normals into consecutive draws gives
    the same numbers (numpy's generators fill arrays element by element), so the draw
    steps a copy of ``rng`` over the noise up front (drawn and dropped, a chunk at a time)
    to take the later numbers where the whole draw takes them, and keeps a copy of the
    generator from before the noise to draw it again chunk by chunk as the run goes. The
    wander's recursion carries its state across chunks. ``across(c0, c1)``: the unit
    vectors across the path of steps [c0, c1) (k, 3).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        n_steps: int,
        n_sim: int,
        timestep: float,
        behaviour: TraineeBehaviour,
        across: Callable[[int, int], np.ndarray],
    ) -> None:
        self.n_steps, self.n_sim, self.across = n_steps, n_sim, across
        # Ornstein-Uhlenbeck, exact discretisation: w+ = a w + s sqrt(1 - a^2) xi.
        self.a = np.exp(-timestep / behaviour.wander_time)
        self.scale = behaviour.wander_std * np.sqrt(1 - self.a * self.a)
        self._noise_start = copy.deepcopy(rng)
        for c0 in range(0, n_steps, PLAN_CHUNK):
            rng.standard_normal((min(PLAN_CHUNK, n_steps - c0), n_sim, 3))
        self._w0 = rng.standard_normal((n_sim, 3)) * behaviour.wander_std
        duration = n_steps * timestep
        width = int(round(behaviour.push_time / timestep))
        self.pulse = 0.5 * (1.0 - np.cos(2.0 * np.pi * np.arange(width) / max(width - 1, 1)))
        self.width = width
        self.starts: list[np.ndarray] = []
        """Each simulation's push starts [steps], sorted (n_push,) int."""
        self.amps: list[np.ndarray] = []
        """Each simulation's push sign times peak [N] (n_push,)."""
        for _ in range(n_sim):
            # One push at a time (a hand does not start a second push mid-push): the
            # starts are sorted uniform draws over the time the pushes leave free, each
            # shifted by the pushes before it, so pulses never overlap.
            n_push = min(int(round(behaviour.push_rate * duration)), n_steps // width)
            free = n_steps - n_push * width
            starts = np.sort(rng.integers(0, free + 1, size=n_push)) + width * np.arange(n_push)
            amps = np.empty(n_push)
            for j in range(n_push):
                sign = rng.choice((-1.0, 1.0))
                amps[j] = sign * (behaviour.push_force * rng.uniform(0.75, 1.0))
            self.starts.append(starts)
            self.amps.append(amps)
        self.reset()

    def reset(self) -> None:
        """Back to the run's first step."""
        self._rng = copy.deepcopy(self._noise_start)
        self._w = self._w0
        self.next = 0  # the first step of the next chunk

    def _wander(self, n: int) -> np.ndarray:
        """The next ``n`` steps of wander (n, n_sim, 3) [m]."""
        noise = self._rng.standard_normal((n, self.n_sim, 3))
        noise *= self.scale  # in place: no second copy of the chunk
        wander = noise  # each row overwritten after its noise is used
        w = self._w
        for i in range(n):  # once per chunk, not per control step
            w = self.a * w + noise[i]
            wander[i] = w
        self._w = w
        return wander

    def _push(self, c0: int, c1: int) -> np.ndarray:
        """The pushes of steps [c0, c1) (k, n_sim, 3) [N]."""
        push = np.zeros((c1 - c0, self.n_sim, 3))
        across = None
        for sim in range(self.n_sim):
            starts, amps = self.starts[sim], self.amps[sim]
            for j in range(np.searchsorted(starts, c0 - self.width, side="right"),
                           np.searchsorted(starts, c1, side="left")):
                start = int(starts[j])
                stop = min(start + self.width, self.n_steps)
                lo, hi = max(start, c0), min(stop, c1)
                if lo >= hi:
                    continue
                if across is None:
                    across = self.across(c0, c1)
                shape = amps[j] * self.pulse[lo - start : hi - start]
                push[lo - c0 : hi - c0, sim] += shape[:, None] * across[lo - c0 : hi - c0]
        return push

    def make(self, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        """The wander [m] and pushes [N] of steps [c0, c1), each (k, n_sim, 3). Chunks come
        in order; an earlier ``c0`` starts the streams again from the run's start."""
        if c0 < self.next:
            self.reset()
        while self.next < c0:  # a chunk skipped: its noise is drawn all the same
            self._wander(min(PLAN_CHUNK, c0 - self.next))
            self.next = min(self.next + PLAN_CHUNK, c0)
        wander = self._wander(c1 - c0)
        self.next = c1
        return wander, self._push(c0, c1)


class TraineeHand:
    """The trainee's hand on the slave tip: goes along, wanders, pushes off the path.

    Force on the tip: F = K w(t) - B v_tip + p(t), with w the wander offset of the intent
    from the stylus (the trainee goes with the guidance) and p the push pulses, of shape
    (n_steps, n_sim, 3) [m], [N]: given whole (``wander``, ``push``), or drawn
    :data:`PLAN_CHUNK` steps at a time from :class:`TraineeDraw` as :meth:`force` reaches
    them (:meth:`streamed`; ``wander`` and ``push`` then draw the whole run's on demand,
    for inspection). ``impedance`` is the hand of every simulation, or one per simulation
    (a batch whose rows differ in the trainee's stiffness and damping; the mass is the
    scene's).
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
        self.n_steps = wander.shape[0]
        self._draws: list[TraineeDraw] | None = None
        self._passive = False
        self._c0, self._c1 = 0, self.n_steps
        self._wander, self._push = wander, push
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
    def streamed(
        cls,
        draws: Sequence[TraineeDraw],
        impedance: HandImpedance | Sequence[HandImpedance],
        behaviour: TraineeBehaviour | None = None,
        timestep: float = 0.001,
        passive: bool = False,
    ) -> TraineeHand:
        """A hand whose simulations take their wander and pushes from ``draws`` in order
        (each draw's ``n_sim`` simulations, side by side), chunk by chunk. ``passive``: no
        wander and no pushes (the trainee goes along; the draws give only the shape)."""
        n_steps = draws[0].n_steps
        n_sim = sum(d.n_sim for d in draws)
        hand = cls(np.zeros((0, n_sim, 3)), np.zeros((0, n_sim, 3)), impedance, behaviour,
                   timestep)
        hand.n_steps, hand._draws, hand._passive = n_steps, list(draws), passive
        hand._c0 = hand._c1 = 0
        return hand

    def _make(self, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        """The wander and pushes of steps [c0, c1) (k, n_sim, 3), from the draws."""
        shape = (c1 - c0, self.press.shape[0], 3)
        if self._passive:
            return np.zeros(shape), np.zeros(shape)
        parts = [d.make(c0, c1) for d in self._draws]
        if len(parts) == 1:
            return parts[0]
        return (np.concatenate([p[0] for p in parts], axis=1),
                np.concatenate([p[1] for p in parts], axis=1))

    def _whole(self, k: int) -> np.ndarray:
        if self._draws is None:
            return (self._wander, self._push)[k]
        out = self._make(0, self.n_steps)[k]
        # The loop's chunk is made again from the start when it next needs one.
        self._c0 = self._c1 = 0
        return out

    @property
    def wander(self) -> np.ndarray:
        """The wander offset of every step (n_steps, n_sim, 3) [m]."""
        return self._whole(0)

    @property
    def push(self) -> np.ndarray:
        """The push force of every step (n_steps, n_sim, 3) [N]."""
        return self._whole(1)

    def chunk(self, step: int) -> tuple[int, np.ndarray, np.ndarray]:
        """The chunk holding ``step``: (first step, wander (k, n_sim, 3) [m], pushes
        (k, n_sim, 3) [N])."""
        if not self._c0 <= step < self._c1:
            if self._draws is None:
                raise IndexError(f"step {step} is outside the plan's {self.n_steps} steps")
            c0 = step - step % PLAN_CHUNK
            c1 = min(c0 + PLAN_CHUNK, self.n_steps)
            self._wander, self._push = self._make(c0, c1)
            self._c0, self._c1 = c0, c1
        return self._c0, self._wander, self._push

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
        """Draw a run's wander and pushes whole (:class:`TraineeDraw`). ``across``
        (n_steps, 3): unit vectors across the path at each step (the directions a push
        takes, with a random sign per push)."""
        d = TraineeDraw(rng, n_steps, n_sim, timestep, behaviour, lambda c0, c1: across[c0:c1])
        wander, push = d.make(0, n_steps)
        return cls(wander, push, impedance, behaviour, timestep)

    def kernel_args(self, step: int) -> tuple[tuple, int]:
        """What the compiled loop needs from ``step`` to the end of the chunk that holds
        it, in :func:`slave_hand_args`' layout (mode 0: this law), and the step after the
        chunk."""
        if not self._c0 <= step < self._c1:
            self.chunk(step)
        return slave_hand_args(
            0, k=self.k, b=self.b, wander=self._wander, push=self._push, c0=self._c0,
            press_force=self.press_force, press_alpha=self.press_alpha,
            press_threshold=self.press_threshold, press=self.press), int(self._c1)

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
        if not self._c0 <= step < self._c1:
            self.chunk(step)
        k = step - self._c0
        _trainee_kernel(self.k, self.b, self._wander[k], self._push[k], v_tip, f_env,
                        self.press_force, self.press_alpha, self.press_threshold, self.press, out)
        return out
