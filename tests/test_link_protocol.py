"""The link's protocol against a peer that lies: packets of another session, far-future
sequence numbers and ticks, states no device can be in, forged seals. The reader drops
and counts each, and what it keeps is what the genuine peer sent."""

from __future__ import annotations

import numpy as np

from telehaptic_mj.devices.params import PHANTOM_DESKTOP
from telehaptic_mj.net import packet as pk
from telehaptic_mj.net.udp import plausible_state

H = 1e-3
X = np.array([-0.06, -0.04, 0.0])
KEY = bytes(range(32))


def _reader(codec: pk.Codec) -> pk.Reader:
    return pk.Reader(pk.MASTER_STATE, codec=codec, h=H, lead=1.0, last_tick=12000,
                     plausible=plausible_state(PHANTOM_DESKTOP))


def _state(codec: pk.Codec, seq: int, x: np.ndarray = X, t: float | None = None) -> bytes:
    z = np.zeros(3)
    return pk.encode_state(pk.MASTER_STATE, seq, seq * H if t is None else t, x, z, z, z,
                           0.0, 0.0, codec)


def test_a_forged_far_future_packet_changes_nothing_and_shuts_nothing_out() -> None:
    # What the attacker sent: CRC-valid, 3,000 steps ahead, 5 cm off; here with
    # the session id too (an on-path attacker without a key can read it off the hellos).
    codec = pk.Codec(pk.session_id(b"m" * 8, b"s" * 8))
    r = _reader(codec)
    assert r.feed(_state(codec, 100), 0.1)
    assert not r.feed(_state(codec, 3100, X + [0.05, 0, 0]), 0.1)
    assert r.counts.out_of_window == 1 and np.array_equal(r.x, X)
    # The genuine packets after it are taken, none dropped as out of order.
    for k in range(101, 200):
        assert r.feed(_state(codec, k), k * H)
    assert r.counts.accepted == 100 and r.counts.out_of_order == 0
    # A timestamp that is not its sequence number's step: the same.
    assert not r.feed(_state(codec, 201, t=1.0), 0.2)
    assert r.counts.out_of_window == 2


def test_packets_of_another_session_are_dropped() -> None:
    ours = pk.Codec(pk.session_id(b"m" * 8, b"s" * 8))
    old = pk.Codec(pk.session_id(b"M" * 8, b"s" * 8))  # a restarted master's old session
    r = _reader(ours)
    assert not r.feed(_state(old, 5), 0.005)
    assert not r.feed(_state(pk.PLAIN, 6), 0.006)
    assert not r.feed(pk.encode_tick(50, old), 0.006)
    assert r.counts.wrong_session == 3 and r.seq == -1 and r.tick == -1


def test_a_forged_tick_past_the_run_is_dropped() -> None:
    codec = pk.Codec(pk.session_id(b"m" * 8, b"s" * 8))
    r = _reader(codec)
    assert not r.feed(pk.encode_tick(2**32 - 1, codec), 0.0)
    assert r.tick == -1 and r.counts.out_of_window == 1
    r.feed(pk.encode_tick(40, codec), 0.0)
    assert r.tick == 40 and r.counts.ticks == 1


def test_states_no_device_can_be_in_are_implausible() -> None:
    codec = pk.Codec(pk.session_id(b"m" * 8, b"s" * 8))
    r = _reader(codec)
    z = np.zeros(3)
    far = _state(codec, 1, X + [1000.0, 0, 0])  # the x = 1,000 m
    just_out = _state(codec, 2, np.array([0.0, PHANTOM_DESKTOP.l2, -PHANTOM_DESKTOP.l1])
                      + [PHANTOM_DESKTOP.l1 + PHANTOM_DESKTOP.l2 + 1e-4, 0, 0])
    fast = pk.encode_state(pk.MASTER_STATE, 3, 3 * H, X, np.array([0, 0, 11.0]), z, z, 0.0,
                           0.0, codec)
    strong = pk.encode_state(pk.MASTER_STATE, 4, 4 * H, X, z, np.array([80.0, 0, 0]), z, 0.0,
                             0.0, codec)
    negative = pk.encode_state(pk.MASTER_STATE, 5, 5 * H, X, z, z, z, -1.0, 0.0, codec)
    for data in (far, just_out, fast, strong, negative):
        assert not r.feed(data, 0.01)
    assert r.counts.implausible == 5 and r.counts.accepted == 0
    # The edge of the reach itself is a pose the device has.
    edge = np.array([0.0, PHANTOM_DESKTOP.l2, -PHANTOM_DESKTOP.l1 + PHANTOM_DESKTOP.l1
                     + PHANTOM_DESKTOP.l2])
    assert r.feed(_state(codec, 6, edge), 0.01)


def test_with_a_key_only_packets_sealed_with_it_are_taken() -> None:
    session = pk.session_id(b"m" * 8, b"s" * 8)
    keyed = pk.Codec(session, KEY)
    r = _reader(keyed)
    good = _state(keyed, 10)
    assert len(good) == pk.HEADER.size + pk.STATE_BODY.size + pk.MAC_SIZE
    assert r.feed(good, 0.01)
    other_key = _state(pk.Codec(session, bytes(32)), 11, X + [0.05, 0, 0])
    flipped = bytearray(_state(keyed, 12, X + [0.05, 0, 0]))
    flipped[30] ^= 1  # a field changed after sealing
    crc_only = _state(pk.Codec(session), 13)[:-4] + bytes(pk.MAC_SIZE)
    tick = pk.encode_tick(500, pk.Codec(session, bytes(32)))
    for data in (other_key, bytes(flipped), crc_only, tick):
        assert not r.feed(data, 0.01)
    assert r.counts.unauthenticated == 4 and r.tick == -1 and np.array_equal(r.x, X)
    assert r.feed(_state(keyed, 14), 0.014)


def test_a_hello_is_read_under_the_key_and_carries_its_nonce() -> None:
    keyed = pk.Codec(pk.NO_SESSION, KEY)
    r = pk.Reader(pk.MASTER_STATE, codec=keyed)
    r.feed(pk.encode_hello("master", 1000, b"d" * 32, b"n" * 8, keyed), 0.0)
    assert r.hello_seen is not None and r.hello_seen.nonce == b"n" * 8
    r.hello_seen = None
    r.feed(pk.encode_hello("master", 1000, b"d" * 32, b"x" * 8), 0.0)  # no key: refused
    assert r.hello_seen is None and r.counts.unauthenticated == 1
