"""``telehaptic zwidth``: the Z-width atlas of each PHANToM, a grid of virtual walls."""

from __future__ import annotations

import argparse
import math
import os
import re
import time
from typing import TextIO

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_distinct, check_output_path, human, write_json
from telehaptic_mj.cli.progress import Progress
from telehaptic_mj.sweeps import ranges

HELP = "map which virtual walls (K, B) each PHANToM renders passively, stably or not"
DESCRIPTION = """\
Renders a virtual wall as the device's servo renders it, for every point of a grid of
stiffness K and damping B, each point one row of one batch of simulations: the force
comes from the sensed (quantised, delayed) tip position and the estimated velocity, is held
for the sample period and goes to the motors as tau = J^T F with the gravity compensation
(no MuJoCo contact). A hand (0.554 kg welded to the stylus, 135 N/m and 6.45 N s/m to where
it means the tip to be: Sci. Rep. 5:18004, 2015) pushes the tip into the wall with a
constant force from rest on its surface. Each point is

  passive   the wall never put out more energy than it stored and the device's joint
            damping dissipated (5 % tolerance), summed as F . dx with the held force
  stable    not passive, but the motion decays (RMS speed of the last 0.5 s under 5 %
            of the first 0.5 s's) and the tip stays on the wall
  unstable  a sustained or growing oscillation, or the tip thrown off or through the wall

and the passive boundary is compared with Colgate & Schenkel's b > KT/2 + |B| (b the
device's damping at the tip, T the sample period), and with its delay-corrected form
b > K (T/2 + t_d) + |B| under realistic sensing (one sample of computation delay).

Outputs: a PNG (one panel per device), a CSV row per grid point, a JSON of the summaries;
a summary on stdout.

exit codes: 0 done (unstable walls are results, not failures), 2 bad option.
"""
EPILOG = """\
grids: MIN:MAX:N spaces N values evenly, MIN:MAX:N:log evenly in log (K only, MIN > 0);
N = 1 takes MIN alone.

examples:
  telehaptic zwidth --png atlas.png --csv atlas.csv
  telehaptic zwidth --device 15 --sensing ideal --k 100:3000:30 --b 0:0.4:9 --png ideal.png
  telehaptic zwidth --device desktop --rate 500 --delay 4 --json desktop.json
"""
_MAX_K = 1e6
"""[N/m] The stiffest wall taken: 20x the default grid's top (50,000 N/m); far stiffer
walls only overflow the first step's force (MuJoCo then reports a non-finite state)."""
_MAX_B = 1e3
"""[N s/m] The largest wall damping taken in size: ~800x the default grid's top."""
_MAX_THREADS = 256
"""Threads of the batch, at most (each is an OS thread)."""
_MAX_AXIS = 100_000
"""Points of one grid axis, at most: above the whole grid's limit
(:data:`telehaptic_mj.studies.zwidth.MAX_POINTS`), which the settings check."""
DEVICE_KEYS = {"15": ("phantom15",), "desktop": ("desktop",), "both": ("phantom15", "desktop")}


