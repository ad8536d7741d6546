"""The stiffness the trainee feels across the link: the project's probe, through the channel.

* :func:`felt_stiffness` — force pulses on the slave's tip with the trainer's hand holding
  the master, both sides in lockstep through a channel, the stiffness fitted against the
  displacement per direction (:func:`telehaptic_mj.experiments.probe.fit_impedance`);
* :func:`felt_stiffness_seeds` — the same for several channel seeds in one batch;
* :func:`felt_summary` — a probe's six directions as their mean and their softest.

It is :func:`telehaptic_mj.experiments.probe.probe_stiffness`'s measurement with the link in the
loop: a unilateral coupling's slave servos to a reference that does not move, so it feels
the slave's servo alone; a bilateral one lets the master give way to the trainee's push
(the trainer's hand is a 135 N/m spring), and that shows as a softer stiffness.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.experiments.probe import (
    BASELINE,
    DIRECTIONS,
    SETTLE,
    ProbeHand,
    fit_impedance,
    holding_trainer,
    probe_config,
    raised_cosine_pulse,
)
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.lockstep import run_lockstep


def felt_stiffness(
    config: RunConfig,
    settings: LinkSettings,
    channel: ChannelModel | None = None,
    force: float = 1.0,
    rise: float = 0.075,
    hold: float = 0.5,
) -> dict[str, float]:
    """The fitted stiffness [N/mm] per direction of
    :data:`telehaptic_mj.experiments.probe.DIRECTIONS`
    (and ``"failure"``: None or the watchdog's message), through ``channel`` both ways,
    each direction's channel drawn from its own seed (0..5).

    One simulation per direction: :data:`SETTLE` at rest (plus the channel's longest
    one-way delay and the playout, so the link is up before the push), a raised-cosine
    pulse of ``force`` [N] (``rise``, ``hold``, ``rise``), 0.3 s rest; the fit over the
    rise and the hold."""
    return _probe(config, settings, channel, None, force, rise, hold)[0]


def felt_stiffness_seeds(
    config: RunConfig,
    settings: LinkSettings,
    channel: ChannelModel,
    seeds: Sequence[int],
    force: float = 1.0,
    rise: float = 0.075,
    hold: float = 0.5,
) -> list[dict[str, float]]:
    """:func:`felt_stiffness` once per channel seed, every direction of one seed through
    the channel that seed draws (the schedule a link run of that seed has), all in one
    batch (len(seeds) x 6 simulations); one dict per seed."""
    return _probe(config, settings, channel, tuple(seeds), force, rise, hold)


def _probe(
    config: RunConfig,
    settings: LinkSettings,
    channel: ChannelModel | None,
    seeds: tuple[int, ...] | None,
    force: float,
    rise: float,
    hold: float,
) -> list[dict[str, float]]:
    channel = channel or ChannelModel()
    dirs1 = np.asarray(list(DIRECTIONS.values()), dtype=float)
    groups = 1 if seeds is None else len(seeds)
    nd = len(dirs1)
    dirs = np.tile(dirs1, (groups, 1))
    settle = SETTLE + channel.delay * (1.0 + channel.jitter) + settings.playout
    duration = settle + 2 * rise + hold + 0.3
    actors = build_actors(probe_config(config, len(dirs), duration))
    shape = raised_cosine_pulse(actors.n_steps, actors.h, settle, rise, hold, rise)
    push = force * shape[:, None, None] * dirs[None, :, :]
    actors.trainer = holding_trainer(actors)
    actors.trainee = ProbeHand(push, actors.start)
    # The channel's draws come from the run configuration's seeds (one per simulation):
    # the probe's own seeds are 0..n-1 (nothing else in it is random), so a seed list
    # makes each group of six directions draw the schedule of its seed.
    link_config = actors.config if seeds is None else dataclasses.replace(
        actors.config, seeds=tuple(s for s in seeds for _ in range(nd)))
    res = run_lockstep(link_config, settings, channel, channel, actors=actors)
    tr, h = res.trace, actors.h
    i0 = int(round(settle / h))
    i_hold = i0 + int(round((rise + hold) / h))
    failure = None if res.failure is None else str(res.failure)
    if tr.steps_done < i_hold:
        return [dict({k: float("nan") for k in DIRECTIONS}, failure=failure)
                for _ in range(groups)]
    x0 = tr.tip_slave[i0 - int(round(BASELINE / h)) : i0].mean(axis=0)
    disp = np.einsum("tsc,sc->ts", tr.tip_slave[:i_hold] - x0, dirs)
    f_along = np.einsum("tsc,sc->ts", push[:i_hold], dirs)
    fit = fit_impedance(disp[i0:], f_along[i0:], h)
    out = []
    for g in range(groups):
        k = fit[g * nd : (g + 1) * nd, 0]
        d: dict[str, float | str | None] = {
            name: float(1e-3 * v) for name, v in zip(DIRECTIONS, k, strict=True)}
        d["failure"] = failure
        out.append(d)
    return out


def felt_summary(felt: dict[str, float]) -> tuple[float | None, float | None]:
    """(mean, softest) [N/mm] over the probe's six directions of one :func:`felt_stiffness`
    result; (None, None) when a direction has no fit (the run stopped before the hold)."""
    k = np.array([felt[name] for name in DIRECTIONS], dtype=float)
    if not np.all(np.isfinite(k)):
        return None, None
    return float(k.mean()), float(k.min())
