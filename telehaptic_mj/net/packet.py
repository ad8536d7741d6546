"""The link's wire format: a versioned ``struct`` layout, encoded and decoded.

* :data:`STATE` — the per-step state packet, :data:`HELLO` — the handshake;
* :func:`encode_state`, :func:`encode_hello` — bytes to send;
* :class:`Reader` — decodes what arrives, keeps the newest state, counts and drops the bad;
* :func:`config_hash` — what both sides must agree on (model, curve, rate, coupling).

Every packet is little-endian and starts with the same 12-byte header:

======  =====  ==========================================================================
offset  type   field
======  =====  ==========================================================================
0       4s     magic ``b"THMJ"``
4       B      version (:data:`VERSION`)
5       B      kind: 1 hello, 2 master state, 3 slave state, 4 bye, 5 tick
6       H      payload length in bytes (the rest, less the CRC)
8       I      sequence number (the sender's step; a packet's copies share it)
======  =====  ==========================================================================

A state packet then holds (all float64, SI units):

======  ======  =========================================================================
offset  type    field
======  ======  =========================================================================
12      d       timestamp: the sender's simulated time of the step [s]
20      3d      x: the sender's sensed tip position [m] (world frame)
44      3d      v: its sensed tip velocity [m/s]
68      3d      f: a force [N] (slave -> master: the coupling's force on the slave)
92      3d      w: a wave variable [sqrt(W)] (u master -> slave, v slave -> master)
116     d       e_port: the energy the sender's port has put into the link so far [J]
124     d       e_wave: the wave energy the sender has sent so far [J]
132     I       CRC-32 of bytes 0..131
======  ======  =========================================================================

With ``--predict model`` and the slave's RLS on, a slave's packet for a coupling that has no
waves (``position-force``, ``tdpa``, ``tdpa-ref``) carries in ``w`` and ``e_wave`` the RLS
coefficients [a1, a2, b1] and b2 of joint ``seq`` mod 3 instead
(:mod:`telehaptic_mj.net.predict`); both sides know it from the handshake's configuration.

A bye packet (a side ends its run) and a tick (the lockstep clock over UDP: the sender
has sent everything due up to step ``seq``) have no payload. A hello packet holds the
sender's role (B: 0 master, 1 slave), the loop rate (I, Hz) and the SHA-256 of
:func:`config_hash`'s text (32s), then the CRC.
"""

from __future__ import annotations

import hashlib
import heapq
import json
import math
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAGIC = b"THMJ"
VERSION = 1
HELLO, MASTER_STATE, SLAVE_STATE, BYE, TICK = 1, 2, 3, 4, 5
KINDS = (HELLO, MASTER_STATE, SLAVE_STATE, BYE, TICK)
ROLE_CODES = {"master": 0, "slave": 1}

HEADER = struct.Struct("<4sBBHI")
STATE_BODY = struct.Struct("<d3d3d3d3ddd")
HELLO_BODY = struct.Struct("<BI32s")
CRC = struct.Struct("<I")
STATE_SIZE = HEADER.size + STATE_BODY.size + CRC.size
"""Bytes of a state packet (136)."""
HELLO_SIZE = HEADER.size + HELLO_BODY.size + CRC.size
BYE_SIZE = HEADER.size + CRC.size


def _seal(head_and_body: bytes) -> bytes:
    return head_and_body + CRC.pack(zlib.crc32(head_and_body))


def encode_state(
    kind: int, seq: int, timestamp: float, x: np.ndarray, v: np.ndarray, f: np.ndarray,
    w: np.ndarray, e_port: float, e_wave: float,
) -> bytes:
    """One state packet; ``x``, ``v``, ``f``, ``w`` (3,) each (module docstring)."""
    body = STATE_BODY.pack(timestamp, *x, *v, *f, *w, e_port, e_wave)
    return _seal(HEADER.pack(MAGIC, VERSION, kind, STATE_BODY.size, seq & 0xFFFFFFFF) + body)