def _axis(kind: str, allow_negative: bool, allow_log: bool, bound: float, unit: str):
    """An argparse type: MIN:MAX:N[:log] -> (min, max, n, log), the values within
    ``bound`` [``unit``] in size."""

    def parse(text: str) -> tuple[float, float, int, bool]:
        parts = text.split(":")
        log = len(parts) == 4 and parts[3] == "log"
        if len(parts) not in (3, 4) or (len(parts) == 4 and not log):
            tail = ":log" if allow_log else ""
            raise argparse.ArgumentTypeError(f"{kind} must be MIN:MAX:N{'[' + tail + ']'}, "
                                             f"got {text!r}")
        if log and not allow_log:
            raise argparse.ArgumentTypeError(f"{kind} takes no log spacing, got {text!r}")
        try:
            lo, hi = float(parts[0]), float(parts[1])
            n = int(parts[2])
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{kind} MIN and MAX must be numbers and N an integer, got {text!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise argparse.ArgumentTypeError(f"{kind} bounds must be finite, got {text!r}")
        if n < 1:
            raise argparse.ArgumentTypeError(f"{kind} needs N >= 1 points, got {n}")
        if n > _MAX_AXIS:
            # Refused here, before the grid's values are allocated (a huge N would not fit
            # in memory long before the whole grid's MAX_POINTS check runs).
            raise argparse.ArgumentTypeError(f"{kind} takes at most {_MAX_AXIS} points, got {n}")
        if n > 1 and not hi > lo:
            raise argparse.ArgumentTypeError(f"{kind} needs MAX > MIN, got {text!r}")
        if not (abs(lo) <= bound and abs(hi) <= bound):
            raise argparse.ArgumentTypeError(
                f"{kind} values must be at most {bound:g} {unit} in size, got {text!r}")
        if not allow_negative and lo < 0:
            raise argparse.ArgumentTypeError(f"{kind} must be >= 0, got {text!r}")
        if log and lo <= 0:
            raise argparse.ArgumentTypeError(f"{kind} on a log grid needs MIN > 0, got {text!r}")
        return lo, hi, n, log

    return parse


_threads = options.integer("threads", 0, _MAX_THREADS)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("zwidth", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", choices=tuple(DEVICE_KEYS), default="both",
                   help="which PHANToM: 15 (the 1.5), desktop, or both (default)")
    # "--b -0.2:0.2:5" must read as a value: a grid starting with a negative number is
    # made to look like a negative number to argparse (as in `telehaptic curve --x`).
    p._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\d*\.?\d+(e-?\d+)?:")
    p.add_argument("--k", type=_axis("--k", False, True, _MAX_K, "N/m"),
                   default=(10.0, 50000.0, 40, True),
                   metavar="MIN:MAX:N[:log]",
                   help="wall stiffnesses [N/m] (default 10:50000:40:log)")
    p.add_argument("--b", type=_axis("--b", True, False, _MAX_B, "N s/m"),
                   default=(0.0, 1.2, 25, False),
                   metavar="MIN:MAX:N", help="wall dampings [N s/m], may be negative "
                   "(default 0:1.2:25)")
    p.add_argument("--rate", type=options.positive("rate"), default=1000.0, metavar="HZ",
                   help="servo rate [Hz] (default 1000; below 1000 it must divide 1000)")
    p.add_argument("--delay", type=options.in_range("delay", ranges.DELAY), default=0.0,
                   metavar="MS", help="extra measurement delay [ms], a whole number of "
                   "samples, on top of the one sample of computation (default 0)")
    p.add_argument("--duration", type=options.positive("duration"), default=2.0, metavar="S",
                   help="length of each wall's run [s], 2 to 60 (default 2)")
    p.add_argument("--sensing", choices=("realistic", "unquantised", "ideal"),
                   default="realistic",
                   help="realistic (the default: encoders, filtered velocity, one sample of "
                        "delay, DAC, friction), unquantised (the same without the encoders' "
                        "and the DAC's rounding) or ideal (exact angles, no delay, no "
                        "friction: Colgate & Schenkel's wall)")
    p.add_argument("--push", default=None, metavar="N",
                   type=options.real("push", 0.0, ranges.PUSH_FORCE.high, "N", low_open=True,
                                     why="a firm pinch grip through the stylus"),
                   help="the hand's constant push into the wall [N] (default 0.5)")
    p.add_argument("--push-direction", default="-z", choices=("+x", "-x", "+y", "-y", "+z", "-z"),
                   help="the push's direction in the world frame (y up, z toward the user); "
                        "default -z, into a wall in front of the tip")
    p.add_argument("--threads", type=_threads, default=0, metavar="N",
                   help="threads of the batch (default 0: every core)")
    p.add_argument("--png", type=options.path, default=None, metavar="FILE", help="the map")
    p.add_argument("--csv", type=options.path, default=None, metavar="FILE", help="a row per wall")
    p.add_argument("--json", type=options.path, default=None, metavar="FILE", help="the summaries")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    outputs = {"--png": args.png, "--csv": args.csv, "--json": args.json}
    for option, path in outputs.items():
        if path is not None:
            check_output_path(option, path)
    check_distinct(outputs, {})
    # The simulation stack is imported on use (telehaptic_mj.cli's docstring).
    from telehaptic_mj.studies.zwidth import PUSH_FORCE, ZWidthSettings, axis_values, run_zwidth

    k_lo, k_hi, k_n, k_log = args.k
    b_lo, b_hi, b_n, _ = args.b
    settings = [
        ZWidthSettings(
            device=key, stiffness=axis_values(k_lo, k_hi, k_n, k_log),
            damping=axis_values(b_lo, b_hi, b_n, False), rate=args.rate,
            delay=args.delay / 1000.0, duration=args.duration, sensing=args.sensing,
            push_direction=args.push_direction,
            push=PUSH_FORCE if args.push is None else args.push,
        )
        for key in DEVICE_KEYS[args.device]
    ]
    load_before = os.getloadavg()[0]
    bar = Progress(enabled=not args.quiet)
    results = []
    start = time.perf_counter()
    try:
        for s in settings:
            label = "1.5" if s.device == "phantom15" else "Desktop"
            results.append(run_zwidth(s, nthread=args.threads,
                                      progress=lambda d, t, lb=label: bar.update(lb, d, t)))
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    load_after = os.getloadavg()[0]
    _write(args, results, {"elapsed_s": elapsed, "load_1min": [load_before, load_after],
                           "cores": os.cpu_count()})
    _print_summary(results, elapsed, (load_before, load_after), human(args.json))
    return 0


def _write(args: argparse.Namespace, results: list, extra: dict) -> None:
    from telehaptic_mj.io import atomic_write_bytes
    from telehaptic_mj.outputs import atlas

    if args.csv is not None:
        atomic_write_bytes(args.csv, atlas.csv_text(results).encode("utf-8"))
    if args.json is not None:
        write_json("--json", args.json, atlas.atlas_json(results, extra))
    if args.png is not None:
        from telehaptic_mj.outputs.figures import png_bytes, styled

        with styled():
            atomic_write_bytes(args.png, png_bytes(atlas.atlas_figure(results)))


def _print_summary(results: list, elapsed: float, load: tuple[float, float], say: TextIO
                   ) -> None:
    from telehaptic_mj.studies.zwidth import summary

    n = sum(r.n for r in results)
    print(f"{n} walls in {elapsed:.1f} s ({n / elapsed:.0f} walls/s; load "
          f"{load[0]:.1f} -> {load[1]:.1f} on {os.cpu_count()} cores)", file=say)
    for r in results:
        m = summary(r)
        c = m["counts"]
        print(f"{m['device']}: {c['passive']} passive, {c['stable']} stable, "
              f"{c['unstable']} unstable; b = {m['tip_damping_n_s_per_m']:.3g} N s/m at the tip",
              file=say)
        meas = m["measured_k_n_per_m"]
        line = (f"  passive boundary at B = {m['b_row_n_s_per_m']:g}: "
                f"{_k(meas)}; Colgate 2b/T = {m['colgate_k_n_per_m']:.0f} N/m")
        if m["ratio_to_colgate"] is not None:
            line += f" (ratio {m['ratio_to_colgate']:.2f})"
        if m["delay_samples"]:
            line += (f"; with {m['delay_samples']} sample(s) of delay "
                     f"{m['colgate_delayed_k_n_per_m']:.0f} N/m")
            if m["ratio_to_colgate_delayed"] is not None:
                line += f" (ratio {m['ratio_to_colgate_delayed']:.2f})"
        print(line, file=say)
    say.flush()


def _k(x: float) -> str:
    if math.isnan(x):
        return "below the grid"
    if math.isinf(x):
        return "beyond the grid"
    return f"{x:.0f} N/m"
