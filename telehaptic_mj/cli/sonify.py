"""``telehaptic sonify``: a run's slave tip as sound, from a trace of ``run --trace``."""

from __future__ import annotations

import argparse
import sys

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_distinct, check_input_file, check_output_path
from telehaptic_mj.errors import OptionError

_HELP = "render a run's slave tip as sound (.wav): pitch from height, pan from x, clicks"
_DESCRIPTION = """\
Reads a trace written by `telehaptic run --trace FILE.npz` and writes a stereo .wav of
one case and seed, as long as the run:

  * pitch from the slave tip's height: 200 Hz at the bottom of the curve's y range,
    1000 Hz at its top, logarithmic between (equal heights, equal intervals);
  * stereo pan from the tip's x over the curve's x range (equal-power pan);
  * a click (a 3 ms, 5 kHz burst) each time the tip passes a sphere (or ring) of the
    curve while on it (within 3 mm of the line the tip rides on).

The trace records the curve each case ran (its file, SHA-256 and the curve itself), and
that is the curve used. --curve is a check: a file that is not the recorded curve is
refused. A trace written before the curve was recorded needs --curve (without it, the
thesis's cubic_spheres, or cubic_tori for a tube case, with a warning).

  telehaptic run --case 3 --trace out/case3.npz
  telehaptic sonify out/case3.npz --out out/case3.wav"""


MAX_RATE = 192_000
"""[Hz] The highest audio sample rate taken: the highest common one (a higher one only
makes the file, which is held in memory, larger)."""


_rate = options.integer("rate", 8000, MAX_RATE, "Hz")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sonify", help=_HELP, description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("trace", type=options.path, metavar="TRACE", help="a trace file of run --trace")
    p.add_argument("--out", type=options.path, metavar="FILE", required=True,
                   help="the .wav to write")
    p.add_argument("--case", metavar="K", help="which case of the trace (default: the first)")
    p.add_argument("--seed", type=options.seed, metavar="N",
                   help="which seed of the trace (default: the first)")
    p.add_argument("--curve", type=options.path, metavar="PATH",
                   help="the curve file the run used (checked against the trace's record)")
    p.add_argument("--rate", type=_rate, default=22050, metavar="HZ",
                   help=f"audio sample rate [Hz] (default 22050, 8000 to {MAX_RATE})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from telehaptic_mj.experiments.cases import DEFAULT_CURVES
    from telehaptic_mj.outputs import sonify
    from telehaptic_mj.outputs.tracefile import load_trace, recorded_curve, sha256_of
    from telehaptic_mj.world.curve_files import builtin_curve, curve_text, load_curve

    if args.out.suffix.lower() != ".wav":
        raise OptionError(f"--out {args.out}: the sound file's name must end in .wav")
    check_output_path("--out", args.out)
    check_distinct({"--out": args.out}, {"TRACE": args.trace, "--curve": args.curve})
    check_input_file("TRACE", args.trace)
    check_input_file("--curve", args.curve)
    tr = load_trace(args.trace)
    cases = [str(c) for c in tr["cases"]]
    case = cases[0] if args.case is None else args.case
    if case not in cases:
        raise OptionError(f"--case {case}: not in the trace (it holds {', '.join(cases)})")
    c = cases.index(case)
    seeds = [int(s) for s in tr["seeds"]] if "seeds" in tr else [0]
    seed = seeds[0] if args.seed is None else args.seed
    if seed not in seeds:
        raise OptionError(f"--seed {seed}: not in the trace (it holds {seeds})")
    a = seeds.index(seed)
    recorded = recorded_curve(tr, c, f"{args.trace} (the curve of case {case})")
    if recorded is not None:
        curve = recorded
        if args.curve is not None:
            given = load_curve(args.curve)
            if (sha256_of(args.curve) != str(tr["curve_sha256"][c])
                    and curve_text(given) != curve_text(recorded)):
                raise OptionError(
                    f"--curve {args.curve}: not the curve case {case} ran (the trace records "
                    f"{tr['curve_path'][c]}, SHA-256 {str(tr['curve_sha256'][c])[:12]}...); "
                    "leave --curve out to use the recorded one"
                )
    elif args.curve is not None:
        curve = load_curve(args.curve)
    else:
        surface = str(tr["surface"][c]) if "surface" in tr else "spheres"
        curve = builtin_curve(DEFAULT_CURVES[1] if surface == "tube" else DEFAULT_CURVES[0])
        print(f"warning: {args.trace} records no curve (an older trace); using {curve.name}: "
              "give --curve the run used if it was another", file=sys.stderr)
    done = int(tr["steps_done"][c]) if "steps_done" in tr else len(tr["time"])
    tips = tr["tip_slave"][c, :done, a]
    if done < 2 or not np.isfinite(tips).all():
        raise OptionError(f"{args.trace}: case {case} has no finite slave tip to render")
    h = float(tr["time"][1] - tr["time"][0])
    samples = sonify.sonify(tips, h, curve, rate=args.rate)
    sonify.write_wav(args.out, samples, rate=args.rate)
    clicks = len(sonify.crossings(curve, tips))
    print(f"wrote {args.out}: {len(samples) / args.rate:.2f} s, {args.rate} Hz stereo, "
          f"case {case}, seed {seed}, {clicks} clicks")
    return 0
