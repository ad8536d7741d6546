"""``telehaptic bench``: how fast the loop runs against bare MuJoCo stepping."""

from __future__ import annotations

import argparse
from typing import Any

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_output_path, human, write_json
from telehaptic_mj.outputs.text import number

HELP = "time the 1 kHz loop against the bare physics (real-time factor, us per step)"
DESCRIPTION = """\
Run one case (case 3 by default, 12 s at the thesis's trainer speed: one pass over the
curve) once and report, for this machine and one core:
  - the start-up: from starting `telehaptic run --case 3` to its first physics step (the
    median of three fresh processes after a warm-up one; --no-startup skips it);
  - the loop's real-time factor (simulated s per wall s) and us per 1 ms step;
  - the same scene stepped bare (mj_step only), replaying the loop's own controls and
    hand forces from the same initial state, so it makes the same contacts (checked);
  - the ratio loop / bare, and the real-time factor with a recording written;
each beside its target (PASS/MISS). A missed target does not fail the command. Each
timing is the shortest of 3 alternated runs of the loop and of its bare reference.
--batch N (repeatable) adds N seeds of the case in one batch on 2 threads, beside the same
scene stepped bare in a batch of N on 2 threads replaying every simulation's inputs: the
loop's aggregate rate as a share of the bare batched rate. The machine's load average is
printed with the figures; on a loaded machine compare the ratios, measured side by side.
--profile N adds the N costliest functions of the loop (cProfile). --duration is how long
the run lasts, --speed how fast the trainer moves (a longer run goes back and forth, a
shorter one stops part-way along the curve).
"""
EPILOG = """\
examples:
  telehaptic bench
  telehaptic bench --duration 4 --profile 15 --json out/bench.json
  telehaptic bench --batch 16 --batch 64 --no-recording
  python scripts/bench.py --no-recording
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help=HELP,
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--case", type=options.case_key, default="3", metavar="K",
                   help="the case to time (default 3)")
    p.add_argument(
        "--duration",
        type=options.duration,
        default=12.0,
        metavar="S",
        help=options.DURATION_HELP,
    )
    p.add_argument("--speed", type=options.speed, default=1.0, metavar="X", help=options.SPEED_HELP)
    p.add_argument(
        "--no-recording", action="store_true", help="skip timing the recording (.rrd) writer"
    )
    p.add_argument("--no-startup", action="store_true",
                   help="skip timing the start-up (three fresh processes, a few seconds)")
    p.add_argument("--batch", type=options.integer("batch size", 1), action="append", default=[],
                   metavar="N",
                   help="also time N seeds in one batch on 2 threads against bare batched "
                        "stepping (repeat for several N)")
    p.add_argument(
        "--profile",
        type=options.count,
        default=0,
        metavar="N",
        help="also profile the loop (cProfile, 4 s or --duration if shorter) and list the N "
        "functions with the most own time",
    )
    p.add_argument("--json", type=options.path, metavar="PATH",
                   help="write the numbers as JSON; '-' writes them to stdout, and the "
                        "report then goes to stderr")
    p.set_defaults(func=main)


def format_bench(b: Any) -> str:
    """The printed report of a :class:`telehaptic_mj.benchmarks.bench.BenchResult`."""
    checks = {c.name: c for c in b.checks()}

    def target(name: str) -> str:
        c = checks[name]
        sign = ">=" if c.at_least else "<="
        note = f"  ({c.note})" if c.note and c.value is None else ""
        return f"{sign} {c.target:g}x  {c.status}{note}"

    m = b.machine
    load = ", ".join(f"{x:.2f}" for x in m.get("load_average_1_5_15min", []))
    rec = b.recording_s
    rec_s = None if rec is None else b.loop_s + rec
    rec_us = None if rec is None else 1e6 * (b.loop_s + rec) / b.steps
    startup = (
        f"{'start-up to the first step [s]':<36}{b.startup_s:9.3f}{'':22}   "
        f"{'<=':s} {checks['startup_s'].target:g} s  {checks['startup_s'].status}"
        f"  (runs: {', '.join(f'{x:.3f}' for x in b.startup_runs_s)})"
        if b.startup_s is not None else f"{'start-up to the first step [s]':<36}"
        f"{'-':>9}{'':22}   (not measured)"
    )
    lines = [
        f"case {b.case} ({b.title}): {b.simulated_s:g} s simulated, {b.steps} steps of "
        f"{1e3 * b.timestep_s:g} ms, one simulation on one core",
        f"machine: {m.get('processor', '?')}, {m.get('cpu_count', '?')} CPUs, load average "
        f"{load}; mujoco {m.get('mujoco', '?')}, numpy {m.get('numpy', '?')}",
        "",
        startup,
        f"{'':<36}{'wall [s]':>9}{'us/step':>9}{'x real time':>13}   target",
        f"{'loop (no recording)':<36}{b.loop_s:9.3f}{b.loop_us_per_step:9.1f}"
        f"{b.realtime_factor:13.1f}   {target('realtime_factor')}",
        f"{'loop + recording':<36}{number(rec_s, '9.3f', missing='-')}"
        f"{number(rec_us, '9.1f', missing='-')}"
        f"{number(b.realtime_factor_recording, '13.1f', missing='-')}"
        f"   {target('realtime_factor_recording')}",
        f"{'bare mj_step (replayed, compiled)':<36}{b.bare_s:9.3f}{b.bare_us_per_step:9.1f}"
        f"{b.bare_realtime_factor:13.1f}",
        f"{'bare mjb_step (as the loop steps)':<36}{b.batch_s:9.3f}{b.batch_us_per_step:9.1f}"
        f"{b.simulated_s / b.batch_s:13.1f}",
        f"{'loop / bare mj_step':<36}{'':9}{b.loop_over_bare:8.2f}x{'':13}   "
        f"{target('loop_over_bare')}",
        "",
        f"same contacts: the bare run retraces the loop to {b.replay_max_qpos_error:.2g} rad "
        f"(max |qpos difference|); master tip in contact {100 * b.loop_contact_fraction:.1f} % "
        f"of steps in the loop, {100 * b.bare_contact_fraction:.1f} % bare, the same at "
        f"{100 * b.contact_steps_agree:.1f} % of steps",
        f"not in the loop's time: setup (scene, hands, filters) {b.setup_s:.3f} s, metrics "
        f"{b.metrics_s:.3f} s",
    ]
    for bb in b.batches:
        c = bb.check()
        lines += [
            "",
            f"batch of {bb.n_sim} on {bb.nthread} threads ({bb.steps} steps each):"
            f"{'wall [s]':>9}{'us/sim-step':>12}{'x RT (sum)':>12}",
            f"  {'loop':<34}{bb.loop_s:9.3f}{1e6 * bb.loop_s / (bb.steps * bb.n_sim):12.2f}"
            f"{bb.realtime_factor:12.1f}",
            f"  {'bare mjb_step (replayed inputs)':<34}{bb.bare_s:9.3f}"
            f"{1e6 * bb.bare_s / (bb.steps * bb.n_sim):12.2f}{bb.bare_realtime_factor:12.1f}",
            f"  {'loop rate / bare batched rate':<34}{bb.fraction_of_bare:9.2f}{'':24}   "
            f">= {c.target:g}  {c.status}   (same states: max |qpos difference| "
            f"{bb.replay_max_qpos_error:.2g} rad)",
        ]
    if rec is not None:
        lines.append(f"recording: {rec:.3f} s, {b.recording_bytes / 1e6:.2f} MB")
    if b.failure is not None:
        lines.append(f"note: the run went unstable ({b.failure}); the times cover its steps")
    return "\n".join(lines)


def format_profile(total_us: float, rows: list[Any]) -> str:
    lines = [
        f"profile of TelehapticLoop.run (cProfile; {total_us:.1f} us per step under the "
        "profiler, whose overhead inflates Python calls):",
        f"{'own us/step':>12} {'cum us/step':>12} {'calls':>8}  function",
    ]
    for r in rows:
        lines.append(f"{r.own_us:12.2f} {r.cumulative_us:12.2f} {r.calls:8d}  {r.function}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    # The simulation stack is imported on use (telehaptic_mj.cli's docstring).
    from telehaptic_mj.benchmarks.bench import profile_loop, run_benchmark

    if args.json is not None:
        check_output_path("--json", args.json)
    bench = run_benchmark(args.case, args.duration, recording=not args.no_recording,
                          startup=not getattr(args, "no_startup", False),
                          batches=tuple(getattr(args, "batch", ()) or ()), speed=args.speed)
    out = human(args.json)
    print(format_bench(bench), file=out)
    print(f"trainer speed: {args.speed:g} x the thesis's", file=out)
    doc = bench.to_dict()
    doc["speed"] = args.speed
    if args.profile:
        total, rows = profile_loop(args.case, min(args.duration, 4.0), top=args.profile,
                                   speed=args.speed)
        print(file=out)
        print(format_profile(total, rows), file=out)
        doc["profile"] = {
            "us_per_step_profiled": total,
            "top": [vars(r) for r in rows],
        }
    if args.json is not None and write_json("--json", args.json, doc):
        print(f"wrote {args.json}", file=out)
    return 0
