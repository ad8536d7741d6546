"""Lockstep over a network that loses datagrams: the clock and the packets take the TCP
stream, so single losses and bursts on UDP leave the run bit for bit as one process."""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.lockstep import run_lockstep
from telehaptic_mj.net.udp import SideReport, run_side


class LossyUDP:
    """A UDP socket whose outgoing datagram number i is dropped when ``drop(i)``: the
    network's loss, below the channel model's."""

    def __init__(self, sock: socket.socket, drop: Callable[[int], bool]) -> None:
        self._sock, self._drop = sock, drop
        self.sent = 0
        self.dropped = 0

    def sendto(self, data: Any, addr: tuple[str, int]) -> int:
        i = self.sent
        self.sent += 1
        if self._drop(i):
            self.dropped += 1
            return len(data)
        return self._sock.sendto(data, addr)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def _run_pair(cfg, settings: LinkSettings, ch: ChannelModel,
              drops: dict[str, Callable[[int], bool]]) -> tuple[dict[str, SideReport],
                                                                 dict[str, LossyUDP]]:
    socks = {r: LossyUDP(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), drops[r])
             for r in ("master", "slave")}
    socks["slave"].bind(("127.0.0.1", 0))
    peer = socks["slave"].getsockname()
    reports: dict[str, SideReport] = {}
    errors: list[BaseException] = []
    digest = b"\x01" * 32

    def side(role: str) -> None:
        try:
            reports[role] = run_side(role, build_actors(cfg), settings, ch, digest,
                                     socks[role], peer if role == "master" else None,
                                     clock="lockstep", peer_timeout=60.0)
        except BaseException as exc:  # reported below, with the thread's role
            errors.append(exc)

    threads = [threading.Thread(target=side, args=(r,)) for r in ("slave", "master")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    for s in socks.values():
        s.close()
    assert not errors, errors
    return reports, socks


def test_lost_datagrams_single_and_in_bursts_leave_lockstep_bit_for_bit() -> None:
    cfg = case_config("3", duration=0.5, seeds=(0,))
    ch = ChannelModel(delay=0.02, jitter=0.2, loss=0.05, burst=4.0)
    settings = LinkSettings(coupling="tdpa", playout=ch.delay * 1.2)
    # The master loses its first hello, every third datagram after, and a burst of 30;
    # the slave its first two hellos and a burst.
    drops = {"master": lambda i: i == 0 or i % 3 == 1 or 10 <= i < 40,
             "slave": lambda i: i < 2 or 5 <= i < 25}
    reports, socks = _run_pair(cfg, settings, ch, drops)
    assert socks["master"].dropped > 0 and socks["slave"].dropped > 0
    ref = run_lockstep(cfg, settings, ch, ch)
    for role, want_tip, want_tau in (("slave", ref.trace.tip_slave, ref.trace.tau_slave),
                                     ("master", ref.trace.tip_master, ref.trace.tau_master)):
        rep = reports[role]
        assert rep.steps_done == 500 and rep.peer_lost_at is None and rep.failure is None
        assert np.array_equal(rep.trace["tip"], want_tip[:, 0]), role
        assert np.array_equal(rep.trace["tau"], want_tau[:, 0]), role
    counts = ref.counts_slave[0].as_dict()
    for key in ("accepted", "duplicate", "out_of_order", "stale"):
        assert reports["slave"].counts[key] == counts[key], key
    # The channel model's own losses did happen (5 %, bursty): they are the run's.
    assert reports["slave"].counts["accepted"] < 500
