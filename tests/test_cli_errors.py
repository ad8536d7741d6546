"""The command line under bad input, instability and Ctrl-C.

Claims: every bad option or curve file exits 2 with exactly one line on stderr naming the
option or the file and field, before anything is simulated; an unstable run exits 3 with
the step and the quantity and still writes its JSON (marked failed) and recording; an
interrupted run exits 130 with one line and leaves the previous output untouched.

The subprocess tests run ``python -m telehaptic_mj`` (all at once, they are independent);
the fuzz tests call :func:`telehaptic_mj.cli.main` in-process, which is ~1000x cheaper per
case. A run that is valid by accident is 1.05 s of case 1 (valid whichever holds the loop
puts at both ends: just over two 0.5 s holds).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.devices.params import asset_path
from telehaptic_mj.experiments import experiment
from telehaptic_mj.world.hands import HandImpedance

SHORT = "1.05"
"""[s] A short run that is valid with holds of up to 0.5 s at each end."""


def _call(argv: Sequence[str]) -> int:
    """``telehaptic ARGV`` in-process; argparse's own errors exit through SystemExit."""
    try:
        return main(list(argv))
    except SystemExit as exc:
        return int(exc.code)


def _good(name: str = "cubic_spheres") -> dict:
    return json.loads(asset_path(f"curves/{name}.json").read_text())


# --- through the real command (subprocesses) ---------------------------------------------


def _subprocess_cases(tmp: Path) -> dict[str, tuple[list[str], list[str]]]:
    """id -> (arguments after ``python -m telehaptic_mj``, words the one line must hold)."""
    a_file = tmp / "a_file"
    a_file.write_text("not a folder")
    not_json = tmp / "not_json.json"
    not_json.write_text("{ name: cubic")
    far = _good()
    far["path"] = [[x + 0.5, y, z] for x, y, z in far["path"]]
    far_path = tmp / "far.json"
    far_path.write_text(json.dumps(far))
    missing = tmp / "missing.json"
    run = ["run", "--quiet"]
    return {
        "unknown_case": (run + ["--case", "9"], ["--case", "invalid choice"]),
        "negative_duration": (run + ["--case", "1", "--duration", "-1"], ["--duration", "> 0"]),
        "lambda_above_1": (run + ["--case", "3", "--lambda", "1.5"], ["--lambda", "(0, 1]"]),
        "negative_contact_k": (
            run + ["--case", "2", "--contact-k", "-0.1"],
            ["--contact-k", ">= 0"],
        ),
        "seed_not_integer": (run + ["--case", "1", "--seed", "1.5"], ["--seed", "integer"]),
        "json_folder_is_a_file": (
            run + ["--case", "1", "--json", str(a_file / "sub" / "out.json")],
            ["--json", "is a file, not a folder"],
        ),
        "rrd_suffix": (run + ["--case", "1", "--rrd", str(tmp / "out.txt")], ["--rrd", ".rrd"]),
        "curve_missing": (
            run + ["--case", "2", "--curve", str(missing)],
            [str(missing), "field '(file)'", "no such file"],
        ),
        "curve_not_json": (
            run + ["--case", "2", "--curve", str(not_json)],
            [str(not_json), "field '(file)'", "not valid JSON"],
        ),
        "curve_out_of_reach": (
            run + ["--case", "2", "--curve", str(far_path)],
            [str(far_path), "field 'path'", "out of its reach"],
        ),
        "sweep_unknown_param": (
            ["sweep", "--param", "stiffness=1", "--out", str(tmp / "s.csv")],
            ["--param stiffness", "valid names", "contact_k"],
        ),
        "bench_zero_duration": (["bench", "--duration", "0"], ["--duration", "> 0"]),
    }


SUBPROCESS_IDS = [
    "unknown_case",
    "negative_duration",
    "json_folder_is_a_file",
    "curve_out_of_reach",
    "sweep_unknown_param",
]
"""The representative set run as real processes (each pays ~1.5 s of imports)."""


@pytest.fixture(scope="module")
def subprocess_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    """The cases of SUBPROCESS_IDS, run concurrently: id -> (rc, stdout, stderr, words)."""
    tmp = tmp_path_factory.mktemp("cli")
    cases = _subprocess_cases(tmp)
    procs = {
        key: subprocess.Popen(
            [sys.executable, "-m", "telehaptic_mj", *cases[key][0]],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp,
        )
        for key in SUBPROCESS_IDS
    }
    out = {}
    for key, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=120)
        out[key] = (proc.returncode, stdout, stderr, cases[key][1])
    return out


