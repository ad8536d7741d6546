"""``telehaptic sweep``: a grid of case runs in parallel processes, one CSV table."""

from __future__ import annotations

import argparse
import os
import sys

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_distinct, check_input_file, check_output_path
from telehaptic_mj.cli.progress import Progress, compile_first
from telehaptic_mj.errors import OptionError
from telehaptic_mj.sweeps.grid import PARAMS, parse_param, write_csv

HELP = "run a grid of cases x parameters x seeds in parallel and write one CSV of metrics"
EPILOG = """\
parameters (--param NAME=V1,V2,...; units as shown):
{params}

--duration is how long every run lasts; --speed (or the parameter speed) is how fast the
trainer moves, x the thesis's: one pass over the curve in 11 s between 0.5 s rests, so a
12 s run at speed 1 is one pass; a longer run goes back and forth, a shorter one stops
part-way along the curve.

Each point is one run (one case, one seed, one value of every parameter); the table has a
row per point: the point, the run settings (speed, duration_s, curve, curve_sha256),
status (ok / failed / suspect / incomplete), error (why it failed or is suspect), steps,
wall time, and the metrics of 'telehaptic run'. A failed point is kept as a failed row and
the sweep goes on. "suspect": the run stayed finite but is physically implausible (the tip
leaves the workspace, the tip error exceeds the span of the curve's path, or it sits in a
limit cycle; telehaptic_mj.experiments.plausibility).

Points that share a scene run together in one batch of simulations (mujoco.batch): the
seeds and kp_scale, kd_scale, lam, rho, budget, push_force, push_rate, wander_std,
trainee_k, trainee_b may differ within a batch; every other parameter's values start
batches of their own. A row is the same, bit for bit, as the point run alone. The
batches run on --jobs processes, or on a Ray cluster with --cluster (the extra: pip
install '.[cluster]').

Ctrl-C writes the points finished so far to --out, the others as rows with status
'incomplete', and exits 130; the same command with --resume runs only those. The table is
also rewritten as batches finish (at most every few seconds), so a killed sweep keeps
most of its work.

exit codes: 0 every point ok, 1 internal error, 2 bad input (one line says what; also a
--resume table of another sweep), 3 some point failed or is suspect (the table is still
written), 130 interrupted.

examples:
  telehaptic sweep --case 3 --param contact_k=0.3,0.6,1.2 --param lam=0.95,0.98 \\
      --seeds 0,1,2 --jobs 2 --out sweep.csv --duration 4
  telehaptic sweep --case 2,3,4 --param kp_scale=0.5,1,2 --out gains.csv
  telehaptic sweep --case 2,3 --param speed=0.5,1,2 --duration 60 --out speed.csv
  telehaptic sweep --case 2,3 --param speed=0.5,1,2 --duration 60 --out speed.csv --resume
  telehaptic sweep --case 3 --seeds 0,1,2,3,4,5,6,7 --param kp_scale=0.5,1,2 --cluster HEAD:6379 \\
      --out big.csv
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
    p.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run the batches on a Ray cluster: HOST:PORT of a running one (ray start "
        "--head prints it), or 'local' for a private instance on this machine with --jobs "
        "CPUs; every node needs this package's version installed",
    )
    p.add_argument("--out", type=options.path, required=True, metavar="PATH", help="the CSV table")
    p.add_argument(
        "--resume",
        action="store_true",
        help="--out is an interrupted table of this same sweep: run only its incomplete "
        "points (a table of another sweep is refused)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


CHECKPOINT_EVERY = 5.0
"""[s] Least time between two rewrites of the table while the sweep runs."""


def main(args: argparse.Namespace) -> int:
    # The simulation stack is imported on use (telehaptic_mj.cli's docstring).
    import time

    from telehaptic_mj.sweeps.sweep import (
        SweepInterrupted,
        bare_batch_rate,
        make_spec,
        plan_batches,
        resume_rows,
        run_sweep,
    )

    if args.out.suffix.lower() != ".csv":
        raise OptionError(f"--out {args.out}: the table is CSV; its name must end in .csv")
    check_output_path("--out", args.out)
    check_distinct({"--out": args.out}, {"--curve": args.curve})
    check_input_file("--curve", args.curve)
    params = [parse_param(text) for text in args.param]
    if args.speed is not None and any(name == "speed" for name, _ in params):
        raise OptionError("--speed and --param speed=...: give the trainer's speed once")
    speed = 1.0 if args.speed is None else args.speed
    spec = make_spec(args.case, params, args.seeds, args.duration, args.curve, speed)
    finished = resume_rows(spec, args.out) if args.resume else {}
    n = len(spec.points())
    jobs = min(args.jobs or default_jobs(), n)
    backend = None
    if args.cluster is not None:
        from telehaptic_mj.sweeps.cluster import LOCAL, RayBackend

        cpus = (args.jobs or default_jobs()) if args.cluster == LOCAL else None
        backend = RayBackend(args.cluster, cpus)
        jobs = backend.workers
    bar = Progress(enabled=not args.quiet)
    last = [time.monotonic() - CHECKPOINT_EVERY]

    def checkpoint(rows: list[dict]) -> None:
        if time.monotonic() - last[0] >= CHECKPOINT_EVERY:
            write_csv(rows, args.out)
            last[0] = time.monotonic()

    if n > len(finished):
        # Compiled before the clock starts: the rate below is the sweep's, not the build's.
        compile_first("sweep")
    t0 = time.perf_counter()
    try:
        rows = run_sweep(
            spec, jobs, lambda done, total: bar.update("sweep", done, total),
            backend=backend, finished=finished, checkpoint=checkpoint,
        )
    except SweepInterrupted as stop:
        bar.close()
        write_csv(stop.rows, args.out)
        left = sum(r["status"] == "incomplete" for r in stop.rows)
        print(
            f"telehaptic sweep: interrupted; wrote {args.out} with {n - left} of {n} points "
            f"finished and {left} marked incomplete; the same command with --resume runs them",
            file=sys.stderr,
        )
        return 130
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    write_csv(rows, args.out)
    failed = [r for r in rows if r["status"] == "failed"]
    suspect = [r for r in rows if r["status"] == "suspect"]
    ran = [r for r in rows if r["index"] not in finished]
    where = (f"on the cluster ({jobs} CPUs)" if args.cluster is not None
             else f"on {jobs} process{'es' if jobs > 1 else ''}")
    n_ok = n - len(failed) - len(suspect)
    print(
        f"{n} points {where}: {n_ok} ok, {len(failed)} failed, {len(suspect)} suspect"
        f"{f' ({len(finished)} kept from {args.out})' if finished else ''}; wrote {args.out}"
    )
    if ran:
        batches = plan_batches([p for p in spec.points() if p.index not in finished], jobs,
                               spec.duration)
        size = max(len(b) for b in batches)
        bare, h = bare_batch_rate(spec, size, jobs)
        simulated = sum(int(r["steps"]) for r in ran) * h
        print(
            f"rate: {simulated / wall:.1f} simulated s per wall s in aggregate "
            f"({len(ran)} runs in {len(batches)} batches of up to {size}, {wall:.1f} s); "
            f"bare batched stepping of the same scene, {size} simulations on {jobs} "
            f"thread{'s' if jobs > 1 else ''}: {bare:.1f} ({simulated / wall / bare:.0%})"
        )
    for r in failed:
        print(f"telehaptic sweep: point {r['index']} failed: {r['error']}", file=sys.stderr)
    for r in suspect:
        print(f"telehaptic sweep: point {r['index']} suspect: {r['error']}", file=sys.stderr)
    return 3 if failed or suspect else 0
