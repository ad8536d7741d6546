"""A seeded fuzz of the command line: over a thousand inputs, each judged on what a user sees.

Claim: for mutated curve files (types, shapes, ranges, encodings, sizes), option sets of
every subcommand and output paths of every kind (device, FIFO, folder, symlinks, an input
of the command, another output, an unwritable folder), every call of
:func:`telehaptic_mj.cli.main` exits 0, 2 or 3, says at most one line on stderr (exactly
one when it fails) and never a traceback, leaves no temporary file behind, leaves every
input byte for byte as it was, and replaces an existing output only by a complete one.

The inputs are generated from a fixed seed and are meant to fail validation before any
simulation; the few that are valid by chance (or on purpose) run 0.05 s of simulated
time. The count and the distribution of outcomes are printed (``pytest -s``) and recorded
as the test's properties.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import stat
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.devices.params import asset_path

SEED = 20261216
SHORT = "0.05"
"""[s] Simulated time of a run that is valid by chance: cheap, and enough to build the
scene and step the loop."""
N_CURVES = 420
N_OPTIONS = 480
N_PATHS = 240


@pytest.fixture(autouse=True)
def _no_display(monkeypatch: pytest.MonkeyPatch) -> None:
    # `view` of a real recording would open a window; the fuzz never gives it one, and
    # without a display it answers before trying.
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def _call(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _good(name: str) -> dict[str, Any]:
    return json.loads(asset_path(f"curves/{name}.json").read_text())


# --- the inputs -----------------------------------------------------------------------------

JUNK: list[Any] = [None, True, False, 0, -1, 1.5, 1e308, -1e308, "", "x", "39", [], [1],
                   [[1, 2]], {}, {"a": 1}, "NaN", 10**30, -0.0]


def _mutate_curve(rng: np.random.Generator, data: dict[str, Any]) -> dict[str, Any] | str:
    """One to three mutations of a good curve; a str is raw file text."""
    data = json.loads(json.dumps(data))
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(0, 14))
        fields = list(data) + ["touch_normal", "extra"]
        key = str(rng.choice(fields))
        if kind == 0:
            data.pop(key, None)
        elif kind == 1:
            data[key] = JUNK[int(rng.integers(len(JUNK)))]
        elif kind == 2:  # shapes of the path
            pts = data["path"] if isinstance(data.get("path"), list) else [[0, 0, 0]] * 5
            choice = int(rng.integers(0, 6))
            if choice == 0:
                data["path"] = [p[:2] for p in pts if isinstance(p, list)]
            elif choice == 1:
                data["path"] = [[*p, 0] for p in pts if isinstance(p, list)]
            elif choice == 2:
                data["path"] = pts[:3]
            elif choice == 3:
                data["path"] = pts + [pts[-1]]
            elif choice == 4:
                data["path"] = [[1e3 * c for c in p] for p in pts if isinstance(p, list)]
            else:
                data["path"] = [[float("nan"), 0, 0]] + pts[1:]
        elif kind == 3:  # ranges of the sizes
            v = float(rng.choice([0.0, -0.004, 1e-9, 5.0, 1e300, float("inf")]))
            if data.get("primitive") == "torus":
                data["size"] = {"major_radius": 0.009, "minor_radius": v}
            else:
                data["size"] = {"radius": v}
        elif kind == 4:
            data["count"] = [0, -1, 2001, 10**6, 39.0, "39", True, None][int(rng.integers(8))]
        elif kind == 5:
            data["primitive"] = str(rng.choice(["Sphere", "box", "torus ", "", "capsule"]))
        elif kind == 6:  # far out of the workspace
            off = float(rng.choice([0.3, -0.5, 2.0]))
            data["path"] = [[p[0] + off, p[1], p[2]] for p in data.get("path", [])
                            if isinstance(p, list) and len(p) == 3]
        elif kind == 7:
            data["touch_normal"] = [[0, 0, 0], [0, 0], [0, 0, "z"], [1e308, 1e308, 1e308]][
                int(rng.integers(4))]
        elif kind == 8:  # a tighter and tighter zig-zag: a pinched tube, reach failures
            amp = float(rng.choice([0.004, 0.02, 0.2]))
            data["path"] = [[x, amp * (-1) ** i, -0.008] for i, x in
                            enumerate(np.linspace(-0.05, 0.05, 11).tolist())]
        elif kind == 9:
            data["name"] = str(rng.choice(["", "   ", "\u00e9\u00e8", "a" * 5000]))
        elif kind == 10:  # raw text: encodings and broken JSON
            text = json.dumps(data)
            return str(rng.choice([
                text[: int(rng.integers(0, len(text)))],
                "\ufeff" + text,
                text.replace("{", "{ name: x", 1),
                "[" * 100_000 + "]" * 100_000,
                text.replace('"count": ', '"count": ' + "7" * 5001 + ", \"x\": ", 1),
                text.replace("{", '{"name": "dup", ', 1),
                "",
                "null",
                "\x00\x01\x02",
            ]))
        elif kind == 11:
            data["path"] = [[0.0, 0.0, 0.0]] * int(rng.choice([4, 20001]))
        elif kind == 12:
            data["description"] = 7
        else:
            data["extra"] = 1
    return data


def _curve_inputs(rng: np.random.Generator, tmp: Path) -> list[tuple[list[str], list[Path]]]:
    goods = [_good(n) for n in ("cubic_spheres", "cubic_tori", "arc_spheres")]
    out = []
    for i in range(N_CURVES):
        data = _mutate_curve(rng, goods[i % len(goods)])
        path = tmp / f"curve{i}.json"
        if isinstance(data, str):
            enc = str(rng.choice(["utf-8", "utf-16", "latin-1"]))
            path.write_bytes(data.encode(enc, errors="replace"))
        else:
            path.write_text(json.dumps(data))
        case = str(rng.choice(["1", "2", "4", "3"]))
        out.append((["run", "--case", case, "--curve", str(path), "--duration", SHORT,
                     "--no-probe", "--quiet"], [path]))
    return out


NUMBERS_BAD = ["nan", "inf", "-inf", "-1", "1e400", "x", "", "0x10", "1,5", "--"]
OPTIONS: dict[str, dict[str, tuple[list[str], list[str]]]] = {
    # command -> option -> (good values, bad values)
    "run": {
        "--case": (["1"], ["0", "5", "all", "", "3f"]),
        "--duration": ([SHORT], NUMBERS_BAD + ["0", "1801"]),
        "--speed": (["1", "0.5"], NUMBERS_BAD + ["0", "11"]),
        "--seed": (["0", "4"], ["-1", "1.5", "x", "", "1e3"]),
        "--contact-k": (["0.6", "100"], NUMBERS_BAD + ["100.1", "1e6"]),
        "--contact-b": (["0.4"], NUMBERS_BAD + ["101"]),
        "--lambda": (["0.98", "1"], NUMBERS_BAD + ["0", "1.01"]),
        "--sensing": (["realistic", "ideal"], ["exact", ""]),
        "--delay": (["0", "2"], NUMBERS_BAD + ["0.5", "101"]),
        "--noise": (["0", "0.001"], NUMBERS_BAD + ["0.02"]),
    },
    "analyze": {
        "--device": (["phantom15", "desktop"], ["phantom", ""]),
        "--tau": (["0.01 0.01"], ["nan 0.01", "inf 0", "1 0", "x 0", "0.01"]),
    },
    "report": {
        "--out": ([], []),
        "--duration": ([SHORT], NUMBERS_BAD + ["1801"]),
        "--speed": (["1"], NUMBERS_BAD),
        "--seed": (["0"], ["-1", "x"]),
        "--open-loop-duration": (["1"], NUMBERS_BAD + ["0", "301"]),
    },
    "bench": {
        "--case": (["3"], ["9", ""]),
        "--duration": ([SHORT], NUMBERS_BAD + ["1801"]),
        "--speed": (["1"], NUMBERS_BAD + ["11"]),
        "--profile": (["0"], ["-1", "x", "1.5"]),
    },
    "sweep": {
        "--case": (["3"], ["9", "3,3", ""]),
        "--param": (["lam=0.98"], ["lam=2", "contact_k=1e6", "x=1", "lam", "lam=0.9,0.9",
                                  "trainee_k=nan", "delay=0.5", "lam=1,x"]),
        "--seeds": (["0"], ["-1", "x", "0,0", ""]),
        "--duration": ([SHORT], NUMBERS_BAD),
        "--jobs": (["1"], ["0", "-1", "x"]),
    },
    "view": {},
}


def _option_inputs(rng: np.random.Generator, tmp: Path) -> list[tuple[list[str], list[Path]]]:
    not_rrd = tmp / "not_a_recording.rrd"
    not_rrd.write_text("x")
    out = []
    commands = list(OPTIONS)
    for i in range(N_OPTIONS):
        cmd = commands[i % len(commands)]
        argv = [cmd]
        table = OPTIONS[cmd]
        chosen = [o for o in table if table[o][0] and rng.random() < 0.6]
        bad = [o for o in table if table[o][1]]
        # Every call but a cheap one (analyze, or a 0.05 s run) gets a wrong value.
        wrong = set(rng.choice(bad, size=min(len(bad), int(rng.integers(1, 3))),
                               replace=False).tolist()) if bad else set()
        if cmd in ("run", "analyze") and rng.random() < 0.03:
            wrong = set()
        for opt in sorted(set(chosen) | wrong):
            values = table[opt][1] if opt in wrong else table[opt][0]
            argv += [opt, *str(rng.choice(values)).split(" ")] if opt == "--tau" else [
                f"{opt}={rng.choice(values)}"]
        if cmd == "run":
            argv += ["--quiet", "--no-probe"]
            if "--case" not in chosen and "--case" not in wrong:
                argv += ["--case", "1"]
            if "--duration" not in chosen and "--duration" not in wrong:
                argv += ["--duration", SHORT]
            if rng.random() < 0.1:
                argv += ["--all"]  # not allowed with --case
        elif cmd == "analyze":
            argv += ["--no-sim"]
        elif cmd == "report":
            argv += ["--out", str(tmp / "report"), "--quiet"]
        elif cmd == "sweep":
            argv += ["--out", str(tmp / "sweep.csv"), "--quiet"]
        elif cmd == "view":
            argv += [str(rng.choice([str(not_rrd), str(tmp), str(tmp / "missing.rrd"), ""]))]
        if rng.random() < 0.05:
            argv.insert(1, "--bogus")
        out.append((argv, [not_rrd]))
    return out


def _path_inputs(rng: np.random.Generator, tmp: Path) -> list[tuple[list[str], list[Path]]]:
    """Output paths of every kind, on commands stopped after their path checks by a
    missing curve (run) or taken to the end cheaply (analyze --no-sim)."""
    root = tmp / "paths"
    root.mkdir()
    curve = root / "curve.json"
    curve.write_text(asset_path("curves/cubic_spheres.json").read_text())
    fifo = root / "fifo"
    os.mkfifo(fifo)
    folder = root / "folder"
    folder.mkdir()
    regular = root / "existing.json"
    regular.write_text('{"old": true}\n')
    link = root / "link.json"
    link.symlink_to(regular)
    dangling = root / "dangling.json"
    dangling.symlink_to(root / "nowhere" / "x.json")
    to_dir = root / "to_dir"
    to_dir.symlink_to(folder)
    to_curve = root / "to_curve.json"
    to_curve.symlink_to(curve)
    readonly = root / "readonly"
    readonly.mkdir()
    readonly.chmod(0o555)
    a_file = root / "a_file"
    a_file.write_text("x")
    kinds: dict[str, str] = {
        "device": "/dev/null", "device_full": "/dev/full", "fifo": str(fifo),
        "folder": str(folder), "link": str(link), "dangling": str(dangling),
        "to_dir": str(to_dir), "to_curve": str(to_curve), "same_as_input": str(curve),
        "readonly": str(readonly / "x.json"), "proc": "/proc/telehaptic_fuzz.json",
        "under_a_file": str(a_file / "x.json"), "long": str(root / ("n" * 300 + ".json")),
        "new_folder": str(root / "new" / "deeper" / "x.json"), "existing": str(regular),
        "stdout": "-",
    }
    names = list(kinds)
    out = []
    for i in range(N_PATHS):
        kind = names[i % len(names)]
        target = kinds[kind]
        if i % 12 == 0 and kind not in ("same_as_input", "to_curve"):
            # To the end: analyze writes its JSON (the path either refused or written).
            argv = ["analyze", "--no-sim", "--json", target]
            out.append((argv, [curve]))  # analyze has no input: it may replace `existing`
            continue
        else:
            option = str(rng.choice(["--json", "--rrd", "--trace"]))
            suffix = {"--rrd": ".rrd", "--trace": ".npz"}.get(option)
            if suffix and rng.random() < 0.6 and kind not in ("device", "device_full", "fifo",
                                                              "folder", "to_dir", "stdout"):
                target = target.removesuffix(".json") + suffix
            argv = ["run", "--case", "2", "--quiet", option, target, "--curve",
                    str(root / "missing_curve.json")]
            if rng.random() < 0.3:  # the same file twice, or on the curve input
                argv[-1] = str(curve)
                argv += ["--json" if option != "--json" else "--trace",
                         target if rng.random() < 0.5 else str(curve)]
        out.append((argv, [curve, regular]))
    return out


# --- the judge --------------------------------------------------------------------------------


def _snapshot(paths: list[Path]) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in paths if p.is_file()}


def _temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob(".*.tmp")]


others: list[str] = []


def _category(rc: int, err: str) -> str:
    """A short label of an outcome, for the distribution."""
    if rc == 0:
        return "ok"
    line = err.strip()
    for word, label in (("error: argument", "bad option value"),
                        ("unrecognized arguments", "unknown option"),
                        ("not allowed with", "exclusive options"),
                        ("field '", "bad curve file"), ("--param", "bad sweep parameter"),
                        ("regular file", "output not a regular file"),
                        ("is a folder", "output is a folder"),
                        ("same file", "output on an input/output"),
                        ("cannot write", "output not writable"),
                        ("not a folder", "output under a file"),
                        ("suspect", "suspect run"), ("unstable", "unstable run"),
                        ("recording", "view: not a recording"), ("directory", "view: directory"),
                        ("no such file", "no such file"), ("must end in", "output suffix"),
                        ("unknown case", "bad option value"),
                        ("appears twice", "bad option value"),
                        ("whole milliseconds", "bad option value")):
        if word in line:
            return f"{rc} {label}"
    others.append(f"{rc} {line[:160]}")
    return f"{rc} other"


def test_a_thousand_inputs_exit_cleanly_and_leave_files_whole(
    tmp_path: Path, record_property: Callable[[str, Any], None]
) -> None:
    rng = np.random.default_rng(SEED)
    cases = (_curve_inputs(rng, tmp_path) + _option_inputs(rng, tmp_path)
             + _path_inputs(rng, tmp_path))
    assert len(cases) >= 1000
    outcomes: Counter[str] = Counter()
    problems = []
    devnull_mode = os.stat("/dev/null").st_mode
    for argv, inputs in cases:
        before = _snapshot(inputs)
        rc, out, err = _call(argv)
        outcomes[_category(rc, err)] += 1
        lines = err.splitlines()
        why = None
        if rc not in (0, 2, 3):
            why = f"exit {rc}"
        elif "Traceback" in err or "Traceback" in out:
            why = "traceback"
        elif rc != 0 and len(lines) != 1:
            why = f"{len(lines)} lines on stderr"
        elif _snapshot(inputs) != before:
            why = "an input changed"
        elif _temporaries(tmp_path):
            why = "a temporary file was left"
        elif os.stat("/dev/null").st_mode != devnull_mode:
            why = "/dev/null was replaced"
        if why is not None:
            problems.append(f"{why}: {argv} -> {rc}: {err[-300:]!r}")
    # The files an output may have replaced are whole: the old content or a complete JSON.
    existing = tmp_path / "paths" / "existing.json"
    assert existing.is_file() and not existing.is_symlink()
    json.loads(existing.read_text())
    assert (tmp_path / "paths" / "link.json").is_symlink()
    assert stat.S_ISFIFO((tmp_path / "paths" / "fifo").stat().st_mode)
    summary = ", ".join(f"{k}: {v}" for k, v in sorted(outcomes.items()))
    print(f"\nfuzz: {len(cases)} inputs; outcomes: {summary}")
    print("\n".join(sorted(set(others))[:80]))
    record_property("fuzz_inputs", len(cases))
    record_property("fuzz_outcomes", dict(outcomes))
    assert not problems, f"{len(problems)} of {len(cases)} inputs ({summary}):\n" + "\n".join(
        problems[:20])
    # The fuzz reaches every kind of outcome it is meant to: clean refusals and some runs.
    assert outcomes["ok"] > 0 and sum(v for k, v in outcomes.items() if k != "ok") > 900
