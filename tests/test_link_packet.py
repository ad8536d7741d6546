"""The link's packets and channel: bad input counted and dropped, never a crash; the
channel's loss, bursts, jitter and duplicates as stated; the couplings' energy algebra."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from telehaptic_mj.net import packet as pk
from telehaptic_mj.net.channel import ChannelModel, Deliveries
from telehaptic_mj.net.couplings import limit_wave, passivity_control

X = np.array([0.01, -0.02, 0.03])


def _state(seq: int, t: float, kind: int = pk.MASTER_STATE, x: np.ndarray = X) -> bytes:
    return pk.encode_state(kind, seq, t, x, 2 * x, 3 * x, 4 * x, 0.5, 0.25)


def _reseal(data: bytes) -> bytes:
    """The packet's bytes with a fresh CRC: a well-formed packet with a changed field."""
    body = data[: -pk.CRC.size]
    return body + pk.CRC.pack(zlib.crc32(body))


def test_a_state_packet_round_trips_every_field() -> None:
    r = pk.Reader(pk.MASTER_STATE)
    data = _state(7, 0.007)
    assert len(data) == pk.STATE_SIZE == 144
    assert r.feed(data, 0.007)
    assert r.seq == 7 and r.timestamp == 0.007
    for got, want in ((r.x, X), (r.v, 2 * X), (r.f, 3 * X), (r.w, 4 * X)):
        assert np.array_equal(got, want)
    assert (r.e_port, r.e_wave) == (0.5, 0.25)


def test_bad_packets_are_counted_dropped_and_leave_the_last_good_state() -> None:
    r = pk.Reader(pk.MASTER_STATE, max_age=1.0)
    assert r.feed(_state(10, 1.0), 1.0)
    good = r.x.copy()
    rng = np.random.default_rng(0)
    randoms = [rng.bytes(int(n)) for n in rng.integers(0, 300, 200)]
    randoms += [pk.MAGIC + rng.bytes(pk.STATE_SIZE - 4) for _ in range(50)]
    for data in randoms:
        assert not r.feed(data, 1.0)
    # Random bytes fail the magic, the version (random ones after the magic), the length
    # or the CRC: all dropped, none accepted.
    assert r.counts.dropped() == len(randoms) and r.counts.accepted == 1
    r.counts = pk.Counts()
    valid = _state(11, 1.0, x=np.array([9.0, 9.0, 9.0]))
    wrong_version = _reseal(valid[:4] + bytes([pk.VERSION + 1]) + valid[5:])
    truncated = [valid[:n] for n in (0, 5, 12, 20, pk.STATE_SIZE - 1)]
    too_long = valid + b"\0"
    wrong_length_field = _reseal(valid[:6] + struct.pack("<H", 3) + valid[8:])
    bad_crc = valid[:-1] + bytes([valid[-1] ^ 1])
    nan = _state(12, 1.0, x=np.array([np.nan, 0.0, 0.0]))
    inf = pk.encode_state(pk.MASTER_STATE, 13, 1.0, X, X, X, X, np.inf, 0.0)
    wrong_kind = _state(14, 1.0, kind=pk.SLAVE_STATE)
    for data in [wrong_version, *truncated, too_long, wrong_length_field, bad_crc, nan, inf,
                 wrong_kind]:
        assert not r.feed(data, 1.0)
    assert np.array_equal(r.x, good) and r.seq == 10
    c = r.counts
    assert c.wrong_version == 1
    assert c.non_finite == 2
    assert c.wrong_kind == 1
    assert c.malformed == len(truncated) + 3
    assert c.accepted == 0


def test_duplicates_out_of_order_and_stale_packets_are_dropped() -> None:
    r = pk.Reader(pk.MASTER_STATE, max_age=0.5)
    assert r.feed(_state(5, 0.005), 0.01)
    assert not r.feed(_state(5, 0.005), 0.01)  # the same again
    assert not r.feed(_state(3, 0.003), 0.01)  # an older one, late
    assert r.feed(_state(6, 0.006), 0.01)
    assert not r.feed(_state(9, 0.009), 0.7)  # sent 0.69 s ago > max_age
    c = r.counts
    assert (c.duplicate, c.out_of_order, c.stale, c.accepted) == (1, 1, 1, 2)
    assert c.dropped() == 3


def test_hello_carries_role_rate_and_digest_and_a_different_config_differs() -> None:
    d1 = pk.config_hash({"curve": "cubic_spheres", "rate": 1000, "coupling": "tdpa"})
    d2 = pk.config_hash({"curve": "cubic_spheres", "rate": 500, "coupling": "tdpa"})
    assert d1 != d2 and len(d1) == 32
    r = pk.Reader(pk.SLAVE_STATE)
    r.feed(pk.encode_hello("slave", 1000, d1), 0.0)
    assert r.hello_seen == pk.Hello("slave", 1000, d1)
    r.feed(pk.encode_bye(3), 0.0)
    assert r.bye_seen and r.counts.hello == 1 and r.counts.bye == 1


