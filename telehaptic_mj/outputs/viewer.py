"""The Rerun viewer as a program: :func:`viewer_command`, :func:`open_viewer`,
:func:`web_viewer_url`.

The viewer is the ``rerun`` executable that rerun-sdk installs; starting it needs no
import of Rerun's Python package (:mod:`telehaptic_mj.outputs.recording` is the only
module that imports it).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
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


def open_viewer(
    path: str | os.PathLike[str],
    *,
    web: bool = False,
    port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
) -> int:
    """Open ``path`` in the Rerun viewer and wait for it to close; its exit code."""
    return subprocess.call(viewer_command(path, web=web, port=port, grpc_port=grpc_port))
