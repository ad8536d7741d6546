"""One side of the link as its own process, talking to the other over UDP.

* :func:`run_side` — the handshake, then the 1 kHz loop of one side (:mod:`.side`), on one
  of two clocks, returning a :class:`SideReport`;
* :class:`Shaper` — the channel model applied in the sender (netem-like): each packet is
  held until its scheduled arrival, lost or duplicated as the seeded schedule says.

Clocks:

* ``lockstep`` — simulated time. After its step j a side sends what is due at the peer by
  then and a tick (:func:`telehaptic_mj.net.packet.encode_tick`); the slave starts step j
  once it has the master's tick j, the master once it has the slave's tick j (sent after
  the slave's step j - 1). Over a FIFO socket (loopback) this reproduces
  :func:`telehaptic_mj.net.lockstep.run_lockstep` bit for bit.
* ``paced`` — wall clock: step j starts at t0 + j h (sleep, then a short spin), with
  whatever has arrived; the report holds the achieved rate and the period's median, 99th
  percentile and jitter. Each side warms up (:func:`warm_up`) before its clock starts.

A peer that stays silent for ``peer_timeout`` wall seconds (before its first tick:
:data:`HANDSHAKE_TIMEOUT`, as its first step compiles) is lost: the side goes on in
simulated time without it, its silence ramp (:class:`telehaptic_mj.net.side.Silence`)
takes the link's force to zero, and the run stops once the ramp is done.
"""

from __future__ import annotations

import heapq
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from telehaptic_mj.engine.actors import Actors, build_actors
from telehaptic_mj.errors import HandshakeRefused, PeerLost
from telehaptic_mj.net import packet as pk
from telehaptic_mj.net.channel import ChannelModel
from telehaptic_mj.net.couplings import LinkSettings
from telehaptic_mj.net.side import MasterSide, SlaveSide

CLOCKS = ("lockstep", "paced")
HANDSHAKE_TIMEOUT = 20.0
"""[s] How long a side waits for its peer's hello (the peer may still be compiling)."""


class Shaper:
    """Holds one direction's packets until the channel schedule lets them arrive.

    ``arrival`` (n_steps, 2): the step at which each packet's copies arrive (-1 lost),
    from :meth:`ChannelModel.schedule`; a packet due at step a goes out when the sender's
    clock reaches a (lockstep: its step; paced: t0 + a h)."""

    def __init__(self, arrival: np.ndarray) -> None:
        self.arrival = arrival
        self.queue: list[tuple[int, int, int, bytes]] = []

    def put(self, step: int, data: bytes) -> None:
        for c in range(2):
            a = int(self.arrival[step, c])
            if a >= 0:
                heapq.heappush(self.queue, (a, step, c, data))

    def due(self, upto: int) -> list[bytes]:
        """The packets due at or before step ``upto``, in arrival order."""
        out = []
        while self.queue and self.queue[0][0] <= upto:
            out.append(heapq.heappop(self.queue)[3])
        return out


@dataclass
class SideReport:
    """What one side's run did (for its JSON output)."""

    role: str
    clock: str
    steps_done: int
    sent: int
    counts: dict[str, int]
    events: list[tuple[int, int, str]]
    peer_lost_at: int | None = None
    """The step at which the peer was found lost (None: it stayed)."""
    rate_hz: float | None = None
    period_jitter_ms: float | None = None
    period_p50_ms: float | None = None
    """The median period between step starts (paced clock) [ms]."""
    period_p99_ms: float | None = None
    """Its 99th percentile [ms]."""
    max_late_ms: float | None = None
    cpu_per_step_us: float | None = None
    """The process's CPU time over the loop per step [us] (the side's step, the packets,
    the socket and the log; the warm-up before it excluded)."""
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    failure: str | None = None

    def summary(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "trace"}
        return d


def parse_hostport(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port)."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not (0 < int(port) < 65536):
        from telehaptic_mj.errors import OptionError

        raise OptionError(f"peer {text!r}: expected HOST:PORT with a port in 1..65535")
    return host, int(port)


