"""``telehaptic report``: the thesis's figures redrawn from our runs, with report.md."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import built_beside, check_replaceable_folder
from telehaptic_mj.cli.progress import Progress, compile_first
from telehaptic_mj.errors import OptionError, TelehapticError

HELP = "run what the thesis's figures need and write them as PNGs with report.md"
DESCRIPTION = """\
Runs the Chapter 3 open-loop responses (closed form and MuJoCo), the cases 1-4 and 3ff,
the closed-form linear and nonlinear replays of case 3 and a small simulated user study,
then writes into DIR:

  fig3_10.png, fig3_11.png (+ fig3_11_near_equilibrium.png)   open loop, Ch. 3
  fig4_18.png                    RLS coefficients (closed-form nonlinear slave, case 3)
  fig4_19..21.png, fig4_22..24.png   linear / nonlinear model: master, slave, error
  fig5_2..4.png                  case 2: master angles, slave angles, errors
  fig5_6-8.png                   case 3: RLS coefficients (MuJoCo)
  fig5_9.png, fig5_10.png        case 3: slave angles, errors
  fig5_12.png, fig5_13.png       case 4: slave angles, errors
  fig5_14.png                    relative tracking error per joint and case
  zwidth.png                     the Z-width atlas of both devices (coarse grid)
  fig5_15.png                    the user study with simulated trainees (Section 5.4)
  report.json                    the numbers
  report.md                      the figures with captions and the tables thesis vs ours

Every figure is a PNG (200 dpi) and a PDF. The report is built in a temporary folder
beside DIR and swapped in when it is whole: interrupted, the previous report stays as it
was; finished, no file of the previous one remains. DIR must be new, empty or a previous
report (a folder holding other files is refused). At the defaults (12 s
cases) the report takes about half a minute, and the study (2 users per group, censored
at 30 s) adds up to a minute; --study-users 0 leaves it out. Its numbers are from that
small population: `telehaptic study` runs the full one.

--duration is how long each case lasts; --speed is how fast the trainer moves. At speed 1
(the thesis's) a 12 s case is one pass over the curve (0.5 s rest, 11 s of motion, 0.5 s
rest), as in the thesis's figures; a longer case goes back and forth, a shorter one stops
part-way along the curve.

exit codes: 0 ok, 1 internal error, 2 bad option, 3 a case went unstable or is suspect
(physically implausible; the report is still written, the case marked), 130 interrupted.
"""
MAX_OPEN_LOOP = 300.0
"""[s] Longest open-loop run: its MuJoCo arrays hold every 1 ms step (~0.1 kB each)."""
EPILOG = """\
examples:
  telehaptic report --out out/report
  telehaptic report --out /tmp/quick --duration 2 --open-loop-duration 2 --study-users 0
"""


_open_loop_duration = options.real("open-loop duration", 0.0, MAX_OPEN_LOOP, "s", low_open=True,
                                   why="its MuJoCo arrays hold every step")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help=HELP,
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=options.path, required=True, metavar="DIR",
                   help="folder for the figures and report.md (created if missing)")
    p.add_argument("--duration", type=options.duration, default=12.0, metavar="S",
                   help=options.DURATION_HELP.replace("the run", "each case"))
    p.add_argument("--speed", type=options.speed, default=1.0, metavar="X", help=options.SPEED_HELP)
    p.add_argument("--seed", type=options.seed, default=0, metavar="N",
                   help="the trainee's seed (default 0)")
    p.add_argument("--open-loop-duration", type=_open_loop_duration, default=None,
                   metavar="S",
                   help="length of every open-loop run of Chapter 3 [s] (default: the "
                        "thesis's 10 s, and 30 s for the run from near the equilibrium)")
    p.add_argument("--link-sweep", type=options.path, metavar="PATH",
                   help="also draw the networked link's figure from this `telehaptic link "
                        "sweep --json` file (link_delay.png, link.md)")
    p.add_argument("--study-users", type=options.integer("study users", 0), default=2,
                   metavar="N",
                   help="simulated users per group in the user study (default 2; 0: no "
                        "study)")
    p.add_argument("--study-time-limit", type=options.positive("study time limit", "s"),
                   default=30.0, metavar="S",
                   help="a study user not done by then is censored (default 30 s; "
                        "`telehaptic study`'s is 90 s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    # The simulation stack is imported on use (telehaptic_mj.cli's docstring).
    from telehaptic_mj.experiments import report as runs
    from telehaptic_mj.experiments.report import CASE_KEYS, ReportSettings
    from telehaptic_mj.outputs.report import write_report

    # Every case's trace is held until the figures are drawn.
    if args.duration * len(CASE_KEYS) > options.MAX_SIMULATED:
        raise OptionError(
            f"--duration {args.duration:g} s x {len(CASE_KEYS)} cases: at most "
            f"{options.MAX_SIMULATED:g} simulated seconds per report (the traces are held in "
            "memory)")
    settings = ReportSettings(duration=args.duration, speed=args.speed, seed=args.seed,
                              open_loop_duration=args.open_loop_duration,
                              study_users=args.study_users,
                              study_time_limit=args.study_time_limit)
    check_replaceable_folder("--out", args.out)
    link = _link_sweep(args.link_sweep) if getattr(args, "link_sweep", None) else None
    compile_first("report")
    start = time.perf_counter()
    bar = Progress(enabled=not args.quiet)
    try:
        data = runs.compute(settings, progress=bar.update)
        # Built whole beside --out and swapped in: an interrupted or failed report leaves
        # the previous one as it was, and a finished one leaves none of its files behind.
        with built_beside(args.out) as tmp:
            paths = write_report(tmp, data, progress=bar.update)
            if link is not None:
                from telehaptic_mj.outputs.link_figure import write_link_figure

                paths += write_link_figure(tmp, link)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise TelehapticError(f"--out {args.out}: cannot write ({why})") from None
    finally:
        bar.close()
    paths = [args.out / p.name for p in paths]
    n_png = sum(1 for p in paths if p.suffix == ".png")
    print(f"wrote {args.out / 'report.md'} with {n_png} figures "
          f"({time.perf_counter() - start:.1f} s)")
    failed = [o for o in data.outcomes.values() if o.failed]
    for o in failed:
        print(f"telehaptic report: case {o.key}: {o.result.failure}", file=sys.stderr)
    suspect = [o for o in data.outcomes.values() if o.suspect]
    for o in suspect:
        print(f"telehaptic report: case {o.key}: suspect: {o.suspect}", file=sys.stderr)
    if failed:
        return failed[0].result.failure.exit_code
    return 3 if suspect else 0


def _link_sweep(path: Path) -> dict:
    """A ``telehaptic link sweep --json`` file, read before any simulation (exit 2 if bad)."""
    import json

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        rows = data["rows"]
        for r in rows:
            r["coupling"], r["round_trip_s"], r["stable"]  # noqa: B018 - the fields it needs
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise OptionError(f"--link-sweep {path}: not a link sweep's JSON ({exc})") from None
    return data
