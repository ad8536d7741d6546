"""``telehaptic analyze``: the thesis's Chapter 3 numbers next to ours.

Prints one aligned table, quantity | thesis (as printed) | ours | note, computed by
:mod:`telehaptic_mj.devices.analysis`; ``--json PATH`` writes the same data.
"""

from __future__ import annotations

import argparse
import textwrap
import time

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_output_path, human, write_json
from telehaptic_mj.devices.params import DEVICES
from telehaptic_mj.errors import OptionError

_HELP = "print the thesis's Chapter 3 analysis next to ours (equilibria, A, B, z-domain TFs, runs)"
_DESCRIPTION = """\
Reproduces Chapter 3, Sections 3.8-3.11, for one device and prints a table of
quantity | thesis (as printed) | ours | note:

  * the equilibria for tau2 = tau3 (default 0.01 N m) and their stability (eigenvalues);
  * B = M^-1 and A (thesis layout [th1 th2 th3 dth1 dth2 dth3]) at the stable equilibrium,
    undamped and with the device damping K1..K3, and their eigenvalues;
  * the zero-order-hold transfer functions tau_i -> theta_i at T = 0.1 s: T1..T3 undamped
    (3.120-3.122), H1..H3 damped (3.125-3.127); H1 twice: with K1 = 0.01, which is what the
    thesis's printed H1 is, and with the device's K1 = 0.05, which the thesis states;
  * the open-loop runs of Figures 3.10 (undamped, from (3.123)) and 3.11 (damped, from
    (3.128)), plus a damped run from near the stable equilibrium, each in the closed form
    and in MuJoCo, with their difference, the parallelogram's singular crossings and
    whether theta2, theta3 settle.

Notes name where the thesis's printed values are in error. The runs take a few seconds; --no-sim
skips them."""


_TORQUE = options.real("torque", -max(max(d.torque_limit) for d in DEVICES.values()),
                       max(max(d.torque_limit) for d in DEVICES.values()), "N m",
                       why="beyond every device's motor limits")
"""A constant joint torque: finite, within the largest motor limit of any device (the
chosen device's own limits are checked once it is known)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "analyze", help=_HELP, description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--device", choices=sorted(DEVICES), default="phantom15",
                        help="device parameter set (default: phantom15)")
    parser.add_argument("--tau", nargs=2, type=_TORQUE, metavar=("TAU2", "TAU3"),
                        default=None,
                        help="constant torques of the equilibria and runs [N m] "
                             "(default: 0.01 0.01, the thesis's)")
    parser.add_argument("--json", type=options.path, metavar="PATH",
                        help="also write every number as JSON to PATH; '-' writes it to "
                             "stdout, and the table then goes to stderr")
    parser.add_argument("--no-sim", action="store_true",
                        help="skip the open-loop simulations (the slow part, a few seconds)")
    parser.set_defaults(func=run)


MAX_COLUMNS = 100
"""Widest line the table prints; longer cells wrap inside their column."""


def format_table(rows: list[tuple[str, str, str, str]], width: int = MAX_COLUMNS) -> str:
    """Rows as an aligned text table with a header, at most ``width`` columns: each column
    is as wide as its widest cell up to a share of ``width``, and a longer cell wraps onto
    further lines of its row (the column separators stay aligned)."""
    header = ("quantity", "thesis (printed)", "ours", "note")
    sep = " | "
    natural = [max(len(r[i]) for r in [header, *rows]) for i in range(4)]
    # Shares of the line: the quantity and the two values first, the note takes the rest.
    room = width - len(sep) * 3
    caps = [int(room * f) for f in (0.27, 0.22, 0.22)]
    widths = [min(n, c) for n, c in zip(natural, caps, strict=False)]
    widths.append(max(room - sum(widths), 12))

    def wrap(text: str, w: int) -> list[str]:
        return textwrap.wrap(text, w, break_on_hyphens=False) or [""]

    def line(r: tuple[str, str, str, str]) -> list[str]:
        cells = [wrap(r[i], widths[i]) for i in range(4)]
        height = max(len(c) for c in cells)
        out = []
        for k in range(height):
            parts = [(c[k] if k < len(c) else "").ljust(widths[i]) for i, c in enumerate(cells)]
            out.append(sep.join(parts).rstrip())
        return out

    rule = "-+-".join("-" * w for w in widths)
    return "\n".join([*line(header), rule, *(x for r in rows for x in line(r))])


def run(args: argparse.Namespace) -> int:
    # Imported on use (telehaptic_mj.cli's docstring): scipy's signal and integrate
    # alone take ~1.4 s.
    from telehaptic_mj.devices import analysis, chapter3

    if args.json is not None:
        check_output_path("--json", args.json)
    p = DEVICES[args.device]
    tau = tuple(chapter3.THESIS_TAU if args.tau is None else args.tau)
    if any(abs(x) > lim for x, lim in zip(tau, p.torque_limit[1:], strict=True)):
        raise OptionError(f"--tau {tau[0]:g} {tau[1]:g}: beyond the motor limits "
                          f"{p.torque_limit[1]:g}, {p.torque_limit[2]:g} N m")
    start = time.perf_counter()
    data = analysis.chapter3_json(p, tau, simulate=not args.no_sim)
    rows = analysis.chapter3_table(p, data)
    out = human(args.json)
    print(f"Chapter 3, {p.name}: tau {tau[0]:g}, {tau[1]:g} N m; "
          f"T {chapter3.SAMPLE_PERIOD:g} s; K "
          f"{', '.join(f'{k:.3g}' for k in p.damping)} N m s/rad", file=out)
    print(format_table(rows), file=out)
    if p.name == "PHANToM 1.5":
        print(
            "\nH1: the thesis states K1 = 0.05 but its printed H1 (3.125) is the ZOH with "
            "K1 = 0.01;\n'H1' in the JSON is that one, 'H1_device' uses the device's K1.",
            file=out,
        )
    if args.json is not None and write_json("--json", args.json, data):
        print(f"\nwrote {args.json}", file=out)
    print(f"({time.perf_counter() - start:.1f} s)", file=out)
    return 0
