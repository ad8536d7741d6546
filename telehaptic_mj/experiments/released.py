"""The released-stylus check: the slave's controller with nobody holding the stylus.

* :func:`released_check` — one batch, a small pulse along each direction, then the stylus
  let go; the tip's motion over the last second judged against the encoder's resolution
  (a :class:`ReleasedResult`);
* :data:`RELEASED_COUNTS` — the criterion.

A trainee puts the stylus down, or lets go of it, at every session's end; a controller
whose loop gain the hand's mass and damping had kept stable then buzzes against its own
sensing (quantised angles, a filtered-difference velocity one sample late). Neither the
stiffness probe (the hand's mass welded on) nor the stiff-hand check sees it. With no hand
(no mass welded to the tip, no spring, no damper) and the master held still, a passive
coupling comes to rest within an encoder count or two of its set point (friction holds it
there, or the dither of the quantised loop); a limit cycle keeps moving.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.errors import OptionError
from telehaptic_mj.experiments.probe import (
    DIRECTIONS,
    SETTLE,
    _per_direction,
    _pulsed_run,
    _unit_directions,
)

RELEASED_COUNTS = 2.0
"""Encoder counts at the tip: a released stylus whose tip moves by more than this from its
mean over the last second is in a limit cycle (the issue's criterion; one count is the
quantised loop's dither, which no hand feels)."""
WINDOW = 1.0
"""[s] The end of the run judged."""


@dataclass
class ReleasedResult:
    """The released-stylus check of one configuration (:func:`released_check`)."""

    friction: bool
    """Whether the devices' joint friction was in the scene."""
    force: float
    """The pulse's peak [N]."""
    amplitude_last: dict[str, float]
    """Per direction, the largest distance [m] of the tip from its mean over the last
    :data:`WINDOW`."""
    rms_last: dict[str, float]
    """Per direction, the RMS distance [m] of the tip from that mean."""
    resolution: float
    """The slave's encoder resolution at the tip [m] (0: exact sensing)."""
    failure: str | None
    """The instability the loop's watchdog stopped the run for, or None."""

    @property
    def limit_cycle_free(self) -> bool:
        """No instability, and in every direction the tip within :data:`RELEASED_COUNTS`
        encoder counts of its mean over the last second (exact sensing: within 1 um)."""
        if self.failure is not None:
            return False
        bound = RELEASED_COUNTS * self.resolution if self.resolution > 0 else 1e-6
        return max(self.amplitude_last.values()) <= bound

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, lengths in mm."""
        return {
            "limit_cycle_free": self.limit_cycle_free,
            "friction": self.friction,
            "pulse_force_n": self.force,
            "amplitude_last_second_mm": {k: 1e3 * v for k, v in self.amplitude_last.items()},
            "rms_last_second_mm": {k: 1e3 * v for k, v in self.rms_last.items()},
            "encoder_resolution_mm": 1e3 * self.resolution,
            "bound_counts": RELEASED_COUNTS,
            "failure": self.failure,
        }


def released_check(
    config: RunConfig,
    friction: bool = True,
    directions: dict[str, tuple[float, float, float]] | None = None,
    force: float = 0.3,
    rise: float = 0.075,
    hold: float = 0.1,
    settle: float = SETTLE,
    rest: float = 2.0,
) -> ReleasedResult:
    """Whether the slave's controller of ``config`` rests when nobody holds the stylus.

    The master is held at the start point; the slave's stylus has no hand on it (the
    trainee's mass, spring and damper all 0); a raised-cosine pulse of ``force`` [N] along
    each direction (``rise`` [s], ``hold`` [s], a fall as long as the rise; one simulation
    each) knocks it, as a hand letting go does, then ``rest`` [s] (> :data:`WINDOW`)
    follow. ``friction`` False takes the joints' friction out (a limit cycle that friction
    hides is still one on a device whose friction is lower). Criterion:
    :attr:`ReleasedResult.limit_cycle_free`.
    """
    if not rest > WINDOW:
        raise OptionError(f"the released-stylus check needs rest > {WINDOW:g} s, got {rest!r}")
    directions = DIRECTIONS if directions is None else directions
    keys = list(directions)
    dirs = _unit_directions(directions)
    free = dataclasses.replace(config.trainee, mass=0.0, stiffness=0.0, damping=0.0)
    actors, res = _pulsed_run(dataclasses.replace(config, trainee=free), dirs, force, rise,
                              hold, rise, settle, rest, friction=friction)
    tr = res.trace
    w = int(round(WINDOW / actors.h))
    if res.failure is not None or tr.steps_done < actors.n_steps:
        amplitude = rms = np.full(len(keys), np.nan)
    else:
        tail = tr.tip_slave[tr.steps_done - w : tr.steps_done]
        dist = np.linalg.norm(tail - tail.mean(axis=0), axis=-1)
        amplitude, rms = dist.max(axis=0), np.sqrt(np.mean(dist**2, axis=0))
    return ReleasedResult(
        friction=friction,
        force=force,
        amplitude_last=_per_direction(keys, amplitude),
        rms_last=_per_direction(keys, rms),
        resolution=actors.profiles[1].position_resolution,
        failure=None if res.failure is None else str(res.failure),
    )
