"""Tests of ``telehaptic run --trace`` and :mod:`telehaptic_mj.outputs.tracefile`.

One short run of case 3 through the command line, read back with
:func:`telehaptic_mj.outputs.tracefile.load_trace`: shapes, the sensing chain's bounds (the
default sensing quantises the encoders and delays the readings by one step), the torque
limits, and the file's metadata. Bad paths fail before any step, with exit code 2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main as cli_main
from telehaptic_mj.control.sensing import Sensing, encoder_quantum, torque_quantum
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.outputs.tracefile import CONTACTS, SERIES, load_trace

DURATION = 0.3
"""[s] Long enough for the trainer to start moving (the hold is a tenth of the run)."""


@pytest.fixture(scope="module")
def trace(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    path = tmp_path_factory.mktemp("trace") / "out" / "case3.npz"
    rc = cli_main(
        ["run", "--case", "3", "--duration", str(DURATION), "--quiet", "--trace", str(path)]
    )
    assert rc == 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["case3.npz"]  # no temp files
    return load_trace(path)


def test_trace_has_a_case_axis_and_documented_shapes(trace: dict[str, np.ndarray]) -> None:
    n = int(round(DURATION / 1e-3))
    assert trace["cases"].tolist() == ["3"]
    assert trace["surface"].tolist() == ["spheres"]
    assert trace["seeds"].tolist() == [0]
    assert trace["steps_done"].tolist() == [n]
    np.testing.assert_allclose(trace["time"], np.arange(n) * 1e-3)
    for key in SERIES:
        assert trace[key].shape == (1, n, 1, 3), key
        assert np.isfinite(trace[key]).all(), key
    for key in CONTACTS:
        assert trace[key].shape == (1, n, 1) and trace[key].dtype == bool, key
    assert trace["contact_master"].any()  # the trainer presses on the spheres


def test_sensed_angles_are_the_encoders_reading_of_one_step_ago(
    trace: dict[str, np.ndarray],
) -> None:
    profile = Sensing().for_device(PHANTOM_15)
    assert profile.delay == 1  # the default chain this test describes
    q = encoder_quantum(PHANTOM_15, profile)
    true = trace["theta_slave"][0, :, 0]
    sensed = trace["theta_slave_sensed"][0, :, 0]
    step = np.abs(np.diff(true, axis=0, prepend=true[:1]))
    assert (np.abs(sensed - true) <= q + step + 1e-12).all()
    # Whole encoder counts, and not the true angles.
    counts = sensed / q
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
    assert np.abs(sensed - true).max() > 0


def test_applied_torque_is_the_saturated_rounded_command(trace: dict[str, np.ndarray]) -> None:
    limit = trace["tau_slave_limit"]
    np.testing.assert_array_equal(limit, PHANTOM_15.torque_limit_array)
    tau, cmd = trace["tau_slave"][0, :, 0], trace["tau_slave_cmd"][0, :, 0]
    assert (np.abs(tau) <= limit).all()
    # The command may exceed the limits; what is applied is it clipped, to one DAC count.
    dac = torque_quantum(PHANTOM_15, Sensing().for_device(PHANTOM_15))
    assert (np.abs(tau - np.clip(cmd, -limit, limit)) <= dac / 2 + 1e-12).all()


@pytest.mark.parametrize("name", ["trace.npy", "trace", "trace.npz.bak", "trace.json"])
def test_a_trace_name_not_ending_in_npz_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / name
    rc = cli_main(["run", "--case", "3", "--duration", "1", "--quiet", "--trace", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and "--trace" in lines[0] and ".npz" in lines[0]
    assert not path.exists()


def test_a_trace_path_that_is_a_folder_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "x.npz"
    folder.mkdir()
    rc = cli_main(["run", "--case", "3", "--duration", "1", "--quiet", "--trace", str(folder)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "is a folder" in err


def test_a_run_that_stopped_early_is_padded_with_nan(tmp_path: Path) -> None:
    from telehaptic_mj.experiments.experiment import run_cases
    from telehaptic_mj.outputs.tracefile import write_trace
    from telehaptic_mj.world.hands import HandImpedance

    # A 1e7 N/m trainer hand at 1 kHz diverges within the first steps.
    outcomes = run_cases(["2"], trainer=HandImpedance(stiffness=1e7), duration=DURATION)
    assert outcomes[0].failed
    data = load_trace(write_trace(tmp_path / "failed.npz", outcomes))
    n, done = data["time"].size, int(data["steps_done"][0])
    assert n == int(round(DURATION / 1e-3)) and done < n
    for key in SERIES:
        assert np.isnan(data[key][0, done:]).all() and np.isfinite(data[key][0, :done]).all()
    for key in CONTACTS:
        assert not data[key][0, done:].any()


def test_the_trace_records_the_curve_the_case_ran(trace: dict[str, np.ndarray]) -> None:
    import hashlib
    import json

    from telehaptic_mj.outputs.tracefile import recorded_curve
    from telehaptic_mj.world.curve_files import builtin_curve

    cubic = builtin_curve("cubic_spheres")  # case 3's default curve
    assert str(trace["curve_path"][0]) == cubic.source
    assert str(trace["curve_sha256"][0]) == hashlib.sha256(
        Path(cubic.source).read_bytes()).hexdigest()
    data = json.loads(str(trace["curve_json"][0]))
    assert data["count"] == cubic.count and data["primitive"] == "sphere"
    rebuilt = recorded_curve(trace, 0, "trace")
    np.testing.assert_array_equal(rebuilt.centres, cubic.centres)  # the same spline, bit for bit
