"""One side of the link as its own process, talking to the other over UDP (and, in
lockstep, over a TCP stream beside it).

* :func:`run_side` — the handshake, then the 1 kHz loop of one side (:mod:`.side`), on one
  of two clocks, returning a :class:`SideReport`;
* the channel model is applied in the sender (:class:`telehaptic_mj.net.stream.Shaper`):
  each packet is held until its scheduled arrival, lost or duplicated as the seeded
  schedule says.

Clocks:

* ``lockstep`` — simulated time. After the UDP hellos agree, the master connects a TCP
  stream to the slave's address (the same port; :class:`telehaptic_mj.net.stream.Stream`).
  After its step j a side sends on it one frame: what is due at the peer by then and a
  tick (:func:`telehaptic_mj.net.packet.encode_tick`); the slave starts step j once it has
  the master's tick j, the master once it has the slave's tick j (sent after the slave's
  step j - 1). The stream delivers every frame in order, so a run reproduces
  :func:`telehaptic_mj.net.lockstep.run_lockstep` bit for bit whatever the real network
  drops: the channel's losses are the seeded schedule's.
* ``paced`` — wall clock: step j starts at t0 + j h (sleep, then a short spin), with
  whatever UDP datagrams have arrived; the report holds the achieved rate and the period's
  median, 99th percentile and jitter. Each side warms up (:func:`warm_up`) before its
  clock starts.

A lockstep peer whose tick has not come ``peer_timeout`` wall seconds after the side began
waiting for it (before its first tick: :data:`HANDSHAKE_TIMEOUT`, as its first step
compiles), or whose stream closed, is lost: the side goes on in simulated time without it,
its silence ramp (:class:`telehaptic_mj.net.side.Silence`) takes the link's force to zero,
and the run stops once the ramp is done.
"""

from __future__ import annotations

import resource
import select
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
from telehaptic_mj.net.stream import Outbox, Shaper, Stream

CLOCKS = ("lockstep", "paced")
CPU_WINDOW = 100
"""Steps per window of :attr:`SideReport.cpu_per_step_quietest_us`."""
HANDSHAKE_TIMEOUT = 20.0
"""[s] How long a side waits for its peer's hello (the peer may still be compiling)."""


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
    cpu_per_step_quietest_us: float | None = None
    """The least of it over any :data:`CPU_WINDOW` steps in a row [us]: on a shared
    machine, what the step costs when other processes leave its caches alone."""
    cpu_system_per_step_us: float | None = None
    """The part of it spent in the kernel (the sockets' system calls, the wake-ups) [us]."""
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