@pytest.mark.parametrize("burst", [0.0, 8.0])
def test_channel_loses_the_stated_share_in_bursts_of_the_stated_length(burst: float) -> None:
    ch = ChannelModel(loss=0.05, burst=burst)
    lost = ch.lost(np.random.default_rng(1), 400_000)
    # 4e5 packets: the loss share's standard error is below 1e-3 even with bursts of 8
    # (sqrt(p (1-p) L / n) ~ 1e-3); 3e-3 is three of them.
    assert abs(lost.mean() - 0.05) < 3e-3
    starts = np.flatnonzero(np.diff(lost.astype(int)) == 1)
    mean_burst = lost.sum() / max(starts.size, 1)
    expected = 1.0 / (1.0 - 0.05) if burst == 0.0 else burst
    assert abs(mean_burst - expected) / expected < 0.05


def test_channel_delays_stay_inside_the_jitter_band_and_duplicate_at_the_stated_rate() -> None:
    h, n = 1e-3, 50_000
    ch = ChannelModel(delay=0.2, jitter=0.2, duplicate=0.1)
    arr = ch.schedule((0,), n, h, 0, 0)
    d = arr[0, :, 0] - np.arange(n)
    assert d.min() >= 160 and d.max() <= 240
    assert abs(d.mean() - 200) < 1.0  # uniform: mean 200 steps, std 23/sqrt(n)
    dup = arr[0, :, 1] >= 0
    assert abs(dup.mean() - 0.1) < 0.01
    again = ch.schedule((0,), n, h, 0, 0)
    assert np.array_equal(arr, again)
    assert not np.array_equal(arr, ch.schedule((0,), n, h, 0, 1))  # the other direction


def test_deliveries_come_in_arrival_order_and_each_exactly_once() -> None:
    arr = ChannelModel(delay=0.01, jitter=0.5, duplicate=0.3).schedule((2,), 2000, 1e-3, 1, 0)
    dl = Deliveries(arr)
    got = []
    for step in range(2000 + 20):
        got += [(step, int(k)) for k in dl.at(0, step)]
    want = sorted((int(arr[0, k, c]), k) for k in range(2000) for c in range(2)
                  if arr[0, k, c] >= 0)
    assert sorted(got) == want and len(got) == len(want)
    assert all(step >= k + 1 for step, k in got)  # min_steps 1


def test_wave_transformation_conserves_power_at_each_port() -> None:
    # Master: F = b v - sqrt(2b) w_in, u = sqrt(2b) v - w_in: F v = (u^2 - w_in^2)/2.
    rng = np.random.default_rng(5)
    b = 10.0
    v, w_in = rng.normal(size=(2, 100, 3))
    f = b * v - np.sqrt(2 * b) * w_in
    u = np.sqrt(2 * b) * v - w_in
    assert np.allclose(np.sum(f * v, -1), 0.5 * (np.sum(u * u, -1) - np.sum(w_in * w_in, -1)))
    # Slave: v_d = (sqrt(2b) u - F)/b, w_out = u - sqrt(2/b) F: F v_d = (u^2 - w_out^2)/2.
    fs = rng.normal(size=(100, 3))
    vd = (np.sqrt(2 * b) * u - fs) / b
    wo = u - np.sqrt(2 / b) * fs
    assert np.allclose(np.sum(fs * vd, -1), 0.5 * (np.sum(u * u, -1) - np.sum(wo * wo, -1)))


def test_wave_limiter_never_takes_more_energy_than_was_sent() -> None:
    rng = np.random.default_rng(6)
    used = np.zeros(50)
    sent = np.zeros(50)
    h = 1e-3
    for _ in range(500):
        sent += 0.5 * h * rng.uniform(0, 2, 50)
        w = limit_wave(rng.normal(size=(50, 3)) * 2.0, used, sent, h)
        assert np.all(used <= sent * (1 + 1e-12))
        assert np.all(np.isfinite(w))


def test_passivity_controller_keeps_output_within_budget_and_never_pushes_harder() -> None:
    rng = np.random.default_rng(7)
    h = 1e-3
    e_out = np.zeros(200)
    budget = np.zeros(200)
    for _ in range(300):
        budget += h * rng.uniform(0, 0.5, 200)
        f = rng.normal(size=(200, 3))
        v = rng.normal(size=(200, 3)) * 0.1
        g = passivity_control(f, v, e_out, budget, h)
        p = np.sum(g * v, -1)
        e_out += h * np.maximum(p, 0.0)
        assert np.all(e_out <= budget + 1e-12)
        # The correction lies along v and removes at most the force's own part along it.
        along = np.sum(f * v, -1) / np.maximum(np.sum(v * v, -1), 1e-300)
        delta = (f - g)
        k = np.sum(delta * v, -1) / np.sum(v * v, -1)
        assert np.allclose(delta, k[:, None] * v)
        assert np.all(k <= np.maximum(along, 0.0) + 1e-12) and np.all(k >= -1e-12)