def _handshake(sock: socket.socket, role: str, digest: bytes, peer: tuple[str, int] | None,
               reader: pk.Reader) -> tuple[str, int]:
    """Exchange hellos; the peer's address. A different digest is refused in one line."""
    hello = pk.encode_hello(role, 1000, digest)
    deadline = time.monotonic() + HANDSHAKE_TIMEOUT
    sock.settimeout(0.05)
    other = "slave" if role == "master" else "master"
    while time.monotonic() < deadline:
        if peer is not None:
            _send(sock, hello, peer)
        try:
            data, addr = sock.recvfrom(2048)
        except TimeoutError:
            continue
        reader.feed(data, 0.0)
        h = reader.hello_seen
        if h is None or h.role != other:
            continue
        if peer is None:
            peer = addr
            _send(sock, hello, peer)
        if h.digest != digest or h.rate != 1000:
            raise HandshakeRefused(
                f"handshake refused: the {other} runs a different configuration (model, "
                "curve, rate, coupling or channel); start both sides with the same options")
        if role == "master":
            _send(sock, hello, peer)  # the slave may have missed our first ones
        return peer
    raise PeerLost(f"no hello from the {other} within {HANDSHAKE_TIMEOUT:g} s")


def run_side(
    role: str,
    actors: Actors,
    settings: LinkSettings,
    channel: ChannelModel,
    digest: bytes,
    sock: socket.socket,
    peer: tuple[str, int] | None,
    clock: str = "lockstep",
    peer_timeout: float = 1.0,
    say: Callable[[str], None] | None = None,
) -> SideReport:
    """Run one side to the end (or until its peer is lost and its force ramped down).

    ``channel`` shapes what this side sends (the master's packets: forward; the slave's:
    backward); ``peer`` is the master's destination (the slave learns it from the hello).
    ``say`` gets one line per silence or resumption."""
    n_steps, h = actors.n_steps, actors.h
    seed = actors.config.seeds[0]
    master = role == "master"
    side = MasterSide(actors, settings) if master else SlaveSide(actors, settings)
    warm_up(role, actors, settings)
    expect = pk.SLAVE_STATE if master else pk.MASTER_STATE
    reader = pk.Reader(expect, playout=int(round(settings.playout / h)))
    peer = _handshake(sock, role, digest, peer, reader)
    reader.hello_seen = None
    shaper = Shaper(channel.schedule((seed,), n_steps, h, 0 if master else 1,
                                     0 if master else 1)[0])
    kind = pk.MASTER_STATE if master else pk.SLAVE_STATE
    # The slave's packets are due at the master's next step: its tick j + 1 says so.
    ahead = 0 if master else 1
    log = {k: np.zeros((n_steps, 3)) for k in ("tip", "link_force", "x_ref", "tau")}
    log["ramp"] = np.zeros(n_steps)
    sent = 0
    lost_at: int | None = None
    failure = None
    starts = np.zeros(n_steps)
    sock.settimeout(None)
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    i = 0
    for i in range(n_steps):
        if clock == "paced":
            _wait_until(t0 + i * h)
        starts[i] = time.perf_counter()
        side.read(i)
        # Take what has arrived (lockstep: wait for the peer's tick for this step).
        if clock == "lockstep" and lost_at is None and not (master and i == 0):
            # Until the peer's first tick it may still be compiling its first step.
            wait = peer_timeout if reader.tick >= 0 else HANDSHAKE_TIMEOUT
            if not _receive_until(sock, reader, i, i * h, wait):
                lost_at = i
                if say is not None:
                    say(f"{'slave' if master else 'master'} silent for {peer_timeout:g} s of "
                        f"wall time at step {i}: ramping the link's force to zero over "
                        f"{1e3 * settings.ramp:g} ms")
        else:
            _receive_until(sock, reader, None, i * h, 0.0)
        if reader.playout > 0:
            if reader.release(i):
                side.inbox.take(0, reader)
        elif reader.seq != side.inbox.seq[0]:
            side.inbox.take(0, reader)
        n_events = len(side.silence.events)
        side.compute(i)
        if say is not None:
            other = "slave" if master else "master"
            for st, _, ev in side.silence.events[n_events:]:
                say(f"link up: the {other}'s first packet at step {st} (t = {st * h:.3f} s)"
                    if ev == "up" else f"the {other} {ev} at step {st} (t = {st * h:.3f} s)")
        c = side.coupling
        shaper.put(i, pk.encode_state(kind, i, i * h, side.x_sensed[0], side.v_sensed[0],
                                      c.out_f[0], c.out_w[0], c.out_e_port[0],
                                      c.out_e_wave[0]))
        sent += 1
        due_step = i + ahead if clock == "lockstep" else int((time.perf_counter() - t0) / h)
        for data in shaper.due(due_step):
            _send(sock, data, peer)
        if clock == "lockstep":
            _send(sock, pk.encode_tick(i + ahead), peer)
        log["tip"][i] = side.tip[0]
        log["link_force"][i] = side.link_force[0]
        log["x_ref"][i] = side.coupling.x_ref[0] if not master else side.x_sensed[0]
        log["tau"][i] = side.tau[0]
        log["ramp"][i] = side.silence.factor[0]
        fail = side.apply_and_step(i)
        if fail is not None:
            failure = str(fail)
            break
        if lost_at is not None and side.silence.factor[0] == 0.0 and \
                i - lost_at > int(round((settings.silence + settings.ramp) / h)):
            break
    done = i + 1
    cpu = time.process_time() - cpu0
    for _ in range(3):
        _send(sock, pk.encode_bye(done), peer)
    periods = np.diff(starts[:done])
    rep = SideReport(
        role=role, clock=clock, steps_done=done, sent=sent, counts=reader.counts.as_dict(),
        events=[(int(a), int(b), e) for a, b, e in side.silence.events], peer_lost_at=lost_at,
        trace={k: v[:done] for k, v in log.items()}, failure=failure,
        cpu_per_step_us=1e6 * cpu / done,
    )
    if clock == "paced" and done > 1:
        rep.rate_hz = float(1.0 / periods.mean())
        rep.period_jitter_ms = float(1e3 * periods.std())
        p50, p99 = np.percentile(periods, [50.0, 99.0])
        rep.period_p50_ms, rep.period_p99_ms = float(1e3 * p50), float(1e3 * p99)
        rep.max_late_ms = float(1e3 * (starts[:done] - (t0 + np.arange(done) * h)).max())
    return rep