def _check_one_line(rc: int, stdout: str, stderr: str, words: list[str]) -> None:
    assert rc == 2, (stdout, stderr)
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert stdout == ""  # failed in validation: no table, nothing simulated


@pytest.mark.parametrize("key", SUBPROCESS_IDS)
def test_bad_input_exits_2_with_one_line_naming_what_is_wrong(
    subprocess_results: dict[str, tuple], key: str
) -> None:
    _check_one_line(*subprocess_results[key])


ALL_IDS = [
    "unknown_case",
    "negative_duration",
    "lambda_above_1",
    "negative_contact_k",
    "seed_not_integer",
    "json_folder_is_a_file",
    "rrd_suffix",
    "curve_missing",
    "curve_not_json",
    "curve_out_of_reach",
    "sweep_unknown_param",
    "bench_zero_duration",
]


def test_every_case_is_listed(tmp_path: Path) -> None:
    assert sorted(_subprocess_cases(tmp_path)) == sorted(ALL_IDS)
    assert set(SUBPROCESS_IDS) <= set(ALL_IDS)


@pytest.mark.parametrize("key", ALL_IDS)
def test_bad_input_in_process_exits_2_with_one_line_naming_what_is_wrong(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], key: str
) -> None:
    argv, words = _subprocess_cases(tmp_path)[key]
    rc = _call(argv)
    out, err = capsys.readouterr()
    _check_one_line(rc, out, err, words)


# --- fuzz: hundreds of bad curve files and option sets, in-process -------------------------

ODD_VALUES = [None, True, "x", [], {}, [1, 2], -1, 0, 10**400, 1e308, -3.5, "NaN"]


def _bad_curve_texts(rng: np.random.Generator, tmp: Path) -> list[tuple[str, Path]]:
    """(kind, file) pairs of curve files broken in every way the issue lists."""
    out: list[tuple[str, Path]] = []
    k = 0

    def emit(kind: str, text: str | bytes) -> None:
        nonlocal k
        path = tmp / f"curve_{k:03d}_{kind}.json"
        k += 1
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
        out.append((kind, path))

    for _ in range(5):
        out.append(("missing", tmp / f"missing_{k}.json"))
        k += 1
    folder = tmp / "a_folder.json"
    folder.mkdir()
    out.append(("directory", folder))
    emit("empty", "")
    emit("binary", bytes(rng.integers(128, 256, 64, dtype=np.uint8)))
    emit("deep", "[" * 100000 + "]" * 100000)
    for top in ("[1, 2, 3]", "42", '"curve"', "null"):
        emit("not_object", top)
    for i in range(30):  # cut-off text
        text = json.dumps(_good("cubic_spheres" if i % 2 else "cubic_tori"))
        emit("truncated", text[: int(rng.integers(1, len(text) - 1))])
    required = ["name", "primitive", "count", "size", "path"]
    for i in range(25):  # a required field missing, or an unknown one added
        data = _good()
        if i % 2:
            del data[required[i % len(required)]]
        else:
            data[str(rng.choice(["colour", "radius", "points", "Name"]))] = 1
        emit("fields", json.dumps(data))
    for i in range(35):  # a field of the wrong type or value
        data = _good("cubic_spheres" if i % 3 else "cubic_tori")
        key = str(rng.choice(["name", "primitive", "count", "size", "path", "touch_normal"]))
        data[key] = ODD_VALUES[int(rng.integers(len(ODD_VALUES)))]
        emit("wrong_type", json.dumps(data))
    for _ in range(20):  # too few control points
        data = _good()
        data["path"] = data["path"][: int(rng.integers(0, 4))]
        emit("too_few_points", json.dumps(data))
    for i in range(25):  # a non-finite number (JSON's NaN/Infinity tokens, or 1e999)
        data = _good()
        p, j = int(rng.integers(len(data["path"]))), int(rng.integers(3))
        token = str(rng.choice(["NaN", "Infinity", "-Infinity", "1e999"]))
        data["path"][p][j] = "__TOKEN__"
        if i % 4 == 0:
            data["path"][p][j] = 0.0
            data["size"] = {"radius": "__TOKEN__"}
        emit("non_finite", json.dumps(data).replace('"__TOKEN__"', token))
    for i in range(30):  # the path outside both devices' workspace
        data = _good("cubic_spheres" if i % 2 else "cubic_tori")
        axis = int(rng.integers(3))
        shift = float(rng.choice([-1.0, 1.0])) * float(rng.uniform(0.3, 2.0))
        scale = 1000.0 if i % 5 == 0 else 1.0  # millimetres written as metres
        data["path"] = [
            [scale * v + (shift if a == axis else 0.0) for a, v in enumerate(p)]
            for p in data["path"]
        ]
        emit("outside_workspace", json.dumps(data))
    for i in range(20):  # sizes: non-positive, absurd, or a torus hole the tip cannot pass
        data = _good("cubic_tori" if i % 2 else "cubic_spheres")
        bad = float(rng.choice([-0.004, 0.0, 5.0, 1e300]))
        if data["primitive"] == "torus" and i % 4 == 1:
            data["size"] = {"major_radius": 0.006, "minor_radius": 0.002}
        else:
            data["size"] = {key: bad for key in data["size"]}
        emit("sizes", json.dumps(data))
    for _ in range(20):  # the path runs along the touch normal: the start sits in a primitive
        data = _good()
        x0, y0 = rng.uniform(-0.005, 0.005, 2)
        length = float(rng.uniform(0.04, 0.06))
        n = int(rng.integers(5, 9))
        data["path"] = [[x0, y0, z] for z in np.linspace(-length / 2, length / 2, n)]
        data["count"] = int(rng.integers(25, 60))
        data["touch_normal"] = [0, 0, 1]
        emit("start_overlaps", json.dumps(data))
    return out


