"""``telehaptic study``: the thesis's user study (Figure 5.15) with simulated trainees."""

from __future__ import annotations

import argparse

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import (
    check_distinct,
    check_input_file,
    check_output_path,
    human,
    write_json,
)
from telehaptic_mj.errors import OptionError
from telehaptic_mj.outputs.text import shorter_or_longer

_HELP = "the thesis's user study (Figure 5.15) with simulated trainees exploring alone"
_DESCRIPTION = """\
The protocol of Section 5.4: the trainer guides the trainee to the start of the curve and
releases the guidance; the trainee explores alone to the end, may lose the curve and
search for it. Two seeded populations (experienced haptic explorers, novices), N users
each, the same users on three conditions: the sphere curve, its tube of tori, and the
sphere curve with the magnetic field. Per group and condition it prints the mean and
spread over users of the time to complete, the completion rate, the number and duration
of losses of the curve, the RMS path deviation and the DTW shape error, and how much
shorter the mean time is than on the spheres, beside the thesis's 19 % and 25 % (its
tube against its spheres).

The trainee model (studies/study.py) is small and its parameters are assumptions: the
numbers show what such a model does, not what students do. --sweep NAME reruns the study
with one trainee parameter halved and doubled for both groups (speed, drift, heading,
reaction, memory, press) to show what the result is sensitive to.

A user's simulation is a point mass on the analytic primitives at 1 kHz (no MuJoCo):
the guidance released, the master is out of the loop. About 1 s of computing per
simulated user-second and condition on one core."""

SWEEPABLE = ("speed", "drift", "heading", "reaction", "memory", "press")


MAX_USERS = 1000
"""Users per group, at most: each costs about a second of computing per simulated
second and condition."""
MIN_TIME_LIMIT = 0.01
"""[s] The shortest time limit: ten steps of the 1 kHz loop (a user needs at least one
step for a trace to measure)."""


_users = options.integer("users", 1, MAX_USERS)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "study", help=_HELP, description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--users", type=_users, default=8, metavar="N",
                   help="users per group (default 8, the thesis's 3 + 5)")
    p.add_argument("--seed", type=options.seed, default=0, metavar="N",
                   help="first user's seed (default 0)")
    p.add_argument("--time-limit", default=90.0,
                   type=options.real("time limit", MIN_TIME_LIMIT, options.MAX_SIMULATED, "s",
                                     why="at least ten steps of the 1 kHz loop; each user's "
                                         "trace is held in memory"),
                   metavar="S", help="a user not done by then is censored (default 90 s)")
    p.add_argument("--curve", type=options.path, metavar="PATH",
                   help="a sphere or tube curve file (its companion is built; default the "
                        "thesis's cubic)")
    p.add_argument("--sweep", choices=SWEEPABLE, metavar="NAME",
                   help=f"also run with NAME x0.5 and x2 ({', '.join(SWEEPABLE)})")
    p.add_argument("--json", type=options.path, metavar="PATH", help="write every number as JSON")
    p.add_argument("--figure", type=options.path, metavar="PNG",
                   help="write Figure 5.15 redrawn (ours beside the thesis's) as PNG")
    p.set_defaults(func=run)


def _table(summary: dict, reductions: dict, thesis: tuple[float, float]) -> str:
    head = ("group", "condition", "completed", "time [s]", "losses", "lost [s]",
            "deviation [mm]", "DTW [mm]", "time vs spheres")
    rows = [head]
    for group, by_cond in summary.items():
        for cond, s in by_cond.items():
            red = "" if cond == "spheres" else shorter_or_longer(reductions[group][cond])
            rows.append((
                group, cond, f"{100 * s['completed']:.0f} %",
                f"{s['time_mean']:.1f} ± {s['time_std']:.1f}",
                f"{s['losses_mean']:.1f} ± {s['losses_std']:.1f}",
                f"{s['loss_time_mean']:.1f} ± {s['loss_time_std']:.1f}",
                f"{s['rms_deviation_mean']:.2f} ± {s['rms_deviation_std']:.2f}",
                f"{s['dtw_mean']:.2f} ± {s['dtw_std']:.2f}",
                red,
            ))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(f"thesis (Figure 5.15): the tube's average time {thesis[0]:g} % and "
                 f"{thesis[1]:g} % shorter than the spheres' (its two groups)")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from telehaptic_mj.experiments.cases import curve_pair
    from telehaptic_mj.studies import study
    from telehaptic_mj.world.curve_files import load_curve

    if args.json is not None:
        check_output_path("--json", args.json)
    if args.figure is not None:
        if args.figure.suffix.lower() != ".png":
            raise OptionError(f"--figure {args.figure}: the figure's name must end in .png")
        check_output_path("--figure", args.figure)
    check_distinct({"--json": args.json, "--figure": args.figure}, {"--curve": args.curve})
    check_input_file("--curve", args.curve)
    spheres, tube = curve_pair(None if args.curve is None else load_curve(args.curve))
    out: dict = {"users": args.users, "seed": args.seed, "time_limit_s": args.time_limit,
                 "thesis_reductions_percent": list(study.THESIS_REDUCTIONS),
                 "populations": {k: vars(v) for k, v in study.POPULATIONS.items()}}
    summary = study.run_study(spheres, tube, args.users, args.seed, time_limit=args.time_limit)
    red = study.reductions(summary)
    out.update(summary=summary, reductions_percent=red)
    say = human(args.json)  # stderr while the JSON goes to stdout (--json -)
    print(_table(summary, red, study.THESIS_REDUCTIONS), file=say)
    if args.figure is not None:
        from telehaptic_mj.io import atomic_write_bytes
        from telehaptic_mj.outputs.study_figure import study_figure

        atomic_write_bytes(args.figure, study_figure(summary, red, study.THESIS_REDUCTIONS))
        print(f"wrote {args.figure}", file=say)
    if args.sweep is not None:
        out["sweep"] = {"parameter": args.sweep, "runs": {}}
        for factor in (0.5, 2.0):
            pops = {k: study.with_parameter(v, args.sweep, factor)
                    for k, v in study.POPULATIONS.items()}
            s = study.run_study(spheres, tube, args.users, args.seed, pops, args.time_limit)
            r = study.reductions(s)
            out["sweep"]["runs"][f"x{factor:g}"] = {"summary": s, "reductions_percent": r}
            print(f"\n{args.sweep} x{factor:g}:", file=say)
            print(_table(s, r, study.THESIS_REDUCTIONS), file=say)
    if args.json is not None and write_json("--json", args.json, out):
        print(f"wrote {args.json}", file=say)
    return 0
