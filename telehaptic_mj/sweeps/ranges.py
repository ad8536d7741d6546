"""The accepted range of every run parameter, for ``telehaptic run``'s options and the
sweep's parameters alike (one table, so the two cannot disagree).

* :class:`Range` — an interval in the unit people give the value in, with its physical
  reason;
* one constant per parameter (:data:`CONTACT_K` ... :data:`DURATION`), and :data:`RANGES`
  by the sweep's parameter name.

Light to import (no simulation stack): ``--help`` texts are built from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from telehaptic_mj.errors import OptionError

MAX_SIMULATED = 1800.0
"""[s] Most simulated time one command holds in memory (duration x seeds or cases): a
trace takes about 1.6 kB per 1 ms step and simulation, so ~3 GB."""


@dataclass(frozen=True)
class Range:
    """A closed or half-open interval ``low .. high`` in ``unit`` and why it is that."""

    name: str
    """The sweep's parameter name (``contact_k``)."""
    unit: str
    """The unit the value is given in on the command line ("" for a pure number)."""
    low: float
    high: float
    low_open: bool
    """True: the value must be > low; False: >= low."""
    reason: str
    """One line: the physical reason for the bounds."""

    def contains(self, value: float) -> bool:
        """Whether ``value`` (in :attr:`unit`) is finite and inside the interval."""
        lo_ok = value > self.low if self.low_open else value >= self.low
        return math.isfinite(value) and lo_ok and value <= self.high

    def text(self) -> str:
        """``[0, 100] N/mm`` or ``(0, 1]``."""
        bracket = "(" if self.low_open else "["
        return f"{bracket}{self.low:g}, {self.high:g}] {self.unit}".rstrip()

    def bounds_text(self) -> str:
        """``>= 0 and <= 100``: the interval in words, for messages."""
        return f"{'>' if self.low_open else '>='} {self.low:g} and <= {self.high:g}"

    def check(self, value: float, what: str) -> float:
        """``value`` if inside, else :class:`OptionError` naming ``what``, the interval, the
        unit and the reason."""
        if not self.contains(value):
            raise OptionError(
                f"{what}: {value:g} is out of range; it must be in {self.text()} "
                f"({self.bounds_text()}: {self.reason})"
            )
        return value

    def scaled(self, factor: float, unit: str) -> Range:
        """The same interval in another unit: ``value_in_unit = factor * value``."""
        return Range(self.name, unit, factor * self.low, factor * self.high, self.low_open,
                     self.reason)