WARM_UP_STEPS = 3
"""Steps a throwaway side takes before the clock starts (:func:`warm_up`)."""


def warm_up(role: str, actors: Actors, settings: LinkSettings) -> None:
    """Load (or compile) every kernel of a side's step before the clock starts: a throwaway
    side of ``role`` on actors of its own (built from ``actors``' configuration, so the run's
    are untouched) takes :data:`WARM_UP_STEPS` steps with no peer, so that the run's first
    step costs what the others do."""
    own = build_actors(actors.config)
    side = MasterSide(own, settings) if role == "master" else SlaveSide(own, settings)
    for i in range(WARM_UP_STEPS):
        side.read(i)
        side.compute(i)
        side.apply_and_step(i)


def _send(sock: socket.socket, data: bytes, peer: tuple[str, int]) -> None:
    """Send one datagram; a peer that is gone (an ICMP error on loopback) is the silence
    detector's business, not an exception."""
    try:
        sock.sendto(data, peer)
    except OSError:
        pass


def _wait_until(t: float) -> None:
    """Sleep to ~0.3 ms before ``t``, then spin (sleep alone overshoots by ~0.1 ms)."""
    while True:
        left = t - time.perf_counter()
        if left <= 0.0:
            return
        if left > 3e-4:
            time.sleep(left - 3e-4)


def _receive_until(sock: socket.socket, reader: pk.Reader, tick: int | None,
                   now: float, timeout: float) -> bool:
    """Feed the reader what the socket holds; with ``tick``, block (up to ``timeout`` wall
    seconds of silence) until the peer's tick reaches it (or it said bye). False if the
    peer stayed silent."""
    if tick is None:
        sock.setblocking(False)
        try:
            while True:
                try:
                    data = sock.recv(2048)
                except (BlockingIOError, InterruptedError):
                    return True
                except OSError:  # loopback: an ICMP error from a peer that is gone
                    return False
                reader.feed(data, now)
        finally:
            sock.setblocking(True)
    sock.settimeout(timeout)
    try:
        while reader.tick < tick and not reader.bye_seen:
            try:
                data = sock.recv(2048)
            except TimeoutError:
                return False
            except OSError:  # loopback: the peer's socket is gone
                return False
            reader.feed(data, now)
    finally:
        sock.settimeout(None)
    return True
