"""``telehaptic view``: open a recording of ``telehaptic run --rrd`` in the Rerun viewer.

Rerun's Python package is reached only through :mod:`telehaptic_mj.outputs.recording`;
the viewer is started as a program (:mod:`telehaptic_mj.outputs.viewer`).
"""

from __future__ import annotations

import argparse
import errno
import os
import socket
import sys
from pathlib import Path

from telehaptic_mj.cli import options
from telehaptic_mj.errors import InputError
from telehaptic_mj.outputs.viewer import BIND, GRPC_PORT, WEB_PORT, open_viewer, web_viewer_url

HELP = "open a recording (telehaptic run --rrd) in the Rerun viewer"
DESCRIPTION = """\
Open a Rerun recording written by `telehaptic run --rrd PATH` in the Rerun viewer (the
`rerun` program that comes with rerun-sdk) and wait until its window is closed. The viewer
opens on the recording's default layout: a compare tab (every case's 3D scene, tip and
joint errors of all cases) and one tab per case (3D scene beside the thesis-style plots).

Without a display (Linux with neither DISPLAY nor WAYLAND_DISPLAY set) no window can open:
the command says what to do instead and exits with code 2. --web serves the web viewer
instead, which needs no display: the page on --port (default 9090), the recording from a
gRPC server on --grpc-port (default 9876), both listening on 127.0.0.1 only. Open the
address it prints in a browser on this machine, or forward both ports from another one
(ssh -L 9090:localhost:9090 -L 9876:localhost:9876). Ctrl-C, SIGINT or SIGTERM stops the
viewer and its servers and frees both ports. Rerun's own INFO lines are off unless
--verbose.

exit codes: 0 viewer closed, 2 no such file / a directory / not a recording / no display /
a port in use, 130 interrupted (SIGINT), 143 terminated (SIGTERM).
"""
EPILOG = """\
examples:
  telehaptic run --all --rrd out/cases.rrd && telehaptic view out/cases.rrd
  telehaptic view out/cases.rrd --web    # on a machine without a display
  telehaptic view out/cases.rrd --web --port 8080 --grpc-port 8081
"""


port = options.port
"""A TCP port: an integer in 1..65535."""


def check_port_free(number: int, option: str) -> None:
    """Raise :class:`InputError` (one line) if ``number`` cannot be listened on at BIND."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((BIND, number))
        except OSError as exc:
            why = "is in use" if exc.errno == errno.EADDRINUSE else f"cannot be used ({exc})"
            raise InputError(
                f"{option} {number}: the port {why} on {BIND}; choose another with {option}"
            ) from None



def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help=HELP,
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("path", type=options.path, metavar="PATH", help="a .rrd recording")
    p.add_argument(
        "--web",
        action="store_true",
        help="serve the web viewer to a browser instead of opening a window (on 127.0.0.1 "
        "only: see --port, --grpc-port)",
    )
    p.add_argument(
        "--port",
        type=port,
        default=WEB_PORT,
        metavar="N",
        help=f"with --web: the web viewer's HTTP port (default {WEB_PORT})",
    )
    p.add_argument(
        "--grpc-port",
        type=port,
        default=GRPC_PORT,
        metavar="N",
        help=f"with --web: the port that streams the recording to the page (default {GRPC_PORT})",
    )
    p.add_argument("--verbose", action="store_true",
                   help="show Rerun's own log lines (off by default: its warnings only)")
    p.set_defaults(func=main)


def display_available() -> bool:
    """Whether a native window can open: on Linux, an X11 or Wayland display is set;
    macOS and Windows always have one."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def no_display_message(path: Path) -> str:
    """What to do where no window can open (one line)."""
    return (
        f"telehaptic view: no display here (neither DISPLAY nor WAYLAND_DISPLAY is set), so "
        f"the viewer cannot open a window. Either copy {path} to a machine with a display and "
        f"run `rerun {path.name}` there (pip install rerun-sdk==0.41.0 if it has no Rerun), "
        f"or run `telehaptic view {path} --web` here and open the address it prints in a "
        f"browser (port 9090; from another machine forward ports 9090 and 9876 too, e.g. "
        f"ssh -L 9090:localhost:9090 -L 9876:localhost:9876)."
    )


def main(args: argparse.Namespace) -> int:
    path: Path = args.path
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not a recording (a .rrd file)")
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file, so not a recording (a .rrd file)")
    # The file is checked before the display: a wrong file is the first thing to fix.
    # Rerun is imported on use (telehaptic_mj.cli's docstring).
    from telehaptic_mj.outputs import recording

    try:
        recording.check_recording(path)
    except InputError as exc:
        detail = str(exc).removeprefix(f"{path}: ")
        raise InputError(f"{path}: not a recording ({detail})") from None
    if not args.web:
        if not display_available():
            print(no_display_message(path), file=sys.stderr)
            return 2
        return open_viewer(path, verbose=args.verbose)
    if args.port == args.grpc_port:
        raise InputError(f"--port and --grpc-port must differ, both are {args.port}")
    check_port_free(args.port, "--port")
    check_port_free(args.grpc_port, "--grpc-port")
    print(
        f"telehaptic view: serving {path} at {web_viewer_url(args.port, args.grpc_port)} "
        "(Ctrl-C stops)",
        flush=True,
    )
    return open_viewer(path, web=True, port=args.port, grpc_port=args.grpc_port,
                       verbose=args.verbose)
