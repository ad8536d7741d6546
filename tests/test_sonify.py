"""The slave tip as sound: the file's format, pitch from height, pan from x, clicks at the
spheres crossed. The tip motions are made up, so the expected sound follows from them and
from the curve's geometry (not from the code under test)."""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.outputs import sonify
from telehaptic_mj.outputs.tracefile import CONTACTS, SERIES
from telehaptic_mj.world.curve_files import builtin_curve

H = 1e-3
RATE = 22050


@pytest.fixture(scope="module")
def curve():
    return builtin_curve("cubic_spheres")


@pytest.fixture(scope="module")
def ranges(curve):
    """The ride line's x and y ranges, sampled here finely and independently."""
    ride = curve.point_at(np.linspace(0, curve.length, 20001)) + (
        curve.radius + 0.004) * np.array([0.0, 0.0, 1.0])
    return ride[:, 0].min(), ride[:, 0].max(), ride[:, 1].min(), ride[:, 1].max()


def _write_trace(path: Path, tips: np.ndarray) -> None:
    """A minimal trace file (the keys ``load_trace`` requires) with one case and seed."""
    n = len(tips)
    arrays = {key: np.zeros((1, n, 1, 3)) for key in SERIES}
    arrays["tip_slave"] = tips[None, :, None, :]
    arrays.update({key: np.zeros((1, n, 1), dtype=bool) for key in CONTACTS})
    arrays.update(cases=np.array(["3"]), surface=np.array(["spheres"]), seeds=np.array([0]),
                  steps_done=np.array([n]), time=np.arange(n) * H)
    np.savez(path, **arrays)


def _read(path: Path) -> tuple[np.ndarray, int, int]:
    with wave.open(str(path), "rb") as w:
        assert w.getsampwidth() == 2
        frames = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
        return frames.reshape(-1, w.getnchannels()) / 32767.0, w.getframerate(), w.getnchannels()


def _zero_crossing_frequency(x: np.ndarray, rate: int) -> float:
    """Frequency [Hz] from the upward zero crossings, interpolated between samples."""
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    t = (i + x[i] / (x[i] - x[i + 1])) / rate
    return (len(t) - 1) / (t[-1] - t[0])


def test_the_file_has_the_runs_length_rate_and_two_channels(tmp_path: Path, curve) -> None:
    tips = np.tile(curve.start_point(), (2500, 1))
    trace = tmp_path / "t.npz"
    _write_trace(trace, tips)
    out = tmp_path / "t.wav"
    assert main(["sonify", str(trace), "--out", str(out), "--rate", "16000"]) == 0
    samples, rate, channels = _read(out)
    assert (rate, channels) == (16000, 2)
    assert len(samples) == 2500 * 16  # 2.5 s at 16 kHz, to the sample


def test_pitch_follows_height_on_the_stated_log_scale(tmp_path: Path, curve, ranges) -> None:
    x_lo, x_hi, y_lo, y_hi = ranges
    t = np.arange(8000) * H
    y = 0.5 * (y_lo + y_hi) + 0.55 * (y_hi - y_lo) * np.sin(2 * np.pi * t / 8.0)
    # 50 mm in front of the curve: in the air, no clicks to disturb the tone.
    tips = np.column_stack([np.full_like(t, 0.5 * (x_lo + x_hi)), y, np.full_like(t, 0.05)])
    out = tmp_path / "p.wav"
    sonify.write_wav(out, sonify.sonify(tips, H, curve, rate=RATE), RATE)
    samples, rate, _ = _read(out)
    mono = samples.sum(axis=1)  # both channels carry the tone with positive gains
    win = int(0.1 * rate)
    est, ref, ys = [], [], []
    for a in range(0, len(mono) - win, win):
        tc = (a + win / 2) / rate
        yc = np.interp(tc, t, y)
        est.append(_zero_crossing_frequency(mono[a:a + win], rate))
        u = np.clip((yc - y_lo) / (y_hi - y_lo), 0, 1)
        ref.append(200.0 * 5.0 ** u)
        ys.append(yc)
    est, ref = np.array(est), np.array(ref)
    # Within a window the pitch moves by up to ~4 % (the height changes); the estimate is
    # the window's mean frequency, the reference the value at its centre.
    assert np.abs(np.log(est / ref)).max() < 0.04
    inside = (np.array(ys) > y_lo) & (np.array(ys) < y_hi)
    assert np.corrcoef(np.log(est[inside]), np.array(ys)[inside])[0, 1] > 0.99
    assert est.min() == pytest.approx(200.0, rel=0.04) and est.max() == pytest.approx(
        1000.0, rel=0.04)  # clipped at the ends of the range


def test_pan_follows_x_as_an_equal_power_pan(tmp_path: Path, curve, ranges) -> None:
    x_lo, x_hi, y_lo, y_hi = ranges
    t = np.arange(4000) * H
    x = x_lo + (x_hi - x_lo) * t / t[-1]
    tips = np.column_stack([x, np.full_like(t, 0.5 * (y_lo + y_hi)), np.full_like(t, 0.05)])
    out = tmp_path / "x.wav"
    sonify.write_wav(out, sonify.sonify(tips, H, curve, rate=RATE), RATE)
    samples, rate, _ = _read(out)
    win = int(0.05 * rate)
    for a in range(0, len(samples) - win, win):
        left, right = np.sqrt(np.mean(samples[a:a + win] ** 2, axis=0))
        pan = np.arctan2(right, left) / (np.pi / 2)
        xc = np.interp((a + win / 2) / rate, t, x)
        # 50 ms windows: x moves 1.25 % of its range within one; 16-bit rounding is 1e-4.
        assert pan == pytest.approx((xc - x_lo) / (x_hi - x_lo), abs=0.01)
        assert left**2 + right**2 == pytest.approx(0.4**2 / 2, rel=0.02)  # equal power


