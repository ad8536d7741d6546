"""Hard to misuse: companions only when needed, ``--json -``, one shared set of ranges and
option types, no traceback, and the smaller rules of the command line.

Claims: a sphere zig-zag whose tube would pinch runs cases 1-3 and skips 4 with the reason
(stderr and JSON); a horizontal tube without ``touch_normal`` runs case 4 and, through its
sphere companion below it, case 2; ``--json -`` puts only the JSON on stdout; run and sweep
accept and refuse the same parameter values; every numeric option refuses nan, inf and
out-of-range values with one line naming the unit; an unexpected exception is one line
with exit 1 (the traceback only under ``--debug``); view names a directory and a
non-recording as such before it looks for a display.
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
from telehaptic_mj.experiments.cases import CASES, companion, curves_for, is_companion
from telehaptic_mj.sweeps import ranges
from telehaptic_mj.sweeps.grid import PARAMS, parse_param
from telehaptic_mj.world.curve_files import curve_from_dict, load_curve, path_normal
from telehaptic_mj.world.hands import MAX_SPEED

SHORT = "1.05"
"""[s] A short run, valid with the trainer's 0.5 s holds at both ends."""


def _call(argv: Sequence[str]) -> int:
    return main(list(argv))


def _zigzag() -> dict:
    """Spheres on a zig-zag (10 mm steps, +-5 mm): fine as bumps, but a tube of 9 mm
    rings on its ride line is pinched at the bends."""
    xs = np.arange(-0.05, 0.0501, 0.01)
    return {"name": "zigzag", "primitive": "sphere", "count": 27, "size": {"radius": 0.004},
            "touch_normal": [0, 0, 1],
            "path": [[float(x), 0.005 * (1 if i % 2 else -1), -0.008]
                     for i, x in enumerate(xs)]}


def _flat_arc() -> dict:
    """A horizontal half circle of tori (y = -10 mm), no touch_normal. Spheres offset
    toward the user (+z, the old default) would sit on the path ahead of the tip."""
    a = np.linspace(0.0, np.pi, 13)
    return {"name": "flat_arc", "primitive": "torus", "count": 50,
            "size": {"major_radius": 0.009, "minor_radius": 0.002},
            "path": [[float(0.035 * np.cos(u)), -0.01, float(0.035 * np.sin(u) - 0.02)]
                     for u in a]}


def _write(tmp: Path, data: dict) -> Path:
    path = tmp / f"{data['name']}.json"
    path.write_text(json.dumps(data))
    return path


# --- companions ------------------------------------------------------------------------------


def test_a_zigzag_whose_tube_would_pinch_skips_only_case_4_with_the_reason() -> None:
    curve = curve_from_dict(_zigzag())
    (spheres, tube), skipped = curves_for(tuple(CASES), curve)
    assert spheres is curve and tube is None
    assert list(skipped) == ["4"] and "pinched" in skipped["4"]


def test_cases_that_do_not_use_the_tube_do_not_build_it() -> None:
    curve = load_curve(Path(__file__).parent.parent / "assets/curves/cubic_spheres.json")
    (spheres, tube), skipped = curves_for(("1", "2", "3"), curve)
    assert spheres is curve and tube is None and skipped == {}
    (spheres, tube), _ = curves_for(("4",), curve)
    assert spheres is curve and is_companion(tube)


