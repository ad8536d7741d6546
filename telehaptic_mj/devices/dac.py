"""The amplifier's digital-to-analogue converter: a commanded torque through the motor's
limit and the DAC's step.

* :func:`saturate_quantise` — one torque clipped to the limits and rounded to the step, the
  one copy every loop's command goes through (the slave's coupling, the master's gravity
  compensation, the field, the link's sides, the Z-width wall).
"""

from __future__ import annotations

import numpy as np

from telehaptic_mj.backend.jit import njit


@njit(cache=True)
def saturate_quantise(t: float, limit: float, quantum: float) -> float:
    """A torque [N m] clipped to +-``limit`` and rounded to the DAC's ``quantum`` (0: exact);
    the rounding never leaves the limits."""
    if t > limit:
        t = limit
    elif t < -limit:
        t = -limit
    if quantum > 0.0:
        r = np.floor(t / quantum + 0.5) * quantum
        t = r if abs(r) <= limit else t
    return t
