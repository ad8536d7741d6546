"""The ``telehaptic`` command. Only this package parses arguments or prints.

Each subcommand lives in its own module with two functions: ``register(subparsers)``
adds its parser, and the parser's ``func`` default runs it and returns an exit code.
Errors of :class:`telehaptic_mj.errors.TelehapticError` become one line on stderr and
that error's exit code (2 bad input, 3 unstable run); no traceback.

A command imports the simulation stack (numba, MuJoCo, dm_control, scipy, rerun,
matplotlib: ~5 s together) inside its ``main``, never at the top of its module, so
``telehaptic --help`` and a bad option answer in well under a second.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from telehaptic_mj import __version__
from telehaptic_mj.errors import TelehapticError

_SUBCOMMANDS = ("run", "analyze", "report", "view", "bench", "sweep", "link")
"""Subcommand modules, in the order --help lists them."""


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and a one-line message for bad options."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="telehaptic",
        description=(
            "MuJoCo simulator of a two-device telehaptic training system: a trainer moves a "
            "master PHANToM along a curve of haptic objects, a trainee's slave PHANToM follows "
            "it at 1 kHz, per-joint RLS filters cut the tracking error."
        ),
    )
    parser.add_argument("--version", action="version", version=f"telehaptic-mj {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _SUBCOMMANDS:
        importlib.import_module(f"telehaptic_mj.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except TelehapticError as exc:
        print(f"telehaptic {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"telehaptic {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