def test_run_all_on_a_zigzag_runs_1_to_3_and_lists_4_as_skipped(tmp_path: Path, capsys) -> None:
    curve = _write(tmp_path, _zigzag())
    out = tmp_path / "r.json"
    rc = _call(["run", "--all", "--curve", str(curve), "--duration", SHORT, "--no-probe",
                "--quiet", "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    doc = json.loads(out.read_text())
    assert "4" not in doc["cases"] and {"1", "2", "3"} <= set(doc["cases"])
    assert "pinched" in doc["skipped"]["4"]
    assert err.splitlines() == [line for line in err.splitlines() if "case 4 skipped" in line]
    assert len(err.splitlines()) == 1


def test_run_case_4_on_a_zigzag_is_refused_with_the_reason(tmp_path: Path, capsys) -> None:
    curve = _write(tmp_path, _zigzag())
    assert _call(["run", "--case", "4", "--curve", str(curve), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--case 4" in err and "pinched" in err


def test_a_horizontal_tube_takes_its_plane_normal_and_runs_cases_4_and_2(
    tmp_path: Path, capsys
) -> None:
    data = _flat_arc()
    curve = curve_from_dict(data)
    np.testing.assert_allclose(curve.touch_normal, [0.0, 1.0, 0.0], atol=1e-12)
    # With the old default (+z) its sphere companion cannot be built.
    with pytest.raises(Exception, match="penetrates"):
        companion(curve_from_dict({**data, "touch_normal": [0, 0, 1]}))
    path = _write(tmp_path, data)
    for key in ("4", "2"):
        out = tmp_path / f"c{key}.json"
        rc = _call(["run", "--case", key, "--curve", str(path), "--duration", SHORT,
                    "--no-probe", "--quiet", "--json", str(out)])
        assert rc == 0, capsys.readouterr().err
        assert json.loads(out.read_text())["cases"][key]["status"] == "ok"


def test_the_path_normal_is_the_plane_normal_toward_the_user_or_up() -> None:
    rng = np.random.default_rng(3)
    for normal in ([0, 0, 1], [0, 0.5, 0.866025], [0, 1, 0], [0.6, 0, 0.8]):
        n = np.asarray(normal, float) / np.linalg.norm(normal)
        # Points in the plane through a random origin with normal n.
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        pts = rng.normal(size=(8, 2)) @ np.stack([a, b]) * 0.03 + rng.normal(size=3) * 0.01
        np.testing.assert_allclose(path_normal(pts), n, atol=1e-9)
        np.testing.assert_allclose(path_normal(pts[::-1]), n, atol=1e-9)  # either direction


def test_case_1_traces_the_given_curve_whichever_cases_run_beside_it(tmp_path: Path) -> None:
    from telehaptic_mj.experiments.cases import case_config

    tube = curve_from_dict(_flat_arc())
    alone, _ = curves_for(("1",), tube)
    beside, _ = curves_for(("1", "2"), tube)
    assert case_config("1", alone).path_curve is tube
    assert case_config("1", beside).path_curve is tube


# --- --json - ------------------------------------------------------------------------------


def test_json_dash_puts_only_the_json_on_stdout_and_the_table_on_stderr() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "telehaptic_mj", "run", "--case", "1", "--duration", SHORT,
         "--no-probe", "--quiet", "--json", "-"],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # the whole of stdout parses
    assert doc["cases"]["1"]["status"] == "ok"
    assert "RMS joint error" in proc.stderr and "wrote" not in proc.stderr


def test_analyze_json_dash_parses_and_leaves_no_file(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "telehaptic_mj", "analyze", "--no-sim", "--json", "-"],
        capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "equilibria" in json.loads(proc.stdout)
    assert list(tmp_path.iterdir()) == []


def test_only_json_can_go_to_stdout(capsys) -> None:
    assert _call(["run", "--case", "1", "--rrd", "-", "--quiet"]) == 2
    assert "--rrd" in capsys.readouterr().err


# --- one set of ranges -------------------------------------------------------------------------


def test_the_sweep_and_run_share_one_range_per_parameter() -> None:
    assert list(PARAMS) == list(ranges.RANGES)
    for name, p in PARAMS.items():
        assert p.range is ranges.RANGES[name]
        assert ranges.RANGES[name].reason  # every range says why
    assert ranges.SPEED.high == MAX_SPEED


@pytest.mark.parametrize(
    ("option", "name", "factor"),
    [("--contact-k", "contact_k", 1.0), ("--contact-b", "contact_b", 1.0),
     ("--lambda", "lam", 1.0), ("--delay", "delay", 1.0), ("--noise", "noise", 1e-3),
     ("--speed", "speed", 1.0)],
)
def test_run_and_sweep_accept_and_refuse_the_same_values(
    option: str, name: str, factor: float, capsys
) -> None:
    r = ranges.RANGES[name]
    for value in (r.low, r.high, 1.5 * r.high, r.low - 1.0, float("nan"), float("inf")):
        in_sweep = True
        try:
            parse_param(f"{name}={value!r}")
        except Exception:  # noqa: BLE001 - the OptionError is the answer
            in_sweep = False
        # --help-free check of run's option: argparse exits 2 on a refused value. A run
        # that would be accepted is not started: --rrd with a bad suffix stops it first.
        _call(["run", "--case", "1", option, repr(factor * value), "--rrd", "x.txt"])
        err = capsys.readouterr().err
        in_run = option not in err
        assert in_run == in_sweep, (option, value, err)


def test_run_refuses_the_contact_stiffness_the_sweep_refuses(capsys) -> None:
    assert _call(["run", "--case", "2", "--contact-k", "1e6"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "[0, 100] N/mm" in err


@pytest.mark.parametrize(
    "argv",
    [["analyze", "--tau", "nan", "0.01"], ["analyze", "--tau", "inf", "0"],
     ["report", "--out", "x", "--open-loop-duration", "nan"], ["bench", "--duration", "inf"],
     ["sweep", "--out", "x.csv", "--duration", "-1"], ["run", "--case", "1", "--noise", "nan"],
     ["run", "--case", "1", "--speed", "1e400"]],
)
def test_every_numeric_option_refuses_non_finite_values_naming_the_unit(argv, capsys) -> None:
    assert _call(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "must be in" in err and "Traceback" not in err


# --- no traceback --------------------------------------------------------------------------------


def _boom(args):
    raise ZeroDivisionError("a bug")


def test_an_unexpected_exception_is_one_line_exit_1_pointing_to_debug(
    monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    import telehaptic_mj.cli.analyze as analyze

    monkeypatch.setattr(analyze, "run", _boom)
    assert _call(["analyze", "--no-sim"]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert "telehaptic analyze" in err and "ZeroDivisionError" in err and "--debug" in err
    with pytest.raises(ZeroDivisionError):
        _call(["--debug", "analyze", "--no-sim"])


def test_the_exit_codes_are_in_the_top_help() -> None:
    from telehaptic_mj.cli import build_parser

    text = build_parser().format_help()
    for code in ("0 ", "1 ", "2 ", "3 ", "130"):
        assert f"\n  {code}" in text


def test_analyze_json_into_a_folder_that_cannot_be_made_fails_before_computing(
    tmp_path: Path, capsys
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _call(["analyze", "--json", str(blocker / "sub" / "x.json")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and "is a file, not a folder" in err


def test_a_curve_count_of_5001_digits_is_one_line(tmp_path: Path, capsys) -> None:
    path = tmp_path / "big.json"
    text = json.dumps(_zigzag()).replace('"count": 27', '"count": ' + "9" * 5001)
    path.write_text(text)
    assert _call(["run", "--case", "2", "--curve", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and str(path) in err and "digits" in err


def test_analyze_prints_no_line_over_100_columns(capsys) -> None:
    assert _call(["analyze", "--no-sim"]) == 0
    assert max(len(line) for line in capsys.readouterr().out.splitlines()) <= 100


# --- the smaller items ---------------------------------------------------------------------


def test_view_names_a_directory(tmp_path: Path, capsys) -> None:
    assert _call(["view", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_view_says_not_a_recording_before_looking_for_a_display(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    fake = tmp_path / "x.rrd"
    fake.write_text("not a recording")
    assert _call(["view", str(fake)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "not a recording" in err and "display" not in err


@pytest.mark.parametrize("option", ["--curve", "--json", "--rrd", "--trace"])
def test_an_empty_path_says_the_path_is_empty(option: str, capsys) -> None:
    assert _call(["run", "--case", "1", option, ""]) == 2
    err = capsys.readouterr().err
    assert "the path is empty" in err and "is a directory" not in err


def test_output_suffixes_ignore_case(tmp_path: Path, capsys) -> None:
    # .RRD passes the suffix check (the run itself is stopped by a refused option after it).
    assert _call(["run", "--case", "1", "--rrd", str(tmp_path / "x.RRD"),
                  "--trace", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert "--trace" in err and "--rrd" not in err


def test_repeated_seeds_say_how_they_are_combined(tmp_path: Path, capsys) -> None:
    out = tmp_path / "s.json"
    assert _call(["run", "--case", "1", "--duration", SHORT, "--seed", "0", "--seed", "1",
                  "--no-probe", "--quiet", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "mean over the seeds" in table.splitlines()[0]
    doc = json.loads(out.read_text())
    assert doc["settings"]["seeds"] == [0, 1] and "mean over the seeds" in doc["over_seeds"]
    assert _call(["run", "--case", "1", "--seed", "2", "--seed", "2"]) == 2
    assert "twice" in capsys.readouterr().err


@pytest.mark.parametrize("target", ["/proc/telehaptic_h10.json", "DIR"])
def test_analyze_json_on_an_unwritable_place_fails_before_computing(
    target: str, tmp_path: Path, capsys
) -> None:
    # /proc refuses new files even to root (a read-only place); a folder is not a file.
    target = str(tmp_path) if target == "DIR" else target
    assert _call(["analyze", "--json", target]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and "--json" in err
