"""``telehaptic analyze``: the thesis's Chapter 3 numbers next to ours.

Prints one aligned table, quantity | thesis (as printed) | ours | note, computed by
:mod:`telehaptic_mj.devices.analysis`; ``--json PATH`` writes the same data.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from telehaptic_mj.cli import options
from telehaptic_mj.cli.paths import check_output_path
from telehaptic_mj.devices.params import DEVICES
from telehaptic_mj.errors import OptionError, TelehapticError
from telehaptic_mj.io import atomic_write_json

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
                       why="no device's motors give more")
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
    parser.add_argument("--json", type=Path, metavar="PATH",
                        help="also write every number as JSON to PATH")
    parser.add_argument("--no-sim", action="store_true",
                        help="skip the open-loop simulations (the slow part, a few seconds)")
    parser.set_defaults(func=run)


def format_table(rows: list[tuple[str, str, str, str]]) -> str:
    """Rows as an aligned text table with a header; long cells are not wrapped."""
    header = ("quantity", "thesis (printed)", "ours", "note")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(3)]

    def line(r: tuple[str, str, str, str]) -> str:
        cells = [r[i].ljust(widths[i]) for i in range(3)]
        return " | ".join([*cells, r[3]]).rstrip()

    rule = "-+-".join("-" * w for w in widths) + "-+-" + "-" * len(header[3])
    return "\n".join([line(header), rule, *(line(r) for r in rows)])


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
    print(f"Chapter 3 analysis of the {p.name} (tau2, tau3 = {tau[0]:g}, {tau[1]:g} N m, "
          f"T = {chapter3.SAMPLE_PERIOD:g} s, damping K = {', '.join(f'{k:g}' for k in p.damping)}"
          f" N m s/rad)")
    print(format_table(rows))
    if p.name == "PHANToM 1.5":
        print(
            "\nH1: the thesis states K1 = 0.05 but its printed H1 (3.125) is the ZOH with "
            "K1 = 0.01; 'H1' in the JSON is that one, 'H1_device' uses the device's K1."
        )
    if args.json is not None:
        try:
            atomic_write_json(args.json, data)
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise TelehapticError(f"--json {args.json}: cannot write ({why})") from None
        print(f"\nwrote {args.json}")
    print(f"({time.perf_counter() - start:.1f} s)")
    return 0
