"""The Rerun viewer as a program: :func:`viewer_command`, :func:`open_viewer`,
:func:`web_viewer_url`.

The viewer is the ``rerun`` executable that rerun-sdk installs; starting it needs no
import of Rerun's Python package (:mod:`telehaptic_mj.outputs.recording` is the only
module that imports it).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import quote

from telehaptic_mj.errors import InputError

WEB_PORT = 9090
"""The web viewer's HTTP port (Rerun's default)."""
GRPC_PORT = 9876
"""The port of the gRPC server that streams the recording to the web viewer (Rerun's)."""
BIND = "127.0.0.1"
"""The address the web viewer's servers listen on: this machine only. Another machine
reaches them through a forwarded port (``ssh -L``), not over the network."""


def viewer_executable() -> str:
    """The Rerun viewer shipped with rerun-sdk (the ``rerun`` command)."""
    # rerun-sdk installs a ``rerun`` launcher next to the Python interpreter (the venv's
    # bin/); PATH is the fallback for an interpreter outside a venv.
    beside = Path(sys.executable).with_name("rerun")
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise InputError("the Rerun viewer ('rerun') is not installed: pip install rerun-sdk")
    return found


def viewer_command(
    path: str | os.PathLike[str],
    *,
    web: bool = False,
    port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
) -> list[str]:
    """The command that opens ``path`` in the Rerun viewer; ``web``: served to a browser on
    http://127.0.0.1:``port``, the data streamed from a gRPC server on ``grpc_port``, both
    bound to :data:`BIND`."""
    cmd = [viewer_executable()]
    if web:
        cmd += [
            "--web-viewer",
            "--bind",
            BIND,
            "--web-viewer-port",
            str(port),
            "--port",
            str(grpc_port),
        ]
    return [*cmd, str(path)]


def web_viewer_url(port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> str:
    """The address that opens the web viewer of :func:`viewer_command` on its recording."""
    data = quote(f"rerun+http://{BIND}:{grpc_port}/proxy", safe="")
    return f"http://{BIND}:{port}/?url={data}"


QUIET_LOG = "warn"
"""Rerun's log filter (``RUST_LOG``, which Rerun's logger reads, default ``info``) unless
verbose: its warnings and errors only, not its INFO lines (a second URL among them)."""
STOP_TIMEOUT = 5.0
"""[s] How long the viewer has to exit after SIGTERM before it is killed."""


class _Stopped(Exception):
    """A signal asked ``telehaptic view`` to stop (``signum``: which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _stop_group(proc: subprocess.Popen) -> None:
    """End the viewer's whole process group (the ``rerun`` launcher and the viewer and
    servers it starts): SIGTERM, then SIGKILL after :data:`STOP_TIMEOUT`."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            continue
        # The launcher is gone; what it started may still be closing its sockets.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return


def open_viewer(
    path: str | os.PathLike[str],
    *,
    web: bool = False,
    port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
    verbose: bool = False,
) -> int:
    """Open ``path`` in the Rerun viewer and wait for it to close; its exit code.

    The viewer runs in a process group of its own, so SIGINT or SIGTERM to this process
    (Ctrl-C, ``kill``) stops the viewer and its servers with it and frees their ports; a
    SIGINT then raises KeyboardInterrupt (exit 130), a SIGTERM returns 143 (128 + 15).
    Rerun's INFO lines are off unless ``verbose``.
    """
    env = dict(os.environ)
    if not verbose:
        env["RUST_LOG"] = QUIET_LOG
    cmd = viewer_command(path, web=web, port=port, grpc_port=grpc_port)
    on_main = threading.current_thread() is threading.main_thread()

    def stop(signum: int, frame: object) -> None:
        raise _Stopped(signum)

    old = {}
    if on_main:
        old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    proc: subprocess.Popen | None = None
    try:
        proc = subprocess.Popen(cmd, env=env, start_new_session=True)
        return proc.wait()
    except _Stopped as exc:
        if proc is not None:
            _stop_group(proc)
        if exc.signum == signal.SIGINT:
            raise KeyboardInterrupt from None
        return 128 + exc.signum
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if proc is not None and proc.poll() is None:
            _stop_group(proc)