def _listen_stream(sock: socket.socket) -> socket.socket:
    """The slave's stream listener on its UDP socket's address (TCP, the same port)."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        listener.bind(sock.getsockname())
    except OSError as exc:
        listener.close()
        from telehaptic_mj.errors import OptionError

        raise OptionError(f"the lockstep stream: cannot listen on TCP "
                          f"{sock.getsockname()[0]}:{sock.getsockname()[1]} ({exc.strerror})"
                          ) from None
    listener.listen(1)
    return listener


def _open_stream(role: str, listener: socket.socket | None, sock: socket.socket,
                 peer: tuple[str, int], hello: bytes, reader: pk.Reader) -> socket.socket:
    """The lockstep stream once the hellos agree: the master connects to the slave's
    address; the slave accepts a connection from the host its hello came from only, and
    answers the master's hellos meanwhile (its own may have been lost)."""
    deadline = time.monotonic() + HANDSHAKE_TIMEOUT
    while time.monotonic() < deadline:
        if role == "master":
            try:
                return socket.create_connection(peer, timeout=1.0)
            except OSError:
                time.sleep(0.05)
                continue
        assert listener is not None
        ready, _, _ = select.select([listener, sock], [], [], 0.05)
        if sock in ready:
            try:
                data = sock.recv(2048)
            except OSError:
                data = b""
            reader.hello_seen = None
            reader.feed(data, 0.0)
            if reader.hello_seen is not None and reader.hello_seen.role == "master":
                _send(sock, hello, peer)
        if listener in ready:
            conn, addr = listener.accept()
            if addr[0] == peer[0]:
                return conn
            conn.close()  # not the host that said hello
    other = "slave" if role == "master" else "master"
    raise PeerLost(f"the {other} agreed in the handshake but its lockstep stream (TCP "
                   f"{peer[0]}:{peer[1]}) did not open within {HANDSHAKE_TIMEOUT:g} s")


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
    In lockstep the packets and the ticks take the stream (:class:`Stream`; the slave
    listens on TCP at its UDP socket's address). ``say`` gets one line per silence or
    resumption."""
    n_steps, h = actors.n_steps, actors.h
    seed = actors.config.seeds[0]
    master = role == "master"
    lockstep = clock == "lockstep"
    listener = _listen_stream(sock) if lockstep and not master else None
    side = MasterSide(actors, settings) if master else SlaveSide(actors, settings)
    warm_up(role, actors, settings)
    expect = pk.SLAVE_STATE if master else pk.MASTER_STATE
    reader = pk.Reader(expect, playout=int(round(settings.playout / h)))
    codec = pk.Codec()
    hello = pk.encode_hello(role, 1000, digest)
    shaper = Shaper(channel.schedule((seed,), n_steps, h, 0 if master else 1,
                                     0 if master else 1)[0])
    outbox = Outbox(codec, pk.MASTER_STATE if master else pk.SLAVE_STATE, shaper.longest + 2)
    try:
        peer = _handshake(sock, role, digest, peer, reader)
        stream = Stream(_open_stream(role, listener, sock, peer, hello, reader),
                        codec) if lockstep else None
    finally:
        if listener is not None:
            listener.close()
    reader.hello_seen = None
    order, rows, cap = shaper.order, outbox.rows, outbox.capacity
    # The slave's packets are due at the master's next step at the earliest.
    ahead = 0 if master else 1
    if stream is not None and shaper.first_tick >= 0:
        stream.add_tick(shaper.first_tick)
        stream.flush()
    log = {k: np.zeros((n_steps, 3)) for k in ("tip", "link_force", "x_ref", "tau")}
    log["ramp"] = np.zeros(n_steps)
    sent = 0
    lost_at: int | None = None
    failure = None
    starts = np.zeros(n_steps)
    inbuf = bytearray(2048)
    inview = memoryview(inbuf)
    sock.settimeout(None)
    c = side.coupling
    events = side.silence.events
    other = "slave" if master else "master"
    marks = np.zeros(n_steps // CPU_WINDOW + 1)
    cpu0 = time.process_time()
    sys0 = resource.getrusage(resource.RUSAGE_SELF).ru_stime
    t0 = time.perf_counter()
    i = 0
    for i in range(n_steps):
        if not lockstep:
            _wait_until(t0 + i * h)
        starts[i] = time.perf_counter()
        if i % CPU_WINDOW == 0:
            marks[i // CPU_WINDOW] = time.process_time()
        side.read(i)
        # Take what has arrived (lockstep: wait for the peer's tick for this step).
        if stream is not None:
            if lost_at is None and reader.tick < i:
                # Until the peer's first tick it may still be compiling its first step.
                wait = peer_timeout if reader.tick >= 0 else HANDSHAKE_TIMEOUT
                if not stream.wait_tick(reader, i, i * h, time.monotonic() + wait):
                    lost_at = i
                    if say is not None:
                        why = ("closed its stream" if stream.broken else
                               f"silent for {wait:g} s of wall time")
                        say(f"{other} {why} at step {i}: ramping the link's force to zero "
                            f"over {1e3 * settings.ramp:g} ms")
        else:
            _drain(sock, reader, inbuf, inview, i * h)
            if reader.hello_seen is not None:  # the master has not heard our hello yet
                if not master:
                    _send(sock, hello, peer)
                reader.hello_seen = None
        if reader.playout > 0:
            if reader.release(i):
                side.inbox.take(0, reader)
        elif reader.seq != side.inbox.seq[0]:
            side.inbox.take(0, reader)
        n_events = len(events)
        side.compute(i)
        if say is not None and len(events) > n_events:
            for st, _, ev in events[n_events:]:
                say(f"link up: the {other}'s first packet at step {st} (t = {st * h:.3f} s)"
                    if ev == "up" else f"the {other} {ev} at step {st} (t = {st * h:.3f} s)")
        outbox.write(i, i * h, side.x_sensed[0], side.v_sensed[0], c.out_f[0], c.out_w[0],
                     c.out_e_port[0], c.out_e_wave[0])
        sent += 1
        if stream is not None:
            shaper.frame(i, stream, outbox)
            stream.flush_every(shaper.batch)
        else:
            # The wall clock's step, never beyond the packets written (arrival >= k + ahead).
            lo, hi = shaper.due(min(int((time.perf_counter() - t0) / h), i + ahead))
            for d in range(lo, hi):
                _send(sock, rows[order[d] % cap], peer)
        log["tip"][i] = side.tip[0]
        log["link_force"][i] = side.link_force[0]
        log["x_ref"][i] = side.x_sensed[0] if master else c.x_ref[0]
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
    cpu_sys = resource.getrusage(resource.RUSAGE_SELF).ru_stime - sys0
    bye = pk.encode_bye(done)
    if stream is not None:
        stream.add(bye)
        stream.flush()
        stream.close()
    for _ in range(3):
        _send(sock, bye, peer)
    periods = np.diff(starts[:done])
    rep = SideReport(
        role=role, clock=clock, steps_done=done, sent=sent, counts=reader.counts.as_dict(),
        events=[(int(a), int(b), e) for a, b, e in side.silence.events], peer_lost_at=lost_at,
        trace={k: v[:done] for k, v in log.items()}, failure=failure,
        cpu_per_step_us=1e6 * cpu / done, cpu_system_per_step_us=1e6 * cpu_sys / done,
    )
    windows = np.diff(marks[:done // CPU_WINDOW])
    if len(windows):
        rep.cpu_per_step_quietest_us = float(1e6 * windows.min() / CPU_WINDOW)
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


def _drain(sock: socket.socket, reader: pk.Reader, buf: bytearray, view: memoryview,
           now: float) -> None:
    """Feed the reader every datagram the socket holds, without waiting."""
    while True:
        try:
            n = sock.recv_into(buf, 0, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # loopback: an ICMP error from a peer that is gone
            return
        reader.feed(view[:n], now)
