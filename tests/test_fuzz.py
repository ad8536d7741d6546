"""A seeded fuzz of the command line: over a thousand inputs, each judged on what a user sees.

Claim: for mutated curve files (types, shapes, ranges, encodings, sizes), option sets of
every subcommand and output paths of every kind (device, FIFO, folder, symlinks, an input
of the command, another output, an unwritable folder), every call of
:func:`telehaptic_mj.cli.main` exits 0, 2 or 3, says at most one line on stderr (exactly
one when it fails) and never a traceback, leaves no temporary file behind, leaves every
input byte for byte as it was, and replaces an existing output only by a complete one.

The later subcommands (zwidth, link master/slave/run/sweep, curve, sonify, study, view's
ports) get every option with bad numbers (nan, inf, negative, huge, not a number,
empty), bad grids and ranges, hostile formulas for ``curve --expr`` (attribute access,
dunder names, lambdas, comprehensions, 9**9**9, deep nesting, long and non-ASCII text),
bad HOST:PORT strings, bad input files (a FIFO, a device, a folder, a symlink loop, junk)
and the bad output paths above; each listed value is also tried once beside otherwise
good options. A refused call must not leave an output it was asked to write.

The inputs are generated from a fixed seed and are meant to fail validation before any
simulation; the few that are valid by chance (or on purpose) run 0.05 s of simulated
time (`curve` and `sonify` run to the end: they are cheap). Tripwires stand in for every
longer or outward-reaching step (a Z-width grid, a link side's scene or network loop, a
link process, a link sweep, a study beyond one user for 0.05 s, the viewer), so a wrong
value taken as good fails its case (exit 1) instead of starting it; an alarm stops a
case that blocks. Peers and binds are chosen to fail without a name server. The count
and the distribution of outcomes, overall and per subcommand, are printed (``pytest
-s``) and recorded as the test's properties.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import stat
import time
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


# --- the later subcommands: zwidth, link, curve, sonify, study, view --port ----------------

HUGE = "1e300"
"""Finite but absurd: passes float() and isfinite, so only a range check stops it."""
NUMBERS_NEW = NUMBERS_BAD + [HUGE, "-0.5"]
N_NEW = 540
"""Cases of the later subcommands (zwidth, link master/slave/run/sweep, curve, sonify,
study, view's ports), spread evenly over the nine."""

HOSTILE_EXPR = [
    # attribute access, dunder names, calls of what is not a listed function
    "x.__class__", "x.__class__.__mro__[1].__subclasses__()", "__import__('os').system('true')",
    "__builtins__", "getattr(x, 'T')", "x.T", "globals()", "exec('1')", "eval('x')",
    "open('/etc/passwd')", "sin.__call__(x)", "().__class__",
    # lambdas, comprehensions, other statements and non-numbers
    "(lambda: 1)()", "lambda x: x", "[x for x in (1,)]", "{x: 1 for x in (1,)}",
    "(y for y in ())", "{x}", "[x]", "(x, x)", "x if x else 1", "x < 1", "x and 1", "not x",
    "x[0]", "x()", "(x := 1)", "f'{x}'", "'x'", "b'x'", "None", "True", "...", "x; x",
    "import os", "x@x", "x << 2", "~x", "x & 1", "sin(x, x)", "sin(x=1)", "sin(*x)",
    # huge exponents and values, non-finite graphs
    "9**9**9", "x**9**9**9", "2**10**100", "x**1e308", "10**400", "x**-(9**9)",
    "1e400*x", "1e300*x", "1/0", "0/0+x", "log(-1)+x", "sqrt(-x-1)", "exp(1e5*x)",
    "99999999999999999999999*x", "x**x**x**x**x",
    # deep nesting and very long input
    "-" * 400 + "x", "(" * 200 + "x" + ")" * 200, "sin(" * 90 + "x" + ")" * 90,
    "+".join(["x"] * 240), "x" * 10_000, "0.01*x" + " " * 100_000, "1" * 5000,
    # non-ASCII, control characters, encodings
    "\u00e9*x", "x\u00b2", "\u0445", "x\x00", "\ufeffx", "\u200bx", "\udcff*x", "\uff58",
    "0.01*sin(x)  # a comment", "", " ", "\n", "\t0.01*x",
    # good ones: the fuzz also writes curves
    "0.02*sin(2*pi*x/0.12)", "0.01*x", "0.001*e**(10*x)", "0.01*cos(tau*x/0.12)",
]
NEW_OPTIONS: dict[str, dict[str, tuple[list[str], list[str]]]] = {
    "zwidth": {
        "--device": (["15"], ["16", "", "Desktop", "both,15"]),
        "--k": (["10:100:2"], ["5:1:3", "1:1:2", "0:1:0", "0:1:-1", "nan:1:2", "0:inf:2", "x",
                               "", "1:2", "1:2:3:lin", "0:1:3:log", "-1:1:2", "1:2:1e3",
                               "0:1:1000000000000", "1e300:1e308:2", "0:1e7:2", "1:2:3:log:x"]),
        "--b": (["0:0.1:2", "-0.1:0.1:2"], ["1:0:3", "nan:0:2", "0:1:2:log", "-1e308:1e308:2",
                                            "0:1:0", "x", "", "0:1e4:2", "-inf:0:2"]),
        "--rate": (["1000"], NUMBERS_NEW + ["0", "20001", "300", "1e308"]),
        "--delay": (["0"], NUMBERS_NEW + ["101", "0.5", "1e308"]),
        "--duration": (["2"], NUMBERS_NEW + ["0", "1", "61", "0.05"]),
        "--sensing": (["realistic", "ideal"], ["exact", ""]),
        "--push": (["0.5"], NUMBERS_NEW + ["0", "21", "1e308"]),
        "--push-direction": (["-z"], ["z", "+w", ""]),
        "--threads": (["1"], ["-1", "x", "1.5", "257", "99999999", ""]),
    },
    "link master": {},  # the shared link options below, and --peer
    "link slave": {},
    "link run": {},
    "link sweep": {
        "--duration": ([SHORT], NUMBERS_NEW + ["0", "1801"]),
        "--seed": (["0"], ["-1", "x", "", "1.5"]),
        "--compensation": (["none"], ["case", "", "RLS"]),
        "--delays": (["0"], ["", ",", "nan", "inf", "-1", "10001", "1,,x", "1e400", "0;1",
                             HUGE]),
        "--couplings": (["position"], ["", ",", "bogus", "position,,bogus", "POSITION"]),
        "--jitter": (["0"], NUMBERS_NEW + ["1.01"]),
        "--loss": (["0"], NUMBERS_NEW + ["1"]),
        "--burst": (["0"], NUMBERS_NEW + ["0.5", "1"]),
    },
    "curve": {
        "--x": (["-0.06:0.06"], ["5:1", "1:1", "nan:1", "0:inf", "x", "", "1:2:3",
                                 "-1e300:1e300", "0:1e400", "1e-300:2e-300"]),
        "--primitive": (["sphere", "torus"], ["Sphere", "cube", ""]),
        "--radius": (["4"], NUMBERS_NEW + ["0", "1e-300"]),
        "--ring": (["6.3"], NUMBERS_NEW + ["0", "1e-300"]),
        "--wall": (["2"], NUMBERS_NEW + ["0", "1e-300"]),
        "--spacing": (["4.1"], NUMBERS_NEW + ["0", "1e-300"]),
        "--name": (["graph", "\u00e9\u00e8"], ["", "a" * 5000, "\x00", "../x"]),
        "--ticks": (["0.01:0.01"], ["0:1", "-1:1", "nan:1", "1e-300:1", "x", "1:2:3", "",
                                    "1e300:1e300"]),
        "--scale": (["0.001"], NUMBERS_NEW + ["0", "1e-300"]),
    },
    "sonify": {
        "--case": (["1"], ["9", "", "1 ", "x"]),
        "--seed": (["0"], ["-1", "1.5", "x", "", "99"]),
        "--rate": (["8000", "22050"], NUMBERS_NEW + ["7999", "192001", "1e9",
                                                     "99999999999999999999"]),
    },
    "study": {
        "--users": (["1"], ["0", "-1", "x", "", "1.5", "1001", "1" + "0" * 30]),
        "--seed": (["0"], ["-1", "x", ""]),
        "--time-limit": (["0.01"], NUMBERS_NEW + ["0", "0.001", "1801"]),
        "--sweep": (["speed"], ["", "mass", "SPEED"]),
    },
    "view": {
        "--port": (["9090"], ["0", "65536", "-1", "x", "", "nan", "1.5", "1e3", HUGE]),
        "--grpc-port": (["9876"], ["0", "65536", "-1", "x", "", "nan", "1.5", "99999"]),
    },
}
LINK_COMMON: dict[str, tuple[list[str], list[str]]] = {
    "--case": (["3", "1"], ["0", "9", "", "3f"]),
    "--coupling": (["position", "tdpa"], ["pos", ""]),
    "--compensation": (["case"], ["RLS", ""]),
    "--duration": ([SHORT], NUMBERS_NEW + ["0", "1801"]),
    "--seed": (["0"], ["-1", "x", "", "1.5"]),
    "--delay": (["0", "100"], NUMBERS_NEW + ["10001", "1e308"]),
    "--jitter": (["0"], NUMBERS_NEW + ["1.01"]),
    "--loss": (["0"], NUMBERS_NEW + ["1"]),
    "--burst": (["0"], NUMBERS_NEW + ["0.5", "1"]),
    "--duplicate": (["0"], NUMBERS_NEW + ["2"]),
    "--wave-b": (["10"], NUMBERS_NEW + ["0"]),
    "--silence": (["100"], NUMBERS_NEW + ["0"]),
    "--ramp": (["100"], NUMBERS_NEW + ["0"]),
    "--clock": (["lockstep"], ["wall", ""]),
}
LINK_SIDE = {"--peer-timeout": (["1"], NUMBERS_NEW + ["0"])}
# Peers and binds that fail, if they fail, without asking a name server: a port out of
# range, a name too long for IDNA, an IPv6 literal for an IPv4 socket; the good ones are
# numeric or /etc/hosts's.
PEERS = (["127.0.0.1:9", "localhost:9"],
         ["", "h", ":1", "127.0.0.1:", "127.0.0.1:0", "127.0.0.1:65536", "127.0.0.1:x",
          "127.0.0.1:-1", "127.0.0.1:+9", "127.0.0.1: 9", "x" * 300 + ":9", "::1:9",
          "127.0.0.1:99999999999999999999"])
LISTENS = (["0"], ["0", "65536", "-1", "x", "", "1e3", "99999", "1.5"])  # good: a free port
BINDS = (["127.0.0.1"], ["::1", "x" * 300, "10.255.255.1"])


def _bad_outputs(tmp: Path) -> dict[str, str]:
    """Output paths that every command must refuse (name -> path)."""
    root = tmp / "new_outputs"
    root.mkdir()
    fifo = root / "fifo"
    os.mkfifo(fifo)
    folder = root / "folder"
    folder.mkdir()
    to_dir = root / "to_dir"
    to_dir.symlink_to(folder)
    a_file = root / "a_file"
    a_file.write_text("x")
    kinds = {"device": "/dev/null", "device_full": "/dev/full", "fifo": str(fifo),
             "folder": str(folder), "to_dir": str(to_dir),
             "under_a_file": str(a_file / "x.json"), "proc": "/proc/telehaptic_fuzz.json",
             "empty": ""}
    if os.geteuid() != 0:  # root writes in a read-only folder
        readonly = root / "readonly"
        readonly.mkdir()
        readonly.chmod(0o555)
        kinds["readonly"] = str(readonly / "x.json")
    return kinds


def _bad_inputs(tmp: Path, good_curve: Path) -> dict[str, str]:
    """Input paths of every kind a command must refuse in one line (name -> path)."""
    root = tmp / "new_inputs"
    root.mkdir()
    fifo = root / "fifo"
    os.mkfifo(fifo)
    junk = root / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    text = root / "points.txt"
    text.write_text("x,y\n0,0\n1,1\n")
    binary = root / "binary"
    binary.write_bytes(bytes(range(256)) * 4)
    loop = root / "loop"
    loop.symlink_to(loop)
    return {"fifo": str(fifo), "folder": str(root), "missing": str(root / "missing"),
            "device": "/dev/null", "zero": "/dev/zero", "junk": str(junk), "text": str(text),
            "binary": str(binary), "loop": str(loop), "empty": "",
            "curve_as_other": str(good_curve)}


def _csv_files(tmp: Path) -> list[Path]:
    """Data files for `curve --csv`: good, and bad in content, encoding or size."""
    root = tmp / "csv"
    root.mkdir()
    contents: dict[str, bytes] = {
        "good.csv": b"x,y\n0,0\n1,1\n2,0\n3,1\n4,0\n5,1\n",
        "huge.csv": b"0,0\n1,1e308\n2,-1e308\n3,0\n",
        "nan.csv": b"0,0\n1,nan\n2,0\n3,1\n",
        "backwards.csv": b"3,0\n2,1\n1,0\n0,1\n",
        "flat.csv": b"0,0\n1,0\n2,0\n3,0\n",
        "one_column.csv": b"0\n1\n2\n3\n",
        "header_only.csv": b"x,y\n",
        "latin1.csv": "x,\u00e9\n0,0\n1,1\n2,0\n3,1\n".encode("latin-1"),
        "utf16.csv": "x,y\n0,0\n1,1\n2,0\n3,1\n".encode("utf-16"),
        "bom.csv": "\ufeffx,y\n0,0\n1,1\n2,0\n3,1\n".encode(),
        "many.csv": ("\n".join(f"{i},{(-1) ** i}" for i in range(100_000))).encode(),
        "tiny_steps.csv": b"0,0\n1e-300,1\n2e-300,0\n3e-300,1\n",
        "words.csv": b"a,b\nc,d\ne,f\n",
        "empty.csv": b"",
    }
    out = []
    for name, data in contents.items():
        (root / name).write_bytes(data)
        out.append(root / name)
    return out


def _pick(rng: np.random.Generator, values: list[str]) -> str:
    return str(values[int(rng.integers(len(values)))])


def _new_inputs(rng: np.random.Generator, tmp: Path, trace: Path, rrd: Path, busy_port: int
                ) -> list[tuple[list[str], list[Path], list[Path]]]:
    """(argv, inputs, outputs) of the later subcommands. Every call gets at least one
    wrong value, but for `curve` and `sonify` (cheap: they run to the end) and a few
    `study` calls of one user for 0.01 s; the test's tripwires fail any other call that
    would start a simulation, a process or a network wait."""
    curve = tmp / "new_curve.json"
    curve.write_text(asset_path("curves/cubic_spheres.json").read_text())
    not_rrd = tmp / "new_not_a_recording.rrd"
    not_rrd.write_text("x")
    bad_out = _bad_outputs(tmp)
    bad_in = _bad_inputs(tmp, curve)
    csvs = _csv_files(tmp)
    good_out = tmp / "new_out"
    good_out.mkdir()
    commands = list(NEW_OPTIONS)
    cases = []
    for i in range(N_NEW):
        cmd = commands[i % len(commands)]
        table = dict(NEW_OPTIONS[cmd])
        if cmd in ("link master", "link slave", "link run"):
            table.update(LINK_COMMON)
        if cmd in ("link master", "link slave"):
            table.update(LINK_SIDE)
        if cmd == "link master":
            table["--peer"] = PEERS
        if cmd == "link slave":
            table["--listen"] = LISTENS
            table["--bind"] = BINDS
        if cmd == "link run":
            table["--port"] = (["9"], ["0", "65536", "-1", "x", "99999"])
        argv = cmd.split(" ")
        inputs: list[Path] = [curve, trace]
        outputs: list[Path] = []
        # Outputs: a good new name, or a bad path of some kind, or an input's path.
        def out(option: str, suffix: str, p_bad: float = 0.25, argv: list[str] = argv,
                outputs: list[Path] = outputs, i: int = i) -> None:
            r = rng.random()
            if r < p_bad:
                argv.extend([option, _pick(rng, list(bad_out.values()))])
            elif r < p_bad + 0.05:
                argv.extend([option, str(curve)])  # an input of the command, or not
            else:
                name = good_out / f"{i}{option.strip('-')}{suffix}"
                if rng.random() < 0.1:
                    name = name.with_suffix(suffix.upper() if rng.random() < 0.5 else ".txt")
                argv.extend([option, str(name)])
                outputs.append(name)
        must_fail = cmd not in ("curve", "sonify", "study")
        chosen = [o for o in table if table[o][0] and rng.random() < 0.5]
        bad = [o for o in table if table[o][1]]
        wrong = set(rng.choice(bad, size=min(len(bad), int(rng.integers(1, 3))),
                               replace=False).tolist()) if bad else set()
        if not must_fail and rng.random() < (0.03 if cmd == "study" else 0.6):
            wrong = set()
        required = {"link master": "--peer", "link slave": "--listen"}.get(cmd)
        for opt in sorted(set(chosen) | wrong | ({required} if required else set())):
            values = table[opt][1] if opt in wrong else table[opt][0]
            value = _pick(rng, values)
            if opt == "--listen" and opt not in wrong:
                value = str(_free_port())
            if rng.random() < 0.5:
                argv.append(f"{opt}={value}")
            else:
                argv.extend([opt, value])
        if cmd == "zwidth":
            for option, suffix in (("--png", ".png"), ("--csv", ".csv"), ("--json", ".json")):
                if rng.random() < 0.4:
                    out(option, suffix)
            argv.append("--quiet")
        elif cmd in ("link master", "link slave"):
            for option, suffix in (("--json", ".json"), ("--trace", ".npz")):
                if rng.random() < 0.4:
                    out(option, suffix)
            if rng.random() < 0.1:
                argv.append("--no-jitter-buffer")
        elif cmd == "link run":
            if rng.random() < 0.4:
                out("--json", ".json")
        elif cmd == "link sweep":
            if rng.random() < 0.4:
                out("--json", ".json")
            if rng.random() < 0.3:
                argv.extend(["--out", _pick(rng, [bad_out["device"], bad_out["fifo"],
                                                  bad_out["under_a_file"],
                                                  str(good_out / f"{i}fig")])])
            argv.append("--quiet")
        elif cmd == "curve":
            r = rng.random()
            if r < 0.6:
                argv += [f"--expr={_pick(rng, HOSTILE_EXPR)}"]  # with --scale: refused
            elif r < 0.9:
                src = _pick(rng, [str(p) for p in csvs])
                argv += ["--csv", src]
                inputs.append(Path(src))
            else:
                argv += ["--csv", _pick(rng, list(bad_in.values()))]
            if rng.random() < 0.3:
                argv.append("--axes")
            if rng.random() < 0.1:
                argv.append("--fit")
            out("--out", ".json", p_bad=0.15)
        elif cmd == "sonify":
            argv.append(_pick(rng, [str(trace)] * 3 + list(bad_in.values())))
            if rng.random() < 0.3:
                argv += ["--curve", _pick(rng, [str(curve)] * 2 + list(bad_in.values()))]
            out("--out", ".wav", p_bad=0.15)
        elif cmd == "study":
            if rng.random() < 0.4:
                argv += ["--curve", _pick(rng, [str(curve)] + list(bad_in.values()))]
            if "--time-limit" not in chosen and "--time-limit" not in wrong:
                argv += ["--time-limit", "0.01"]
            if "--users" not in chosen and "--users" not in wrong:
                argv += ["--users", "1"]
            if rng.random() < 0.3:
                out("--json", ".json")
            if rng.random() < 0.3:
                out("--figure", ".png")
        elif cmd == "view":
            argv.insert(1, _pick(rng, [str(not_rrd)] + list(bad_in.values())))
            if rng.random() < 0.5:
                argv.append("--web")
        if rng.random() < 0.04:
            argv.insert(len(cmd.split(" ")), "--bogus")
        cases.append((argv, inputs, outputs))
    return cases + _every_listed_value(tmp, trace, curve, bad_out, bad_in, csvs, good_out) + [
        # view's ports, on a real recording (the checks come after the file's).
        (["view", str(rrd), "--web", "--port", "9090", "--grpc-port", "9090"], [rrd], []),
        (["view", str(rrd), "--web", "--port", str(busy_port)], [rrd], []),
        (["view", str(rrd), "--web", "--port", str(_free_port()), "--grpc-port",
          str(busy_port)], [rrd], []),
        (["view", str(rrd)], [rrd], []),  # no display
        (["view", str(rrd), "--web", "--port=0"], [rrd], []),
        (["view", str(rrd), "--web", "--grpc-port=65536"], [rrd], []),
    ]


def _every_listed_value(tmp: Path, trace: Path, curve: Path, bad_out: dict[str, str],
                        bad_in: dict[str, str], csvs: list[Path], good_out: Path
                        ) -> list[tuple[list[str], list[Path], list[Path]]]:
    """Each hostile formula, data file, bad input, bad output, peer and bind once, beside
    otherwise good options: the random cases above reach any one of them only by chance."""
    cases: list[tuple[list[str], list[Path], list[Path]]] = []
    inputs = [curve, trace, *csvs]
    for k, expr in enumerate(HOSTILE_EXPR):
        target = good_out / f"expr{k}.json"
        cases.append((["curve", f"--expr={expr}", "--out", str(target)], inputs, [target]))
    for k, data in enumerate(csvs):
        target = good_out / f"csv{k}.json"
        cases.append((["curve", "--csv", str(data), "--axes", "--out", str(target)], inputs,
                      [target]))
    for name, bad in bad_in.items():
        wav = good_out / f"in_{name}.wav"
        cases += [
            (["curve", "--csv", bad, "--out", str(good_out / f"in_{name}.json")], inputs,
             [good_out / f"in_{name}.json"]),
            (["sonify", bad, "--out", str(wav)], inputs, [wav]),
            (["sonify", str(trace), "--curve", bad, "--out", str(wav)], inputs, [wav]),
            (["view", bad, "--web"], inputs, []),
        ]
        if name != "curve_as_other":  # a good curve: the study would run
            cases.append((["study", "--curve", bad, "--users", "2"], inputs, []))
    writers = [
        (["zwidth", "--quiet"], ["--png", "--csv", "--json"]),
        (["link", "master", "--peer", "127.0.0.1:9", "--duration", SHORT], ["--json", "--trace"]),
        (["link", "slave", "--listen", "9", "--duration", SHORT], ["--json", "--trace"]),
        (["link", "run", "--duration", SHORT], ["--json"]),
        (["link", "sweep", "--duration", SHORT, "--quiet"], ["--json", "--out"]),
        (["curve", "--expr", "0.01*x"], ["--out"]),
        (["sonify", str(trace)], ["--out"]),
        (["study", "--users", "2"], ["--json", "--figure"]),
    ]
    for head, options in writers:
        for option in options:
            for kind, bad in bad_out.items():
                if option == "--out" and head[:2] == ["link", "sweep"] and kind in (
                        "folder", "to_dir"):
                    continue  # a folder is what link sweep --out takes
                cases.append(([*head, option, bad], inputs, []))
        if len(options) > 1:  # two outputs on one file
            same = str(good_out / "same.json")
            cases.append(([*head, options[0], same, options[1], same], inputs, []))
    # An output on the command's input.
    cases += [(["study", "--users", "2", "--curve", str(curve), "--json", str(curve)], inputs,
               []),
              (["sonify", str(trace), "--curve", str(curve), "--out", str(trace)], inputs, [])]
    for peer in PEERS[1]:
        cases.append((["link", "master", "--peer", peer, "--duration", SHORT], inputs, []))
    for bind in BINDS[1]:
        cases.append((["link", "slave", "--listen", str(_free_port()), "--bind", bind,
                       "--duration", SHORT], inputs, []))
    for listen in LISTENS[1]:
        cases.append((["link", "slave", f"--listen={listen}", "--duration", SHORT], inputs,
                      []))
    return cases


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Tripwire(Exception):
    """A call the fuzz never lets happen: a simulation, a process or a network wait."""


def _tripwires(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every long or outward-reaching step of the later subcommands fail at once: a
    case that gets there took a wrong value as good (the judge sees exit 1)."""
    import telehaptic_mj.cli.link as link_cli
    import telehaptic_mj.cli.view as view_cli
    import telehaptic_mj.engine.actors as actors
    import telehaptic_mj.net.sweep as net_sweep
    import telehaptic_mj.net.udp as udp
    import telehaptic_mj.studies.study as study
    import telehaptic_mj.studies.zwidth as zwidth

    def trip(what: str) -> Callable[..., Any]:
        def fail(*args: Any, **kwargs: Any) -> Any:
            raise _Tripwire(f"tripwire: {what} started")
        return fail

    monkeypatch.setattr(zwidth, "run_zwidth", trip("a Z-width simulation"))
    monkeypatch.setattr(actors, "build_actors", trip("a link side's scene"))
    monkeypatch.setattr(udp, "run_side", trip("a link side's network loop"))
    monkeypatch.setattr(net_sweep, "delay_sweep", trip("a link sweep"))
    monkeypatch.setattr(link_cli, "subprocess", type("NoProcesses", (), {
        "Popen": staticmethod(trip("a link process"))}))
    monkeypatch.setattr(view_cli, "open_viewer", trip("the viewer"))
    real_study = study.run_study

    def short_study(spheres: Any, tube: Any, n_users: int = 8, seed: int = 0,
                    populations: Any = None, time_limit: float = 90.0, **kw: Any) -> Any:
        if n_users > 1 or time_limit > float(SHORT):
            raise _Tripwire(f"tripwire: a study of {n_users} users for {time_limit} s")
        return real_study(spheres, tube, n_users, seed, populations, time_limit, **kw)

    monkeypatch.setattr(study, "run_study", short_study)


def _command(argv: list[str]) -> str:
    if not argv:
        return "?"
    return f"link {argv[1]}" if argv[0] == "link" and len(argv) > 1 else argv[0]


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
                        ("whole milliseconds", "bad option value"),
                        ("expression ", "curve: refused formula"),
                        ("--csv", "curve: bad data file"), ("the graph reaches", "curve: too far"),
                        ("not a readable trace", "sonify: not a trace"),
                        ("not in the trace", "sonify: not in the trace"),
                        ("not a telehaptic trace", "sonify: not a trace"),
                        ("no finite slave tip", "sonify: not in the trace"),
                        ("peer ", "link: bad peer"), ("--peer", "link: bad peer"),
                        ("cannot bind", "link: cannot bind"), ("--delays", "bad option value"),
                        ("--couplings", "bad option value"), ("channel ", "bad option value"),
                        ("--burst", "bad option value"), ("the grid needs", "bad option value"),
                        ("must be in", "bad option value"), ("must divide", "bad option value"),
                        ("ideal sensing has no delay", "bad option value"),
                        ("is a file, not a folder", "output under a file"),
                        ("cannot write", "output not writable"),
                        ("cannot be written", "output not writable"),
                        ("cannot be read", "input not readable"),
                        ("field '", "bad curve file"), ("is a folder", "input is a folder"),
                        ("needs --axes", "bad option value"),
                        ("--fit and --scale", "bad option value"),
                        ("needs at least", "curve: bad data file"),
                        ("line ", "curve: bad data file"), ("not UTF-8", "bad input encoding"),
                        ("must differ", "view: bad ports"), ("the port", "view: port in use"),
                        ("no display", "view: no display"), ("tripwire", "TRIPWIRE")):
        if word in line:
            return f"{rc} {label}"
    others.append(f"{rc} {line[:160]}")
    return f"{rc} other"


def _alarm(signum: int, frame: Any) -> None:
    raise _Tripwire(f"tripwire: a case ran past {CASE_LIMIT} s (a wait or a hang)")


CASE_LIMIT = 20
"""[s] Wall time after which a case is stopped and failed: a blocking read of a FIFO, a
network wait or a simulation the fuzz never means to start (a case takes ~0.01-0.3 s; a
valid one-user study or the first import of the simulation stack a few seconds)."""


def test_a_thousand_inputs_exit_cleanly_and_leave_files_whole(
    tmp_path: Path, record_property: Callable[[str, Any], None],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The one trace `sonify` reads and the one recording `view` checks: a 0.05 s run of
    # case 1; and a TCP port in use, for view --port and --grpc-port.
    trace, rrd = tmp_path / "trace.npz", tmp_path / "run.rrd"
    rc, _, err = _call(["run", "--case", "1", "--duration", SHORT, "--no-probe", "--quiet",
                        "--trace", str(trace), "--rrd", str(rrd)])
    assert rc == 0 and trace.is_file() and rrd.is_file(), err
    _tripwires(monkeypatch)
    busy = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        _fuzz(tmp_path, trace, rrd, busy.getsockname()[1], record_property)
    finally:
        busy.close()


def _fuzz(tmp_path: Path, trace: Path, rrd: Path, busy_port: int,
          record_property: Callable[[str, Any], None]) -> None:
    rng = np.random.default_rng(SEED)
    cases = [(argv, inputs, []) for argv, inputs in
             _curve_inputs(rng, tmp_path) + _option_inputs(rng, tmp_path)
             + _path_inputs(rng, tmp_path)]
    cases += _new_inputs(rng, tmp_path, trace, rrd, busy_port)
    assert len(cases) >= 1000
    outcomes: Counter[str] = Counter()
    by_command: dict[str, Counter[str]] = {}
    seconds: Counter[str] = Counter()
    problems = []
    devnull_mode = os.stat("/dev/null").st_mode
    previous = signal.signal(signal.SIGALRM, _alarm)
    try:
        for argv, inputs, outputs in cases:
            before = _snapshot(inputs)
            existed = {p for p in outputs if os.path.lexists(p)}
            signal.alarm(CASE_LIMIT)
            start = time.perf_counter()
            try:
                rc, out, err = _call(argv)
            finally:
                signal.alarm(0)
            seconds[_command(argv)] += time.perf_counter() - start
            why = _judge(rc, out, err, inputs, before, outputs, existed, tmp_path,
                         devnull_mode)
            label = _category(rc, err)
            outcomes[label] += 1
            by_command.setdefault(_command(argv), Counter())[label] += 1
            if why is not None:
                problems.append(f"{why}: {argv!r:.400} -> {rc}: {err[-300:]!r}")
    finally:
        signal.signal(signal.SIGALRM, previous)
    _report(cases, outcomes, by_command, seconds, problems, tmp_path, record_property)


def _judge(rc: int, out: str, err: str, inputs: list[Path], before: dict[Path, bytes],
           outputs: list[Path], existed: set[Path], tmp_path: Path, devnull_mode: int
           ) -> str | None:
    """Why a case's outcome is wrong, or None."""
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
    elif rc == 2 and any(os.path.lexists(p) for p in outputs if p not in existed):
        why = "a refused call wrote an output"
    elif rc == 0 and any(p.suffix == ".json" and os.path.lexists(p)
                         and not _is_json(p) for p in outputs):
        why = "a half-written JSON"
    return why


def _is_json(path: Path) -> bool:
    try:
        json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return True


def _report(cases: list, outcomes: Counter[str], by_command: dict[str, Counter[str]],
            seconds: Counter[str], problems: list[str], tmp_path: Path,
            record_property: Callable[[str, Any], None]) -> None:
    # The files an output may have replaced are whole: the old content or a complete JSON.
    existing = tmp_path / "paths" / "existing.json"
    assert existing.is_file() and not existing.is_symlink()
    json.loads(existing.read_text())
    assert (tmp_path / "paths" / "link.json").is_symlink()
    assert stat.S_ISFIFO((tmp_path / "paths" / "fifo").stat().st_mode)
    summary = ", ".join(f"{k}: {v}" for k, v in sorted(outcomes.items()))
    print(f"\nfuzz: {len(cases)} inputs in {sum(seconds.values()):.1f} s of calls; "
          f"outcomes: {summary}")
    for command, counts in sorted(by_command.items()):
        print(f"  {command} ({sum(counts.values())} in {seconds[command]:.1f} s): "
              + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())))
    print("\n".join(sorted(set(others))[:80]))
    record_property("fuzz_inputs", len(cases))
    record_property("fuzz_outcomes", dict(outcomes))
    record_property("fuzz_outcomes_by_command", {k: dict(v) for k, v in by_command.items()})
    assert not problems, f"{len(problems)} of {len(cases)} inputs ({summary}):\n" + "\n".join(
        problems[:20])
    # The fuzz reaches every kind of outcome it is meant to: clean refusals and some runs,
    # and every subcommand.
    assert outcomes["ok"] > 0 and sum(v for k, v in outcomes.items() if k != "ok") > 900
    assert {*OPTIONS, *NEW_OPTIONS} <= set(by_command), sorted(by_command)
    assert all(sum(by_command[c].values()) >= N_NEW // len(NEW_OPTIONS) for c in NEW_OPTIONS)
