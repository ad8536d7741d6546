"""Plausibility checks beside the watchdog: a run that stays finite but is physically
absurd is marked *suspect*, with a reason.

* :func:`suspect_reasons` — the pure check over arrays with a leading simulation axis:
  the tip error series and the slave's tip positions (any sample interval, so a decimated
  series serves as well as the 1 ms one);
* :func:`workspace_box` — the box that holds every tip position the device's joint
  limits allow;
* :func:`error_bound` — the largest tip error a curve's task allows;
* :func:`check_run` — the three applied to a :class:`telehaptic_mj.engine.trace.RunResult`.

The watchdog (:class:`telehaptic_mj.engine.watchdog.Watchdog`) stops a run that diverges
(non-finite state, joint speed, penetration). What stays bounded but cannot be a
training session is judged here, after the run:

1. **workspace**: a slave tip outside :func:`workspace_box` (by more than
   :data:`WORKSPACE_MARGIN`): the mechanism's joint limits were broken;
2. **tip error**: the distance between the tips exceeds :func:`error_bound`, the span
   of the curve's path: the slave is not following the master at all;
3. **limit cycle**: a sustained oscillation of the tip error. The error's slow part
   (what a smooth, tremor-free hand and the master's minimum-jerk motion give: changes
   over hundreds of ms) is removed by a moving mean of :data:`SMOOTH`; what remains is
   an oscillation when, over the last :data:`CYCLE_WINDOW` of the run, its RMS stays
   above :data:`CYCLE_AMPLITUDE` in each of :data:`CYCLE_PARTS` equal parts, does not
   decay (the last part's RMS at least :data:`CYCLE_DECAY` of the first's), and repeats
   (after it first turns negative, its autocorrelation peaks at :data:`CYCLE_PERIODICITY`
   or more at some lag within :data:`CYCLE_PERIODS`). The trainee's pushes (seeded,
   one-off, 0.6 s smooth bumps) are not periodic, and a transient that rings down decays;
   neither is flagged;
4. **off the curve**: the RMS tip error exceeds the size of the curve's primitive (a
   sphere's radius, a torus's ring radius): the slave is not on the curve the master
   traces, and the trainee does not feel it;
5. **saturated**: a slave joint's torque command sits at its limit in more than
   :data:`SUSPECT_SATURATION` of the steps: the task asks more than the device's
   continuous torque, and the run's numbers describe the saturation, not the controller.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from telehaptic_mj.engine.metrics import saturated_fraction

WORKSPACE_MARGIN = 0.005
"""[m] Slack beyond the reachable box before a tip counts as outside it (the joint limits
are soft constraints in MuJoCo: a hard push overshoots them by a little)."""
MIN_ERROR_BOUND = 0.02
"""[m] The smallest tip-error bound, for a curve shorter than this: a push of the trainee
alone moves the slave ~10 mm against the coupling."""
SMOOTH = 0.2
"""[s] Moving mean that takes the slow part out of the tip error (a smooth hand's motion
and the master's minimum-jerk trace change over hundreds of ms)."""
CYCLE_WINDOW = 2.0
"""[s] The end of the run judged for a limit cycle (the whole run if shorter, but at
least :data:`CYCLE_MIN_SPAN`)."""
CYCLE_MIN_SPAN = 0.5
"""[s] A run shorter than this (after the moving mean) is too short to judge."""
CYCLE_PARTS = 4
"""Equal parts of the window that must each oscillate (sustained, not a burst)."""
CYCLE_AMPLITUDE = 1e-3
"""[m] RMS of the oscillation above which it counts: a 1 mm shake of the stylus is
plainly visible and felt; the dither of quantised encoders is tens of um."""
CYCLE_DECAY = 0.5
"""The last part's RMS over the first's below which the oscillation is decaying."""
CYCLE_PERIODICITY = 0.5
"""Normalised autocorrelation a repeating oscillation reaches at its period."""
CYCLE_PERIODS = (0.004, 0.5)
"""[s] Periods searched for: from 250 Hz (a few steps, a chattering servo) to 2 Hz (what
the moving mean leaves of slower motion)."""

SUSPECT_SATURATION = 1.0 / 3.0
"""A run whose torque command is at a joint's limit in more than this fraction of its
steps is suspect (a third: the device spends more of the task saturated than a training
session can; a chattering but working compensator, like the contact feed-forward at about
a fifth, stays a finding of its own, flagged by the chatter verdict)."""


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Moving mean of ``n`` samples along the last axis: shape (..., m - n + 1)."""
    c = np.cumsum(np.concatenate([np.zeros(x.shape[:-1] + (1,)), x], axis=-1), axis=-1)
    return (c[..., n:] - c[..., :-n]) / n


def oscillation(tip_error: np.ndarray, dt: float) -> np.ndarray:
    """The fast part of the tip error: minus its :data:`SMOOTH` moving mean, aligned at the
    mean's end. ``tip_error`` (n_sim, n) [m], sample interval ``dt`` [s]; returns
    (n_sim, n - k + 1) [m] with k = SMOOTH / dt samples."""
    k = max(int(round(SMOOTH / dt)), 1)
    return tip_error[:, k - 1:] - _moving_mean(tip_error, k)


def limit_cycle(tip_error: np.ndarray, dt: float) -> list[str | None]:
    """Per simulation, why its tip error sits in a sustained limit cycle (module
    docstring, 3), or None. ``tip_error`` (n_sim, n) [m], sample interval ``dt`` [s]."""
    out: list[str | None] = [None] * tip_error.shape[0]
    if tip_error.shape[1] * dt < SMOOTH + CYCLE_MIN_SPAN:
        return out
    r = oscillation(tip_error, dt)
    n = min(r.shape[1], int(round(CYCLE_WINDOW / dt)))
    n -= n % CYCLE_PARTS
    window = r[:, r.shape[1] - n:]
    parts = np.sqrt(np.mean(window.reshape(len(r), CYCLE_PARTS, -1) ** 2, axis=-1))
    lo = max(int(round(CYCLE_PERIODS[0] / dt)), 1)
    hi = min(int(round(CYCLE_PERIODS[1] / dt)), n // 2)
    for s in range(len(r)):
        rms = parts[s]
        if rms.min() <= CYCLE_AMPLITUDE or rms[-1] < CYCLE_DECAY * rms[0] or hi <= lo:
            continue
        x = window[s] - window[s].mean()
        spec = np.fft.rfft(x, 2 * n)
        ac = np.fft.irfft(spec * np.conj(spec))[: n]
        # Unbiased: each lag's sum over its n - lag products, relative to lag 0.
        ac = ac / (n - np.arange(n)) / (ac[0] / n)
        # A smooth signal correlates with itself at short lags: the period is the highest
        # peak after the autocorrelation first turns negative.
        below = np.flatnonzero(ac[lo:hi] < 0.0)
        if below.size == 0:
            continue
        start = lo + int(below[0])
        peak = float(ac[start:hi].max())
        if peak >= CYCLE_PERIODICITY:
            # The period: the first lag near the highest peak (its multiples peak as high).
            lag = start + int(np.flatnonzero(ac[start:hi] >= 0.9 * peak)[0])
            while lag + 1 < hi and ac[lag + 1] > ac[lag]:
                lag += 1
            out[s] = (
                f"limit cycle: the tip error oscillates by {1e3 * rms.min():.3g}-"
                f"{1e3 * rms.max():.3g} mm RMS with a period of {1e3 * lag * dt:.3g} ms over "
                f"the last {n * dt:.3g} s without decaying (more than "
                f"{1e3 * CYCLE_AMPLITUDE:g} mm)"
            )
    return out


def suspect_reasons(
    tip_error: np.ndarray,
    tip_slave: np.ndarray,
    dt: float,
    error_limit: float,
    box: tuple[np.ndarray, np.ndarray],
    saturated: np.ndarray | None = None,
    feature: float | None = None,
) -> list[str | None]:
    """Per simulation, why the run is suspect (the first reason found), or None.

    ``tip_error`` (n_sim, n) [m]: the distance between the master's and the slave's tips;
    ``tip_slave`` (n_sim, n, 3) [m]: the slave's tip (world frame); ``dt`` [s]: the
    series' sample interval (1 ms, or longer for a decimated series: the workspace and
    error checks then see only the samples kept, the limit cycle needs ``dt`` well under
    its shortest period, :data:`CYCLE_PERIODS`); ``error_limit`` [m] (:func:`error_bound`);
    ``box`` (low (3,), high (3,)) [m] (:func:`workspace_box`); ``saturated`` (n_sim,) [1]:
    the fraction of steps with a torque command at its limit (None: not judged);
    ``feature`` [m]: the size of the curve's primitive (None: not judged).
    """
    tip_error = np.asarray(tip_error, dtype=float)
    tip_slave = np.asarray(tip_slave, dtype=float)
    lo, hi = (np.asarray(b, dtype=float) for b in box)
    out: list[str | None] = [None] * tip_error.shape[0]
    cycles = limit_cycle(tip_error, dt)
    for s in range(tip_error.shape[0]):
        outside = np.maximum(lo - WORKSPACE_MARGIN - tip_slave[s],
                             tip_slave[s] - hi - WORKSPACE_MARGIN).max(axis=-1)
        worst = int(np.argmax(outside))
        if outside[worst] > 0:
            out[s] = (f"the slave's tip left the device's workspace by "
                      f"{1e3 * (outside[worst] + WORKSPACE_MARGIN):.3g} mm at "
                      f"{worst * dt:.3f} s")
            continue
        k = int(np.argmax(tip_error[s]))
        if tip_error[s, k] > error_limit:
            out[s] = (f"tip error {1e3 * tip_error[s, k]:.4g} mm at {k * dt:.3f} s exceeds "
                      f"{1e3 * error_limit:.4g} mm, the span of the curve's path: the slave "
                      "is not following the master")
            continue
        if cycles[s] is not None:
            out[s] = cycles[s]
            continue
        rms = float(np.sqrt(np.mean(tip_error[s] ** 2)))
        if feature is not None and rms > feature:
            out[s] = (f"RMS tip error {1e3 * rms:.4g} mm exceeds the curve's primitive "
                      f"({1e3 * feature:.4g} mm): the slave is not on the curve the master "
                      "traces")
            continue
        if saturated is not None and saturated[s] > SUSPECT_SATURATION:
            out[s] = (f"the torque command is at a joint's limit in {100 * saturated[s]:.3g} % "
                      f"of the steps (more than {100 * SUSPECT_SATURATION:.3g} %): the task asks "
                      "more than the device's continuous torque")
    return out


def workspace_box(params: Any, samples: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """(low (3,), high (3,)) [m]: the box around every tip position inside the device's
    joint limits (``params``: a :class:`telehaptic_mj.devices.params.DeviceParams`),
    from a seeded sample of ``samples`` configurations plus their reach to the box's
    faces (each face lies at an extreme pose, which a dense sample approaches)."""
    from telehaptic_mj.devices.closedform import fk

    theta = params.sample_in_limits(np.random.default_rng(0), samples)
    tips = fk(params, theta)
    return tips.min(axis=0), tips.max(axis=0)


def error_bound(curve: Any) -> float:
    """[m] The largest plausible tip error on ``curve``'s task: the diagonal of its path's
    bounding box, at least :data:`MIN_ERROR_BOUND`."""
    pts = curve.point_at(np.linspace(0.0, curve.length, 400))
    return max(float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))), MIN_ERROR_BOUND)


def check_run(result: Any) -> list[str | None]:
    """:func:`suspect_reasons` of a :class:`telehaptic_mj.engine.trace.RunResult`, per seed: over
    its trace, every step, or every ``trace.every``-th of a bounded-memory run (100 Hz,
    which still shows cycles of periods from 20 ms)."""
    tr = result.trace
    n = tr.steps_done
    curve = result.config.curve if result.config.curve is not None else result.config.path_curve
    err = np.linalg.norm(tr.tip_master[:n] - tr.tip_slave[:n], axis=-1).T
    limit = result.scene.slave.params.torque_limit_array
    saturated = saturated_fraction(tr.tau_slave_cmd[:n], limit)
    return suspect_reasons(
        err,
        tr.tip_slave[:n].transpose(1, 0, 2),
        float(result.scene.model.opt.timestep) * tr.every,
        error_bound(curve),
        _box(result.scene.slave.params),
        saturated=saturated,
        feature=primitive_size(curve),
    )


def primitive_size(curve: Any) -> float:
    """[m] The size of a curve's primitive: a sphere's radius, a torus's ring (major)
    radius."""
    size = curve.size
    return float(size.get("radius", size.get("major_radius", MIN_ERROR_BOUND)))


_BOXES: dict[Any, tuple[np.ndarray, np.ndarray]] = {}


def _box(params: Any) -> tuple[np.ndarray, np.ndarray]:
    """:func:`workspace_box`, computed once per device and process."""
    key = params.name
    if key not in _BOXES:
        _BOXES[key] = workspace_box(params)
    return _BOXES[key]
