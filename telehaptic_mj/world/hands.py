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
* The trainee holds the slave and goes with it, wanders and pushes off the path
  (:mod:`telehaptic_mj.world.trainee`).
* A probe holds the slave's tip to an anchor and pushes it (:class:`ProbeHandState`, for
  :mod:`telehaptic_mj.experiments.probe`).

Each hand's state for the compiled loop is a record (:mod:`telehaptic_mj.backend.records`)
with its kernel: :class:`ImpedanceHandState` (:func:`impedance_hand_kernel`),
:class:`ProbeHandState` (:func:`probe_hand_kernel`).

All per-step methods work on arrays with a leading axis of simulations and write into
preallocated outputs. The plans (the trainer's intent, the trainee's wander and pushes) are
made :data:`PLAN_CHUNK` steps at a time as the run reaches them, so a run's memory does not
grow with its length; the random streams are drawn in the order a whole-run draw takes them,
so the numbers are the same whatever the chunk.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import COLUMN, SHARED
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
def impedance_hand_kernel(hand: ImpedanceHandState, step: int, x: np.ndarray, v: np.ndarray,
                          out: np.ndarray) -> None:
    """The trainer's force on the master tip at ``step`` [N] (n_sim, 3), written to ``out``:
    F = K (target - x) + B (target_vel - v) (:func:`_impedance_kernel`), from the tip's
    position [m] and velocity [m/s] (n_sim, 3)."""
    r = step - hand.c0
    _impedance_kernel(hand.k, hand.b, hand.target[r], hand.target_vel[r], x, v, out)


class ImpedanceHandState(NamedTuple):
    """A hand that pulls the tip to its intent through a spring-damper
    (:class:`TrainerHand`), for one chunk of the plan."""

    k: float
    """K [N/m]."""
    b: float
    """B [N s/m]."""
    target: np.ndarray
    """The intent of the chunk's steps (L, 3) [m]."""
    target_vel: np.ndarray
    """Its velocity (L, 3) [m/s]."""
    c0: int
    """The chunk's first step."""

    axes = {"k": SHARED, "b": SHARED, "target": SHARED, "target_vel": SHARED, "c0": SHARED}
    kernel = impedance_hand_kernel


@njit(cache=True)
def probe_hand_kernel(hand: ProbeHandState, step: int, x: np.ndarray, v: np.ndarray,
                      f_env: np.ndarray, out: np.ndarray) -> None:
    """A probe's force on the slave tip at ``step`` [N] (n_sim, 3), written to ``out``:
    F = K_s (anchor - x) + B_s (0 - v) + p(step) (``f_env`` is not felt)."""
    r = step - hand.c0
    _impedance_kernel(hand.k, hand.b, hand.anchor, hand.rest, x, v, out)
    for a in range(x.shape[0]):
        for c in range(3):
            out[a, c] = out[a, c] + hand.push[r, a, c]


class ProbeHandState(NamedTuple):
    """A probe on the slave tip (:class:`telehaptic_mj.experiments.probe.ProbeHand`): a
    spring-damper to a fixed anchor and a planned force."""

    k: float
    """K_s [N/m]."""
    b: float
    """B_s [N s/m]."""
    anchor: np.ndarray
    """Where the spring holds the tip (3,) [m]."""
    rest: np.ndarray
    """The anchor's velocity, zero (3,) [m/s]."""
    push: np.ndarray
    """The force of the steps from ``c0`` on (L, n_sim, 3) [N]."""
    c0: int
    """The first step of ``push``."""

    axes = {"k": SHARED, "b": SHARED, "anchor": SHARED, "rest": SHARED, "push": COLUMN,
            "c0": SHARED}
    kernel = probe_hand_kernel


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

    def record(self, step: int) -> tuple[ImpedanceHandState, int]:
        """The hand's record for the plan's chunk that holds ``step`` (what the compiled
        loop steps, :func:`impedance_hand_kernel`) and the step after the chunk."""
        if not self._c0 <= step < self._c1:
            self.chunk(step)
        target = np.ascontiguousarray(self._chunk[0], dtype=float)
        vel = np.ascontiguousarray(self._chunk[1], dtype=float)
        return ImpedanceHandState(float(self.k), float(self.b), target, vel,
                                  int(self._c0)), int(self._c1)

    def force(self, step: int, x_tip: np.ndarray, v_tip: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Force of the hand on the master tip [N], shape (n_sim, 3), written to ``out``
        (:func:`impedance_hand_kernel`).

        ``x_tip``, ``v_tip``: (n_sim, 3) tip position [m] and velocity [m/s].
        """
        impedance_hand_kernel(self.record(step)[0], step, x_tip, v_tip, out)
        return out