EXPECTED = {
    "missing": ["no such file"],
    "directory": ["is a directory"],
    "truncated": ["not valid JSON"],
    "too_few_points": ["at least 4 control points"],
    "non_finite": ["must be finite"],
    "outside_workspace": ["out of its reach", "outside its joint limits", "from the origin"],
    "start_overlaps": ["tip's start", "outside its joint limits", "out of its reach"],
}
"""What the one line must say, per kind of broken file (any of the words)."""


def test_fuzzed_bad_curve_files_exit_2_with_one_line_naming_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(5)
    files = _bad_curve_texts(rng, tmp_path)
    assert len(files) >= 200
    valid = []
    for kind, path in files:
        capsys.readouterr()
        rc = _call(["run", "--case", "1", "--duration", SHORT, "--quiet", "--curve", str(path)])
        out, err = capsys.readouterr()
        if rc == 0:  # a mutation that happens to be a usable curve: it must run cleanly
            assert err == "" and "free space" in out, (kind, err)
            valid.append(kind)
            continue
        assert rc == 2, (kind, path.read_text()[:200] if path.is_file() else path, err)
        lines = err.splitlines()
        assert len(lines) == 1, (kind, err)
        assert lines[0].startswith(f"telehaptic run: {path}: field '"), (kind, lines[0])
        assert any(w in lines[0] for w in EXPECTED.get(kind, [""])), (kind, lines[0])
        assert out == ""
    # Nearly every file is broken by construction; the few that are not still ran.
    assert len(valid) <= len(files) // 20, valid


def test_curve_whose_start_overlaps_a_sphere_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _good()
    data["path"] = [[0.0, 0.0, z] for z in np.linspace(-0.03, 0.03, 7)]
    path = tmp_path / "up.json"
    path.write_text(json.dumps(data))
    assert _call(["run", "--case", "2", "--quiet", "--curve", str(path)]) == 2
    err = capsys.readouterr().err
    assert "field 'path'" in err and "tip's start" in err and "penetrates" in err