CONTACT_K = Range(
    "contact_k", "N/mm", 0.0, 100.0, False,
    "GHOST's default surface is 0.6 N/mm and the PHANToM 1.5 renders at most 1.86 N/mm "
    "(its specification); ~50x that is a near-rigid reference wall, which the "
    "backward-Euler contact keeps stable but no 1 kHz device could render",
)
CONTACT_B = Range(
    "contact_b", "N*s/mm", 0.0, 100.0, False,
    "the thesis prints 0.4 N s/mm, already high for a haptic surface; at 100 N s/mm a "
    "10 mm/s approach meets 1 kN, over 100x the device's 8.5 N peak, so a larger B "
    "changes nothing the device could show",
)
LAMBDA = Range(
    "lam", "", 0.0, 1.0, True,
    "RLS exponential forgetting: 1 keeps every sample, a factor <= 0 forgets the sample "
    "it just took",
)
RHO = Range(
    "rho", "rad^2/(N m)^2", 0.0, 1.0, False,
    "0 is the deadbeat law; at 1 a compensation torque of 0.01 N m weighs as much as a "
    "10 mrad error, so the compensation is held far below what the error asks for",
)
KP_SCALE = Range(
    "kp_scale", "x", 0.0, 100.0, False,
    "0 opens the coupling; 100x the default puts the rendered stiffness far beyond the "
    "device's 1.86 N/mm budget, into the unstable side the checks report",
)
KD_SCALE = Range(
    "kd_scale", "x", 0.0, 100.0, False,
    "0 removes the coupling's damping; 100x is kept to reach the unstable side of a "
    "1 kHz loop with one sample of delay, which the watchdog and the checks report",
)
SPEED = Range(
    "speed", "x", 0.0, 10.0, True,
    "x the thesis's trainer (a pass in 11 s); 10x is a pass in 1.1 s, a minimum-jerk "
    "peak of 1.875 L / 1.1 s = 0.26 m/s on the thesis's 155 mm curve: a brisk stroke",
)
PUSH_FORCE = Range(
    "push_force", "N", 0.0, 20.0, False,
    "a trainee's push through a stylus held in the fingers; 20 N is a firm pinch grip "
    "and over twice the device's 8.5 N peak force",
)
PUSH_RATE = Range(
    "push_rate", "1/s", 0.0, 10.0, False,
    "deliberate pushes are separated by at least a reaction time (~0.1-0.2 s), so at "
    "most ~10 per second",
)
WANDER_STD = Range(
    "wander_std", "mm", 0.0, 20.0, False,
    "a hand's drift about the path it intends; 20 mm is several times the curves' 4 mm "
    "spheres, i.e. the trainee no longer follows the curve at all",
)
TRAINEE_K = Range(
    "trainee_k", "N/m", 0.0, 5000.0, False,
    "human arm endpoint stiffness is ~300-1000 N/m relaxed (Mussa-Ivaldi, Hogan & Bizzi, "
    "J. Neurosci. 5, 1985) and rises several-fold with co-contraction (Perreault, Kirsch "
    "& Crago, Exp. Brain Res. 141, 2001): 5 kN/m is a tense arm's upper end",
)
TRAINEE_B = Range(
    "trainee_b", "N*s/m", 0.0, 500.0, False,
    "arm endpoint viscosity is ~5-50 N s/m (Tsuji et al., Biol. Cybern. 72, 1995); 10x "
    "that bounds a braced, co-contracted grip",
)
TRAINEE_MASS = Range(
    "trainee_mass", "kg", 0.0, 10.0, True,
    "a hand on a stylus is ~0.5 kg (the default's fit), the arm's endpoint mass a few "
    "kg (Tsuji et al. 1995); 10 kg is above any arm",
)
DELAY = Range(
    "delay", "ms", 0.0, 100.0, False,
    "one-way delay of a telehaptic link: under 1 ms on a LAN, tens of ms across a "
    "continent; 100 ms is past where an unpassivated 1 kHz coupling keeps stable",
)
NOISE = Range(
    "noise", "mrad", 0.0, 10.0, False,
    "joint-angle noise before the encoders; 10 mrad is ~2 mm at the end of the 0.215 m "
    "upper arm, far more than any encoder or cable picks up",
)
VELOCITY_CUTOFF = Range(
    "velocity_cutoff", "Hz", 0.0, 500.0, True,
    "a filter of the 1 kHz samples: 500 Hz is their Nyquist frequency",
)
SERVO = Range(
    "servo", "", 0.0, 1.0, False,
    "0: the curve's objects are MuJoCo contacts (--render contact), 1: the devices' servos "
    "render them (--render servo); nothing between",
)
BUDGET = Range(
    "budget", "x", 0.0, 10.0, False,
    "share of the device's 1.86 N/mm the compensated controller may render; above 1 is "
    "beyond the device's rating, kept to show what over-budget renders",
)
DURATION = Range(
    "duration", "s", 0.0, MAX_SIMULATED, True,
    "the trace of every step is held in memory (~1.6 kB a step), so at most "
    f"{MAX_SIMULATED:g} s",
)

RANGES: dict[str, Range] = {
    r.name: r
    for r in (
        CONTACT_K, CONTACT_B, LAMBDA, RHO, KP_SCALE, KD_SCALE, SPEED, PUSH_FORCE, PUSH_RATE,
        WANDER_STD, TRAINEE_K, TRAINEE_B, DELAY, NOISE, VELOCITY_CUTOFF, BUDGET, TRAINEE_MASS,
        SERVO,
    )
}
"""The sweepable parameters' ranges, by their sweep name, in ``sweep --help``'s order."""
