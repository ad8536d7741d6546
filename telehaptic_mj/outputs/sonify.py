"""A run's slave tip as sound (sonified line graphs, Ramloll et al., 2000).

* :func:`sonify` — tip positions (n_steps, 3) [m] at 1 kHz -> stereo samples: a tone whose
  pitch follows the tip's height, panned by its x, and a click at each primitive of the
  curve the tip passes;
* :func:`crossings` — the steps at which the tip passes a primitive's centre;
* :func:`write_wav` — 16-bit stereo PCM with the standard ``wave`` module.

The mapping (the constants below): pitch f = F_LOW (F_HIGH / F_LOW)^u, u the tip's
height over the curve's ride line's y range, clipped to [0, 1] (200-1000 Hz, log: equal
heights are equal musical intervals); pan p = (x - x_min) / (x_max - x_min) over the ride
line's x range, clipped, as an equal-power pan (left cos(p pi/2), right sin(p pi/2)).
"""

from __future__ import annotations

import os
import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from telehaptic_mj.io import atomic_write_with
from telehaptic_mj.world.curves import Curve

RATE = 22050
"""[Hz] Audio sample rate: above twice the 5 kHz click's band, half a CD's."""
F_LOW = 200.0
F_HIGH = 1000.0
"""[Hz] Pitch at the bottom and top of the curve's y range."""
TONE_AMPLITUDE = 0.4
CLICK_FREQUENCY = 5000.0
"""[Hz] The click is a Hann-windowed 5 kHz burst: well above the tone, easy to hear over it."""
CLICK_DURATION = 0.003
"""[s] A click's length."""
CLICK_AMPLITUDE = 0.5
NEAR = 0.003
"""[m] A crossing counts only while the tip is within 3 mm of the ride line (on the curve,
not above it in the air)."""
REARM = 0.25
"""A primitive clicks again only after the tip has moved a quarter spacing away from its
centre (no rattle when the tip rests on it)."""
_RIDE_SPACING = 2.5e-4
"""[m] Sampling of the ride line for the nearest-point search."""


@dataclass(frozen=True)
class Mapping:
    """The ranges the sound is mapped over [m]: y for pitch, x for pan."""

    y_low: float
    y_high: float
    x_left: float
    x_right: float

    @classmethod
    def of_curve(cls, curve: Curve) -> Mapping:
        """The ride line's y and x ranges."""
        ride = curve.ride_point_at(np.linspace(0.0, curve.length, 2001))
        return cls(float(ride[:, 1].min()), float(ride[:, 1].max()),
                   float(ride[:, 0].min()), float(ride[:, 0].max()))

    def pitch(self, y: np.ndarray) -> np.ndarray:
        """Frequency [Hz] at heights ``y`` [m] (module docstring)."""
        span = max(self.y_high - self.y_low, 1e-9)
        u = np.clip((np.asarray(y, dtype=float) - self.y_low) / span, 0.0, 1.0)
        return F_LOW * (F_HIGH / F_LOW) ** u

    def pan(self, x: np.ndarray) -> np.ndarray:
        """Pan in [0, 1] (0 left, 1 right) at ``x`` [m]."""
        span = max(self.x_right - self.x_left, 1e-9)
        return np.clip((np.asarray(x, dtype=float) - self.x_left) / span, 0.0, 1.0)


