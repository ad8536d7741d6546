"""A seeded model of the network between the two sides, over arrays.

* :class:`ChannelModel` — one direction's delay, jitter, loss (independent or bursty),
  duplication; :meth:`ChannelModel.schedule` draws when each packet of a run arrives;
* :class:`Deliveries` — those arrivals in the order a receiver sees them, step by step.

Packet ``k`` (sent at step k) of simulation ``a`` arrives at step ``arrival[a, k, c]`` for
its copies ``c`` (0: the original, 1: a duplicate), -1 when lost. The same seed gives the
same schedule, so a lockstep run through it is exactly reproducible; the UDP sender
applies the same schedule to its socket (netem-like shaping in the sender).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telehaptic_mj.errors import OptionError


@dataclass(frozen=True)
class ChannelModel:
    """One direction of the link.

    * delay: each packet's one-way delay is ``delay`` (1 + ``jitter`` U), U uniform on
      [-1, 1], drawn independently per packet (so packets overtake each other: jitter
      reorders them), rounded to whole steps; never under ``min_steps`` of the schedule;
    * loss: ``loss`` is the long-run fraction lost. ``burst`` 0: independent (Bernoulli)
      losses; ``burst`` > 1: a Gilbert–Elliott chain with a good state that loses nothing
      and a bad state that loses everything, left with probability 1/``burst`` per
      packet (the mean burst length in packets) and entered with probability
      p = ``loss`` r / (1 - ``loss``), r = 1/``burst``, so that its stationary share is
      ``loss``;
    * duplication: with probability ``duplicate`` a packet gets a second copy with its own
      delay draw.
    """

    delay: float = 0.0
    """[s] Mean one-way delay."""
    jitter: float = 0.0
    """Half-width of the delay's uniform spread, as a fraction of ``delay``."""
    loss: float = 0.0
    burst: float = 0.0
    duplicate: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.delay) and 0.0 <= self.delay <= 10.0):
            raise OptionError(f"channel delay must be in [0, 10] s, got {self.delay!r}")
        if not (0.0 <= self.jitter <= 1.0):
            raise OptionError(f"channel jitter must be in [0, 1], got {self.jitter!r}")
        if not (0.0 <= self.loss < 1.0):
            raise OptionError(f"channel loss must be in [0, 1), got {self.loss!r}")
        if not (self.burst == 0.0 or self.burst > 1.0):
            raise OptionError(f"channel burst must be 0 (independent) or > 1, got {self.burst!r}")
        if not (0.0 <= self.duplicate <= 1.0):
            raise OptionError(f"channel duplicate must be in [0, 1], got {self.duplicate!r}")

    def lost(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Which of ``n`` packets in a row are lost, (n,) bool."""
        if self.loss == 0.0:
            return np.zeros(n, dtype=bool)
        if self.burst == 0.0:
            return rng.random(n) < self.loss
        r = 1.0 / self.burst
        p = self.loss * r / (1.0 - self.loss)
        draws = rng.random(n)
        out = np.empty(n, dtype=bool)
        bad = rng.random() < self.loss  # start in the stationary distribution
        for k in range(n):  # once per run, before it starts
            out[k] = bad
            bad = (draws[k] >= r) if bad else (draws[k] < p)
        return out

    def schedule(
        self, seeds: tuple[int, ...], n_steps: int, h: float, min_steps: int, stream: int
    ) -> np.ndarray:
        """Arrival steps (n_sim, n_steps, 2) int64 of every packet of a run (-1: none).

        ``min_steps``: the earliest a packet sent at step k can be used, k + min_steps (0
        for the master's packets, which the slave reads in the same step; 1 for the
        slave's, which the master reads next step). ``stream`` tells the two directions'
        draws apart for one seed."""
        out = np.full((len(seeds), n_steps, 2), -1, dtype=np.int64)
        k = np.arange(n_steps)
        for a, seed in enumerate(seeds):
            rng = np.random.default_rng([seed, 7, stream])
            lost = self.lost(rng, n_steps)
            for c in range(2):
                u = rng.uniform(-1.0, 1.0, n_steps)
                d = np.rint(self.delay * (1.0 + self.jitter * u) / h).astype(np.int64)
                arrive = k + np.maximum(d, min_steps)
                keep = ~lost if c == 0 else rng.random(n_steps) < self.duplicate
                out[a, :, c] = np.where(keep, arrive, -1)
        return out


class Deliveries:
    """The packets of a schedule in arrival order: :meth:`at` gives, for one simulation,
    the send steps of the packets that arrive at a step (same step: in sending order)."""

    def __init__(self, arrival: np.ndarray) -> None:
        self.n_sim, n_steps, copies = arrival.shape
        self._order = []
        self._arrive = []
        for a in range(self.n_sim):
            flat = arrival[a].reshape(-1)
            idx = np.flatnonzero(flat >= 0)
            order = idx[np.argsort(flat[idx], kind="stable")]
            self._order.append(order // copies)
            self._arrive.append(flat[order])
        self._next = [0] * self.n_sim

    def at(self, a: int, step: int) -> np.ndarray:
        """Send steps of simulation ``a``'s packets arriving at ``step`` (call with
        increasing steps)."""
        i = self._next[a]
        j = int(np.searchsorted(self._arrive[a], step, side="right"))
        self._next[a] = j
        return self._order[a][i:j]