def encode_hello(role: str, rate: int, digest: bytes, seq: int = 0) -> bytes:
    """The handshake: the sender's role, its loop rate [Hz] and its configuration digest."""
    body = HELLO_BODY.pack(ROLE_CODES[role], rate, digest)
    return _seal(HEADER.pack(MAGIC, VERSION, HELLO, HELLO_BODY.size, seq) + body)


def encode_bye(seq: int) -> bytes:
    """The packet a side sends when it ends a run on purpose."""
    return _seal(HEADER.pack(MAGIC, VERSION, BYE, 0, seq))


def encode_tick(step: int) -> bytes:
    """The lockstep clock's mark: everything due at the peer up to ``step`` has been sent."""
    return _seal(HEADER.pack(MAGIC, VERSION, TICK, 0, step))


_PAYLOAD = {HELLO: HELLO_BODY.size, MASTER_STATE: STATE_BODY.size, SLAVE_STATE: STATE_BODY.size,
            BYE: 0, TICK: 0}
"""Each kind's payload length [bytes]."""


class Codec:
    """Writes a session's packets into preallocated buffers (the 1 kHz loop's encoder; the
    ``encode_*`` functions give the same bytes as new objects).

    ``body_offset`` is where a packet's payload starts, ``state_size`` and ``tick_size``
    its state packet's and tick's lengths [bytes]."""

    body_offset = HEADER.size
    state_size = STATE_SIZE
    tick_size = BYE_SIZE

    def head_into(self, buf: memoryview, kind: int, length: int, seq: int) -> None:
        """The header of a packet of ``kind`` with a payload of ``length`` bytes."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, length, seq & 0xFFFFFFFF)

    def seal_into(self, buf: memoryview, seq: int) -> None:
        """Set the sequence number of the packet in ``buf`` (its whole length) and seal it:
        the CRC-32 of everything before the seal."""
        _SEQ.pack_into(buf, 8, seq & 0xFFFFFFFF)
        end = len(buf) - CRC.size
        CRC.pack_into(buf, end, zlib.crc32(buf[:end]))

    def tick_into(self, buf: memoryview, step: int) -> int:
        """A tick for ``step`` into ``buf`` (at least :attr:`tick_size` bytes); its length."""
        view = buf[:self.tick_size]
        self.head_into(view, TICK, 0, step)
        self.seal_into(view, step)
        return self.tick_size

    def packet_size(self, buf: memoryview, pos: int) -> int:
        """The length of the packet whose header starts at ``pos`` (the stream's framing),
        -1 if no packet has that header."""
        magic, version, kind, length, _ = HEADER.unpack_from(buf, pos)
        if magic != MAGIC or version != VERSION or _PAYLOAD.get(kind) != length:
            return -1
        return HEADER.size + length + CRC.size


_SEQ = struct.Struct("<I")


def config_hash(description: dict[str, Any]) -> bytes:
    """SHA-256 of a configuration's canonical JSON (sorted keys): what both sides compare
    in the handshake."""
    text = json.dumps(description, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).digest()


@dataclass
class Hello:
    role: str
    rate: int
    digest: bytes


@dataclass
class Counts:
    """What a :class:`Reader` did with the packets it was given."""

    accepted: int = 0
    malformed: int = 0
    """Too short, wrong magic, wrong length or kind, bad CRC."""
    wrong_version: int = 0
    non_finite: int = 0
    """A NaN or infinite field."""
    duplicate: int = 0
    """A sequence number already accepted."""
    out_of_order: int = 0
    """Older than the newest accepted (arrived after it)."""
    stale: int = 0
    """Sent longer ago than the reader's ``max_age``."""
    wrong_kind: int = 0
    """A well-formed packet of a kind the reader does not expect here."""
    hello: int = 0
    bye: int = 0
    ticks: int = 0

    def dropped(self) -> int:
        return (self.malformed + self.wrong_version + self.non_finite + self.duplicate
                + self.out_of_order + self.stale + self.wrong_kind)

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Reader:
    """Decodes the packets from one peer; keeps the newest valid state. Never raises.

    ``expect`` is the kind of state packet the peer sends; ``max_age`` [s] drops a packet
    whose timestamp lies further behind the reader's clock (a link that delays more than
    that is treated as silent). The newest state lives in ``seq``, ``timestamp``, ``x``,
    ``v``, ``f``, ``w``, ``e_port``, ``e_wave`` (``seq`` -1: none yet).

    ``playout`` > 0 [steps] makes the reader a jitter buffer: valid packets wait, and
    :meth:`release` at step j makes the newest one sent at or before j - ``playout`` the
    state, so a jittered stream comes out as a regular one delayed by ``playout`` (with a
    gap where packets were lost). A packet older than the state is out of order then.
    """

    expect: int
    max_age: float = 5.0
    playout: int = 0
    counts: Counts = field(default_factory=Counts)
    seq: int = -1
    timestamp: float = float("nan")
    x: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    f: np.ndarray = field(default_factory=lambda: np.zeros(3))
    w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    e_port: float = 0.0
    e_wave: float = 0.0
    hello_seen: Hello | None = None
    bye_seen: bool = False
    tick: int = -1
    """The newest lockstep tick from the peer."""
    _recent: set = field(default_factory=set)
    _pending: list = field(default_factory=list)
    """A heap of (seq, fields) waiting for their playout."""

    def feed(self, data: bytes, now: float) -> bool:
        """Take one datagram at the reader's time ``now`` [s]; True if it became the newest
        state."""
        c = self.counts
        if len(data) < HEADER.size + CRC.size:
            c.malformed += 1
            return False
        try:
            magic, version, kind, length, seq = HEADER.unpack_from(data, 0)
        except struct.error:
            c.malformed += 1
            return False
        if magic != MAGIC:
            c.malformed += 1
            return False
        if version != VERSION:
            c.wrong_version += 1
            return False
        size = _PAYLOAD.get(kind)
        if size is None or length != size or len(data) != HEADER.size + size + CRC.size:
            c.malformed += 1
            return False
        (crc,) = CRC.unpack_from(data, HEADER.size + size)
        if crc != zlib.crc32(data[: HEADER.size + size]):
            c.malformed += 1
            return False
        if kind == HELLO:
            role, rate, digest = HELLO_BODY.unpack_from(data, HEADER.size)
            names = {v: k for k, v in ROLE_CODES.items()}
            if role not in names:
                c.malformed += 1
                return False
            c.hello += 1
            self.hello_seen = Hello(names[role], rate, digest)
            return False
        if kind == BYE:
            c.bye += 1
            self.bye_seen = True
            return False
        if kind == TICK:
            c.ticks += 1
            self.tick = max(self.tick, seq)
            return False
        if kind != self.expect:
            c.wrong_kind += 1
            return False
        vals = STATE_BODY.unpack_from(data, HEADER.size)
        if not all(map(math.isfinite, vals)):
            c.non_finite += 1
            return False
        if seq in self._recent:
            c.duplicate += 1
            return False
        if seq < self.seq:
            c.out_of_order += 1
            self._remember(seq)
            return False
        if now - vals[0] > self.max_age:
            c.stale += 1
            return False
        self._remember(seq)
        c.accepted += 1
        if self.playout > 0:
            heapq.heappush(self._pending, (seq, vals))
            return False
        self._set(seq, vals)
        return True

    def release(self, step: int) -> bool:
        """With a playout delay: make the newest waiting packet sent at or before
        ``step`` - ``playout`` the state (True if one did); older waiting ones are dropped."""
        pending, limit = self._pending, step - self.playout
        if not pending or pending[0][0] > limit:
            return False
        while pending and pending[0][0] <= limit:
            seq, vals = heapq.heappop(pending)  # the newest due comes last
        self._set(seq, vals)
        return True

    def _set(self, seq: int, vals: tuple) -> None:
        self.seq = seq
        self.timestamp = vals[0]
        self.x[:] = vals[1:4]
        self.v[:] = vals[4:7]
        self.f[:] = vals[7:10]
        self.w[:] = vals[10:13]
        self.e_port, self.e_wave = vals[13], vals[14]

    def _remember(self, seq: int) -> None:
        # A window of recent sequence numbers tells a duplicate from a late original;
        # older ones are out of order anyway.
        self._recent.add(seq)
        if len(self._recent) > 4096:
            floor = self.seq - 2048
            self._recent = {s for s in self._recent if s >= floor}