# Option values: the bad ones fail by construction, the good ones are cheap.
BAD = {
    "duration": [
        "-1",
        "0",
        "nan",
        "inf",
        "-inf",
        "abc",
        "",
        "1e400",
        "-0",
        "1e-400",
        "1800.5",
        "1e9",
        "0x10",
        "1,5",
    ],
    "lambda": ["0", "-0.5", "1.0001", "nan", "inf", "x", "", "2", "-inf"],
    "contact-k": ["-1", "-1e-9", "nan", "inf", "-inf", "x", ""],
    "contact-b": ["-1", "-0.4", "nan", "inf", "x", ""],
    "seed": ["-1", "1.5", "x", "", "1e3", "nan"],
    "case": ["0", "5", "3f", "all", "", "33"],
    "rrd": ["out.txt", "noext", "out.rrd.bak"],
}
GOOD = {
    "duration": [SHORT],
    "lambda": ["0.5", "1", "0.98"],
    "contact-k": ["0", "0.3", "1.2"],
    "contact-b": ["0", "0.1"],
    "seed": ["0", "3"],
    "case": ["1"],
}
KEYWORDS = {
    "duration": ["duration"],
    "lambda": ["lambda"],
    "contact-k": ["contact stiffness"],
    "contact-b": ["contact damping"],
    "seed": ["seed"],
    "case": ["--case"],
    "rrd": ["--rrd"],
    "json": ["--json"],
    "bogus": ["unrecognized arguments"],
    "exclusive": ["not allowed with"],
    "both_zero": ["contact stiffness and damping"],
}


def _option_sets(rng: np.random.Generator, tmp: Path, n: int) -> list[tuple[list[str], set]]:
    """(argv, the options that are wrong) for ``n`` random option sets."""
    a_file = tmp / "a_file"
    a_file.write_text("x")
    bad_json = [str(a_file / "out.json"), str(tmp), str(a_file / "x" / "y" / "z.json")]
    sets = []
    for _ in range(n):
        chosen = {k: str(rng.choice(v)) for k, v in GOOD.items()}
        wrong: set[str] = set()
        extra: list[str] = []
        if rng.random() > 0.05:  # 5 % are left valid, to check the checks let them through
            names = list(BAD) + ["json", "bogus", "exclusive"]
            for name in rng.choice(names, size=int(rng.integers(1, 4)), replace=False):
                name = str(name)
                wrong.add(name)
                if name == "json":
                    extra += [f"--json={rng.choice(bad_json)}"]
                elif name == "bogus":
                    extra += ["--bogus=1"]
                elif name == "exclusive":
                    extra += ["--all"]
                else:
                    chosen[name] = str(rng.choice(BAD[name]))
        if chosen["contact-k"] in ("0", "-0") and chosen["contact-b"] == "0":
            wrong.add("both_zero")
        # --no-probe: the options are what is fuzzed; a valid set's run would otherwise
        # start with the probe's pushes (seconds each for a contact law the probe cache has
        # not seen), which tests/test_probe.py and tests/test_budget.py hold.
        argv = (["run", "--quiet", "--no-probe"] + [f"--{k}={v}" for k, v in chosen.items()]
                + extra)
        if "json" not in wrong and rng.random() < 0.3:
            argv.append(f"--json={tmp / 'out' / 'ok.json'}")
        sets.append((argv, wrong))
    return sets


def test_fuzzed_option_sets_exit_2_with_one_line_naming_a_wrong_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(55)
    sets = _option_sets(rng, tmp_path, 240)
    ran = 0
    for argv, wrong in sets:
        capsys.readouterr()
        rc = _call(argv)
        out, err = capsys.readouterr()
        if not wrong:
            assert rc == 0 and err == "", (argv, err)
            ran += 1
            continue
        assert rc == 2, (argv, out, err)
        lines = err.splitlines()
        assert len(lines) == 1, (argv, err)
        assert "Traceback" not in err
        words = [w for name in wrong for w in KEYWORDS[name]]
        assert any(w in lines[0] for w in words), (argv, lines[0])
        assert out == ""
    assert 0 < ran < len(sets) // 10  # the valid ones ran, and they were few (cheap test)


# --- instability ----------------------------------------------------------------------------


