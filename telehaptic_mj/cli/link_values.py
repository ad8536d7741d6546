"""The values ``telehaptic link``'s options take: their bounds and parsers."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from telehaptic_mj.cli import options

MAX_DELAY = 10.0
"""[s] The longest round trip taken: the channel's own limit (ChannelModel checks it too)."""
MAX_WAVE_B = 1e4
"""[N s/m] The largest wave impedance taken: 1000x the default."""
MAX_MS = 1e4
"""[ms] The longest silence and ramp taken: as long as the longest delay."""
MAX_PEER_TIMEOUT = 600.0
"""[s] The longest wall-clock wait for a silent peer: ten minutes."""
MAX_BURST = 1e4
"""[packets] The longest mean burst of losses taken: ten seconds of packets at 1 kHz."""


def _ms(kind: str) -> Callable[[str], float]:
    return options.real(kind, 0.0, MAX_MS, "ms", low_open=True)


def _burst(text: str) -> float:
    """A mean burst of lost packets: 0 (independent losses) or in (1, MAX_BURST]."""
    v = options.real("burst", 0.0, MAX_BURST, "packets")(text)
    if 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(
            f"burst must be 0 (independent losses) or > 1 packets, got {text}")
    return v


MAX_SEEDS = 64
"""The most seeds one link sweep takes (they run as one batch)."""


def _seed_list(text: str) -> tuple[int, ...]:
    """Seeds as ``A..B`` (A to B, both in) or as ``telehaptic sweep --seeds`` takes them
    (comma-separated integers >= 0); each at most once."""
    from telehaptic_mj.cli.sweep import _seeds

    if ".." in text:
        lo, _, hi = text.partition("..")
        a, b = options.seed(lo.strip()), options.seed(hi.strip())
        if b < a:
            raise argparse.ArgumentTypeError(f"seed range {text!r}: the end is below the start")
        out = tuple(range(a, b + 1))
    else:
        out = _seeds(text)
    if len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"a seed appears twice in {text!r}; each runs once")
    if len(out) > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"{len(out)} seeds in {text!r}: at most {MAX_SEEDS}")
    return out


def _fraction(kind: str, below_one: bool = False) -> Callable[[str], float]:
    def parse(text: str) -> float:
        v = options.number(kind, strict=False)(text)
        if v > 1.0 or (below_one and v >= 1.0):
            raise argparse.ArgumentTypeError(f"{kind} must be in [0, {'1)' if below_one else '1]'}"
                                             f", got {text}")
        return v
    return parse
