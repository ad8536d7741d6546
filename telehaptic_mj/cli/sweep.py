"""``telehaptic sweep``: a grid of case runs in parallel processes, one CSV table."""

from __future__ import annotations

import argparse
import os
import sys

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_distinct, check_output_path
from telehaptic_mj.cli.progress import Progress
from telehaptic_mj.errors import OptionError
from telehaptic_mj.sim.grid import PARAMS, parse_param, write_csv

HELP = "run a grid of cases x parameters x seeds in parallel and write one CSV of metrics"
EPILOG = """\
parameters (--param NAME=V1,V2,...; units as shown):
{params}

--duration is how long every run lasts; --speed (or the parameter speed) is how fast the
trainer moves, x the thesis's: one pass over the curve in 11 s between 0.5 s rests, so a
12 s run at speed 1 is one pass; a longer run goes back and forth, a shorter one stops
part-way along the curve.

Each point is one run (one case, one seed, one value of every parameter); the table has a
row per point: the point, status (ok / failed / suspect), error (why it failed or is
suspect), wall time, and the metrics of 'telehaptic run'. A failed point is kept as a
failed row and the sweep goes on. "suspect": the run stayed finite but is physically
implausible (the tip leaves the workspace, the tip error exceeds the span of the curve's
path, or it sits in a limit cycle; telehaptic_mj.sim.plausibility).

exit codes: 0 every point ok, 1 internal error, 2 bad input (one line says what), 3 some
point failed or is suspect (the table is still written), 130 interrupted.

examples:
  telehaptic sweep --case 3 --param contact_k=0.3,0.6,1.2 --param lam=0.95,0.98 \\
      --seeds 0,1,2 --jobs 2 --out sweep.csv --duration 4
  telehaptic sweep --case 2,3,4 --param kp_scale=0.5,1,2 --out gains.csv
  telehaptic sweep --case 2,3 --param speed=0.5,1,2 --duration 60 --out speed.csv
"""


def _seeds(text: str) -> tuple[int, ...]:
    out = []
    for item in text.split(","):
        try:
            value = int(item.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"seeds are comma-separated integers >= 0, got {item.strip()!r}"
            ) from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"a seed must be >= 0, got {value}")
        out.append(value)
    return tuple(out)


def _cases(text: str) -> tuple[str, ...]:
    return tuple(item.strip() for item in text.split(","))


def default_jobs() -> int:
    """The CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return os.cpu_count() or 1


def register(sub: argparse._SubParsersAction) -> None:
    params = "\n".join(f"  {p.name:<13} {p.help}, in {p.range_text()}" for p in PARAMS.values())
    p = sub.add_parser(
        "sweep",
        help=HELP,
        description=HELP[0].upper() + HELP[1:] + ".",
        epilog=EPILOG.format(params=params),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--case",
        type=_cases,
        default=("3",),
        metavar="K[,K...]",
        help="the cases, comma-separated keys as for telehaptic run --case (default 3)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=V1,V2,...",
        help="a parameter and its values; repeat for more parameters (the grid is their product)",
    )
    p.add_argument(
        "--seeds", type=_seeds, default=(0,), metavar="N[,N...]", help="trainee seeds (default 0)"
    )
    p.add_argument(
        "--duration",
        type=options.duration,
        default=12.0,
        metavar="S",
        help=options.DURATION_HELP.replace("the run", "every point"),
    )
    p.add_argument(
        "--speed",
        type=options.speed,
        default=None,
        metavar="X",
        help=options.SPEED_HELP + "; or sweep it with --param speed=...",
    )
    p.add_argument(
        "--curve", type=options.path, metavar="PATH",
        help="a curve file (default: the thesis's cubic)",
    )
    p.add_argument(
        "--jobs",
        type=options.integer("", 1),
        default=None,
        metavar="N",
        help="worker processes (default: the CPUs available)",
    )
    p.add_argument("--out", type=options.path, required=True, metavar="PATH", help="the CSV table")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    # The simulation stack is imported on use (telehaptic_mj.cli's docstring).
    from telehaptic_mj.sim.sweep import make_spec, run_sweep

    if args.out.suffix.lower() != ".csv":
        raise OptionError(f"--out {args.out}: the table is CSV; its name must end in .csv")
    check_output_path("--out", args.out)
    check_distinct({"--out": args.out}, {"--curve": args.curve})
    params = [parse_param(text) for text in args.param]
    if args.speed is not None and any(name == "speed" for name, _ in params):
        raise OptionError("--speed and --param speed=...: give the trainer's speed once")
    speed = 1.0 if args.speed is None else args.speed
    spec = make_spec(args.case, params, args.seeds, args.duration, args.curve, speed)
    n = len(spec.points())
    jobs = min(args.jobs or default_jobs(), n)
    bar = Progress(enabled=not args.quiet)
    try:
        rows = run_sweep(spec, jobs, lambda done, total: bar.update("sweep", done, total))
    finally:
        bar.close()
    write_csv(rows, args.out)
    failed = [r for r in rows if r["status"] == "failed"]
    suspect = [r for r in rows if r["status"] == "suspect"]
    wall = sum(r["wall_s"] for r in rows)
    n_ok = n - len(failed) - len(suspect)
    print(
        f"{n} points on {jobs} process{'es' if jobs > 1 else ''}: {n_ok} ok, "
        f"{len(failed)} failed, {len(suspect)} suspect ({wall:.1f} s of run time); "
        f"wrote {args.out}"
    )
    for r in failed:
        print(f"telehaptic sweep: point {r['index']} failed: {r['error']}", file=sys.stderr)
    for r in suspect:
        print(f"telehaptic sweep: point {r['index']} suspect: {r['error']}", file=sys.stderr)
    return 3 if failed or suspect else 0