def _stiff_trainer(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every case unstable at its first step: a 1e7 N/m trainer hand at 1 kHz."""
    original = experiment.case_config

    def unstable(key, curves=None, **overrides):
        return original(key, curves, **{**overrides, "trainer": HandImpedance(stiffness=1e7)})

    monkeypatch.setattr(experiment, "case_config", unstable)


def test_run_cases_keeps_an_unstable_case_marked_failed_with_step_and_quantity() -> None:
    outcomes = experiment.run_cases(["2"], trainer=HandImpedance(stiffness=1e7), duration=2.0)
    report = experiment.report_dict(outcomes)
    case = report["cases"]["2"]
    assert report["status"] == "failed" and case["status"] == "failed"
    assert case["steps"] < 2000
    failure = outcomes[0].result.failure
    assert failure is not None and failure.exit_code == 3
    assert f"step {failure.step}" in case["failure"] and failure.quantity in case["failure"]


def test_unstable_run_exits_3_naming_step_and_quantity_and_still_writes_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _stiff_trainer(monkeypatch)
    out_json = tmp_path / "out" / "cases.json"
    rc = _call(["run", "--case", "2", "--duration", "2", "--quiet", "--json", str(out_json)])
    out, err = capsys.readouterr()
    assert rc == 3
    assert "Traceback" not in err
    assert err.splitlines()[-1].startswith("telehaptic run: case 2: unstable at step ")
    assert "joint speed" in err.splitlines()[-1]
    report = json.loads(out_json.read_text())
    assert report["status"] == "failed"
    assert report["cases"]["2"]["status"] == "failed"
    assert "unstable at step" in report["cases"]["2"]["failure"]
    assert "FAILED" in out


def test_unstable_run_still_writes_its_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _stiff_trainer(monkeypatch)
    rrd = tmp_path / "cases.rrd"
    rc = _call(["run", "--case", "2", "--duration", "2", "--quiet", "--rrd", str(rrd)])
    capsys.readouterr()
    assert rc == 3
    written = sorted(tmp_path.glob("*.rrd"))
    assert written and all(p.stat().st_size > 0 for p in written)


def test_table_of_a_failed_run_with_missing_metrics_still_prints_and_writes_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # A run that diverged between two watchdog checks can leave non-finite rows in its
    # trace; the report holds those metrics as None.
    _stiff_trainer(monkeypatch)
    original = experiment.report_dict

    def with_holes(outcomes):
        report = original(outcomes)
        for case in report["cases"].values():
            case["rms_tip_error_mm"] = None
            case["relative_tracking_error"] = [None, 0.1, None]
        return report

    monkeypatch.setattr(experiment, "report_dict", with_holes)
    out_json = tmp_path / "cases.json"
    rc = _call(["run", "--case", "2", "--duration", "2", "--quiet", "--json", str(out_json)])
    out, err = capsys.readouterr()
    assert rc == 3 and "Traceback" not in err
    assert json.loads(out_json.read_text())["cases"]["2"]["rms_tip_error_mm"] is None
    assert "FAILED" in out


# --- Ctrl-C and atomic outputs -------------------------------------------------------------


class _InterruptHalfway:
    """A progress bar that presses Ctrl-C half way through the first case."""

    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.calls = 0

    def update(self, label: str, done: int, total: int) -> None:
        self.calls += 1
        if 0 < done >= total // 2:
            raise KeyboardInterrupt

    def close(self) -> None:
        pass


def test_interrupted_run_exits_130_and_leaves_the_previous_json_intact(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import telehaptic_mj.cli.run as cli_run

    previous = tmp_path / "cases.json"
    previous.write_text('{"previous": true}\n')
    before = previous.read_bytes()
    monkeypatch.setattr(cli_run, "Progress", _InterruptHalfway)
    rc = _call(["run", "--case", "1", "--duration", "2", "--json", str(previous)])
    out, err = capsys.readouterr()
    assert rc == 130
    assert err.splitlines() == ["telehaptic run: interrupted"]
    assert previous.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.json"]  # no temp files


def test_atomic_json_write_interrupted_mid_write_keeps_the_previous_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import telehaptic_mj.io as tio

    path = tmp_path / "out.json"
    tio.atomic_write_json(path, {"n": 1})
    before = path.read_bytes()

    def interrupted_fsync(fd: int) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(tio.os, "fsync", interrupted_fsync)
    with pytest.raises(KeyboardInterrupt):
        tio.atomic_write_json(path, {"n": 2, "big": list(range(10000))})
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_run_options_are_checked_with_a_constructed_namespace(tmp_path: Path) -> None:
    # cli.run.main is callable without the parser: its own checks still hold.
    import argparse

    import telehaptic_mj.cli.run as cli_run
    from telehaptic_mj.errors import OptionError

    args = argparse.Namespace(
        all=False,
        case="1",
        curve=None,
        duration=1000.0,
        seed=[0, 1],
        contact_k=0.6,
        contact_b=0.4,
        lam=0.98,
        json=None,
        rrd=None,
        trace=None,
        quiet=True,
    )
    with pytest.raises(OptionError, match="simulated seconds per run"):
        cli_run.main(args)
    args.duration, args.seed, args.json = 2.0, None, tmp_path
    with pytest.raises(OptionError, match="is a folder"):
        cli_run.main(args)
