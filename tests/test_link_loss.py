"""Lockstep over a network that loses datagrams or carries forged ones: the clock and the
packets take the TCP stream and each UDP socket is connected to its peer, so single
losses, bursts and a scripted attacker leave the run bit for bit as one process."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.net import packet as pk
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
        self.seen: list[bytes] = []
        """Every datagram sent (what an on-path observer reads)."""

    def send(self, data: Any) -> int:
        i = self.sent
        self.sent += 1
        self.seen.append(bytes(data))
        if self._drop(i):
            self.dropped += 1
            return len(data)
        return self._sock.send(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def _run_pair(cfg, settings: LinkSettings, ch: ChannelModel,
              drops: dict[str, Callable[[int], bool]],
              beside: Callable[[dict[str, LossyUDP]], None] | None = None,
              ) -> tuple[dict[str, SideReport], dict[str, LossyUDP]]:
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
    if beside is not None:
        beside(socks)
    for t in threads:
        t.join(timeout=600)
    for s in socks.values():
        s.names = (s.getsockname(), s.getpeername())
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


def test_a_scripted_attacker_changes_nothing_the_slave_does() -> None:
    # An attacker on the path reads the hellos (no key: it can compute the session id),
    # then sends the slave CRC-valid states 3,000 steps ahead and 5 cm off, a tick of
    # 2^32 - 1 and one just ahead, from its own socket; and tries the stream's port.
    cfg = case_config("3", duration=0.5, seeds=(0,))
    ch = ChannelModel(delay=0.02, jitter=0.2, loss=0.05, burst=4.0)
    settings = LinkSettings(coupling="tdpa", playout=ch.delay * 1.2)
    sent: list[int] = []
    refused: list[bool] = []

    def attack(socks: dict[str, LossyUDP]) -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not all(
                any(d[5] == pk.HELLO for d in socks[r].seen) for r in socks):
            time.sleep(0.01)
        hellos = {r: next(d for d in socks[r].seen if d[5] == pk.HELLO) for r in socks}
        nonce = {r: pk.HELLO_BODY.unpack_from(d, pk.HEADER.size)[3] for r, d in hellos.items()}
        codec = pk.Codec(pk.session_id(nonce["master"], nonce["slave"]))
        target = socks["slave"].getsockname()
        time.sleep(0.5)  # the run is under way
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as evil:
            for k in range(200):
                seq = 3000 + k
                for data in (pk.encode_state(pk.MASTER_STATE, seq, seq * 1e-3,
                                             np.array([-0.01, -0.04, 0.0]), np.zeros(3),
                                             np.zeros(3), np.zeros(3), 0.0, 0.0, codec),
                             pk.encode_tick(2**32 - 1, codec), pk.encode_tick(k + 50, codec)):
                    evil.sendto(data, target)
                    sent.append(len(data))
                time.sleep(0.002)
        try:
            socket.create_connection(target, timeout=1.0).close()
            refused.append(False)
        except OSError:
            refused.append(True)

    reports, socks = _run_pair(cfg, settings, ch, {"master": lambda i: False,
                                                   "slave": lambda i: False}, beside=attack)
    assert len(sent) == 600 and refused == [True]
    ref = run_lockstep(cfg, settings, ch, ch)
    rep = reports["slave"]
    assert rep.steps_done == 500 and rep.failure is None and rep.peer_lost_at is None
    assert np.array_equal(rep.trace["tip"], ref.trace.tip_slave[:, 0])
    assert np.array_equal(rep.trace["tau"], ref.trace.tau_slave[:, 0])
    assert np.array_equal(reports["master"].trace["tip"], ref.trace.tip_master[:, 0])
    # Each UDP socket is bound to the address it was told or routed to, not 0.0.0.0, and
    # connected to its peer's: the kernel dropped the attacker's datagrams unread.
    (m_local, m_peer), (s_local, s_peer) = socks["master"].names, socks["slave"].names
    assert m_local[0] == "127.0.0.1" and m_peer == s_local and s_peer == m_local
    for key in ("wrong_session", "out_of_window", "implausible", "unauthenticated"):
        assert rep.counts[key] == 0, key


def test_a_stream_frame_longer_than_its_buffer_grows_and_arrives_whole() -> None:
    # A long delay lets a side gather many steps into one frame (a quarter of its lead).
    from telehaptic_mj.net.stream import Stream

    with socket.create_server(("127.0.0.1", 0)) as server:
        a = socket.create_connection(server.getsockname())
        b, _ = server.accept()
    codec = pk.Codec(pk.session_id(b"m" * 8, b"s" * 8))
    tx, rx = Stream(a, codec), Stream(b, codec)
    packets = [pk.encode_state(pk.MASTER_STATE, k, k * 1e-3, np.array([-0.06, -0.04, 0.0]),
                               np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, codec)
               for k in range(400)]
    for k, data in enumerate(packets):
        tx.add(data)
        tx.add_tick(k)
    assert len(tx.frame) > 16 * codec.state_size  # it grew
    tx.flush()
    reader = pk.Reader(pk.MASTER_STATE, codec=codec, h=1e-3)
    assert rx.wait_tick(reader, 399, 0.4, time.monotonic() + 10.0)
    assert reader.counts.accepted == 400 and reader.tick == 399 and reader.seq == 399
    tx.close()
    rx.close()
