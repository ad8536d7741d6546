"""The stiffness the trainee feels across the link: the project's probe, through the channel.

* :func:`felt_stiffness` — force pulses on the slave's tip with the trainer's hand holding
  the master, both sides in lockstep through a channel, the stiffness fitted against the
  displacement per direction (:func:`telehaptic_mj.sim.probe.fit_impedance`).

It is :func:`telehaptic_mj.sim.probe.probe_stiffness`'s measurement with the link in the
loop: a unilateral coupling's slave servos to a reference that does not move, so it feels
the slave's servo alone; a bilateral one lets the master give way to the trainee's push
(the trainer's hand is a 135 N/m spring), and that shows as a softer stiffness.
"""

from __future__ import annotations

import numpy as np

from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.lockstep import run_lockstep
from telehaptic_mj.sim.actors import build_actors
from telehaptic_mj.sim.config import RunConfig
from telehaptic_mj.sim.probe import (
    BASELINE,
    DIRECTIONS,
    SETTLE,
    ProbeHand,
    fit_impedance,
    holding_trainer,
    probe_config,
    raised_cosine_pulse,
)


def felt_stiffness(
    config: RunConfig,
    settings: LinkSettings,
    channel: ChannelModel | None = None,
    force: float = 1.0,
    rise: float = 0.075,
    hold: float = 0.5,
) -> dict[str, float]:
    """The fitted stiffness [N/mm] per direction of :data:`telehaptic_mj.sim.probe.DIRECTIONS`
    (and ``"failure"``: None or the watchdog's message), through ``channel`` both ways.

    One simulation per direction: :data:`SETTLE` at rest (plus the channel's one-way
    delay, so the link is up before the push), a raised-cosine pulse of ``force`` [N]
    (``rise``, ``hold``, ``rise``), 0.3 s rest; the fit over the rise and the hold."""
    channel = channel or ChannelModel()
    dirs = np.asarray(list(DIRECTIONS.values()), dtype=float)
    settle = SETTLE + channel.delay * (1.0 + channel.jitter) + settings.playout
    duration = settle + 2 * rise + hold + 0.3
    actors = build_actors(probe_config(config, len(dirs), duration))
    shape = raised_cosine_pulse(actors.n_steps, actors.h, settle, rise, hold, rise)
    push = force * shape[:, None, None] * dirs[None, :, :]
    actors.trainer = holding_trainer(actors)
    actors.trainee = ProbeHand(push, actors.start)
    res = run_lockstep(actors.config, settings, channel, channel, actors=actors)
    tr, h = res.trace, actors.h
    i0 = int(round(settle / h))
    i_hold = i0 + int(round((rise + hold) / h))
    out: dict[str, float] = {}
    if tr.steps_done < i_hold:
        out.update({k: float("nan") for k in DIRECTIONS})
    else:
        x0 = tr.tip_slave[i0 - int(round(BASELINE / h)) : i0].mean(axis=0)
        disp = np.einsum("tsc,sc->ts", tr.tip_slave[:i_hold] - x0, dirs)
        f_along = np.einsum("tsc,sc->ts", push[:i_hold], dirs)
        fit = fit_impedance(disp[i0:], f_along[i0:], h)
        out.update({k: float(1e-3 * v) for k, v in zip(DIRECTIONS, fit[:, 0], strict=True)})
    out["failure"] = None if res.failure is None else str(res.failure)
    return out