def nearest_arc_length(curve: Curve, tips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length [m] of the ride line's point nearest to each tip (k, 3) and the distance
    [m] to it, both (k,): the nearest of the ride line's points every 0.25 mm, refined by
    projecting on its tangent (within half a sample either way)."""
    n = int(np.ceil(curve.length / _RIDE_SPACING)) + 1
    s = np.linspace(0.0, curve.length, n)
    ride, tangent = curve.point_and_tangent_at(s)
    ride = ride + curve.ride_offset() * curve.touch_normal
    half = 0.5 * (s[1] - s[0]) if n > 1 else 0.0
    out_s = np.empty(len(tips))
    out_d = np.empty(len(tips))
    for a in range(0, len(tips), 512):  # chunks: (512, n) distances at a time
        p = tips[a:a + 512]
        d = np.linalg.norm(p[:, None, :] - ride[None, :, :], axis=-1)
        k = np.argmin(d, axis=1)
        along = np.clip(np.sum((p - ride[k]) * tangent[k], axis=1), -half, half)
        out_s[a:a + 512] = np.clip(s[k] + along, 0.0, curve.length)
        out_d[a:a + 512] = d[np.arange(len(k)), k]
    return out_s, out_d


def crossings(curve: Curve, tips: np.ndarray) -> np.ndarray:
    """Steps (sorted, int) at which the tip passes the centre of one of the curve's
    primitives while within :data:`NEAR` of its ride line.

    ``tips`` (n_steps, 3) [m]. A crossing is a change of side of a centre's arc length
    between two steps; the same primitive clicks again only after the tip has been
    :data:`REARM` spacings away from it.
    """
    s, dist = nearest_arc_length(curve, tips)
    centres = np.linspace(0.0, curve.length, curve.count)
    side = np.searchsorted(centres, s, side="right")
    near = dist < NEAR
    steps = np.flatnonzero((np.diff(side) != 0) & near[1:] & near[:-1]) + 1
    armed = np.ones(curve.count, dtype=bool)
    rearm = REARM * max(curve.spacing, 1e-9)
    out: list[int] = []
    last_step = 0
    for i in steps:
        # Re-arm the primitives the tip has moved away from since the last crossing.
        if out:
            seg = s[last_step:i + 1]
            far = np.abs(seg[:, None] - centres[None, ~armed]).max(axis=0) >= rearm
            idx = np.flatnonzero(~armed)[far]
            armed[idx] = True
        lo, hi = sorted((side[i - 1], side[i]))
        passed = np.arange(lo, hi)  # centres between the two steps' positions
        if passed.size and armed[passed].any():
            out.append(int(i))
            armed[passed] = False
        last_step = i
    return np.array(out, dtype=int)


def sonify(
    tips: np.ndarray, h: float, curve: Curve, rate: int = RATE, mapping: Mapping | None = None
) -> np.ndarray:
    """Stereo samples (n, 2) in [-1, 1] for tip positions ``tips`` (n_steps, 3) [m] every
    ``h`` [s]: n = round(n_steps h rate). The tone's phase is the running integral of the
    pitch (no jumps when the pitch changes); the clicks are added at :func:`crossings`."""
    tips = np.asarray(tips, dtype=float)
    m = Mapping.of_curve(curve) if mapping is None else mapping
    n = int(round(len(tips) * h * rate))
    t_audio = np.arange(n) / rate
    t_trace = np.arange(len(tips)) * h
    x = np.interp(t_audio, t_trace, tips[:, 0])
    y = np.interp(t_audio, t_trace, tips[:, 1])
    phase = 2.0 * np.pi * np.cumsum(m.pitch(y)) / rate
    tone = TONE_AMPLITUDE * np.sin(phase)
    click_n = int(round(CLICK_DURATION * rate))
    k = np.arange(click_n)
    click = CLICK_AMPLITUDE * np.hanning(click_n) * np.sin(2 * np.pi * CLICK_FREQUENCY * k / rate)
    mono = tone.copy()
    for i in crossings(curve, tips):
        a = int(round(i * h * rate))
        b = min(a + click_n, n)
        mono[a:b] += click[: b - a]
    p = m.pan(x) * (np.pi / 2)
    out = np.stack([np.cos(p) * mono, np.sin(p) * mono], axis=1)
    return np.clip(out, -1.0, 1.0)


def write_wav(path: str | os.PathLike[str], samples: np.ndarray, rate: int = RATE) -> Path:
    """Write (n, 2) samples in [-1, 1] as 16-bit stereo PCM at ``rate``, atomically."""
    pcm = np.round(np.clip(samples, -1.0, 1.0) * 32767).astype("<i2")

    def write(fh: object) -> None:
        with wave.open(fh, "wb") as w:  # type: ignore[arg-type]
            w.setnchannels(2)
            w.setsampwidth(2)
            w.setframerate(rate)
            w.writeframes(pcm.tobytes())

    return atomic_write_with(path, write)