def _click_onsets(mono: np.ndarray, rate: int) -> np.ndarray:
    """Times [s] where the 5 kHz clicks start: the second difference attenuates the
    <= 1 kHz tone ~20x relative to them."""
    d2 = np.abs(np.diff(mono, 2))
    loud = d2 > 0.15
    starts = np.flatnonzero(loud & ~np.concatenate([[False], loud[:-1]]))
    onsets = [starts[0]] if starts.size else []
    for i in starts[1:]:
        if i - onsets[-1] > 0.004 * rate:  # one click lasts 3 ms
            onsets.append(i)
    return np.array(onsets) / rate


def test_a_click_sounds_at_each_sphere_the_tip_passes(tmp_path: Path, curve) -> None:
    v = 0.014  # [m/s], the thesis's trainer
    s = np.arange(0.002, curve.length - 0.002, v * H)
    ride = curve.point_at(s) + (curve.radius + 0.004) * curve.touch_normal
    out = tmp_path / "c.wav"
    sonify.write_wav(out, sonify.sonify(ride, H, curve, rate=RATE), RATE)
    samples, rate, _ = _read(out)
    onsets = _click_onsets(samples.sum(axis=1), rate)
    spacing = curve.length / (curve.count - 1)
    expected = (np.arange(1, curve.count - 1) * spacing - 0.002) / v  # the interior spheres
    assert len(onsets) == len(expected)
    # The click starts at the first 1 ms step after the crossing, and the detector fires
    # within the click's first 0.7 ms (its Hann window rises from 0).
    lag = onsets - expected
    assert lag.min() > -1e-4 and lag.max() < 1.7e-3


def test_a_tip_resting_on_a_sphere_clicks_once(curve) -> None:
    centre_s = 5 * curve.spacing
    t = np.arange(2000) * H
    s = centre_s + 0.0002 * np.sin(2 * np.pi * 5 * t + 0.3)  # 0.2 mm tremor on the top
    ride = curve.point_at(s) + (curve.radius + 0.004) * curve.touch_normal
    assert len(sonify.crossings(curve, ride)) == 1


def test_no_click_in_the_air(curve) -> None:
    s = np.linspace(0.0, curve.length, 5000)
    above = curve.point_at(s) + (curve.radius + 0.004 + 0.01) * curve.touch_normal
    assert len(sonify.crossings(curve, above)) == 0


def test_a_case_not_in_the_trace_is_one_line(tmp_path: Path, curve, capsys) -> None:
    trace = tmp_path / "t.npz"
    _write_trace(trace, np.tile(curve.start_point(), (100, 1)))
    assert main(["sonify", str(trace), "--case", "4", "--out", str(tmp_path / "o.wav")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "telehaptic sonify: --case 4: not in the trace (it holds 3)"


def _write_recorded_trace(path: Path, tips: np.ndarray, curve_name: str) -> None:
    """A trace as ``run --trace`` writes it since it records the curve."""
    from telehaptic_mj.outputs.tracefile import CURVE_KEYS, curve_record

    _write_trace(path, tips)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    record = curve_record(builtin_curve(curve_name))
    arrays.update({k: np.array([v]) for k, v in zip(CURVE_KEYS, record, strict=True)})
    np.savez(path, **arrays)


def test_sonify_uses_the_curve_the_trace_records(tmp_path: Path, capsys) -> None:
    sine = builtin_curve("sine_spheres")
    s = np.linspace(0.0, sine.length, 6000)
    tips = sine.ride_point_at(s)  # the tip rides the whole sine at 6 s
    trace = tmp_path / "t.npz"
    _write_recorded_trace(trace, tips, "sine_spheres")
    assert main(["sonify", str(trace), "--out", str(tmp_path / "o.wav")]) == 0
    out, err = capsys.readouterr()
    # Every sphere is passed once riding the line from start to end; the cubic (the old
    # default) would have counted its own centres against this path.
    assert f"{len(sonify.crossings(sine, tips))} clicks" in out and err == ""
    assert len(sonify.crossings(sine, tips)) >= sine.count - 2


def test_sonify_refuses_a_curve_other_than_the_recorded_one_in_one_line(
        tmp_path: Path, capsys) -> None:
    sine = builtin_curve("sine_spheres")
    trace = tmp_path / "t.npz"
    _write_recorded_trace(trace, sine.ride_point_at(np.linspace(0, sine.length, 500)),
                          "sine_spheres")
    other = Path(builtin_curve("cubic_spheres").source)
    code = main(["sonify", str(trace), "--curve", str(other), "--out", str(tmp_path / "o.wav")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert f"--curve {other}: not the curve case 3 ran" in err and "sine_spheres.json" in err
    same = Path(sine.source)
    assert main(["sonify", str(trace), "--curve", str(same), "--out",
                 str(tmp_path / "o.wav")]) == 0


def test_a_trace_without_a_curve_record_says_which_curve_it_assumes(
        tmp_path: Path, curve, capsys) -> None:
    trace = tmp_path / "t.npz"
    _write_trace(trace, np.tile(curve.start_point(), (100, 1)))
    assert main(["sonify", str(trace), "--out", str(tmp_path / "o.wav")]) == 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "records no curve" in err and "cubic_spheres" in err
