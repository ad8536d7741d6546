"""Files: written atomically (a reader sees the old file or the complete new one), and the
user's cache folder (:func:`cache_folder`)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder + rename."""
    return atomic_write_with(path, lambda fh: fh.write(data))


def atomic_write_with(path: str | os.PathLike[str], write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write`` on a temporary file in ``path``'s folder, then rename it to ``path``
    (for writers that stream, such as ``numpy.savez``); a symlink ``path`` is followed."""
    # A symlink is followed: the file it points to is replaced, the link stays.
    path = Path(path)
    if path.is_symlink():
        path = path.resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would (umask).
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # Ctrl-C or a full disk: leave the previous file, remove the partial one.
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist"):
        return _jsonable(x.tolist())
    return x


def json_text(data: Any) -> str:
    """``data`` as indented JSON text (NaN and inf become null), ending in a newline."""
    return json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n"


def atomic_write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as indented JSON (NaN and inf become null), atomically."""
    return atomic_write_bytes(path, json_text(data).encode())


def cache_folder() -> Path:
    """``$TELEHAPTIC_CACHE_DIR``, else ``$XDG_CACHE_HOME/telehaptic-mj``, else
    ``~/.cache/telehaptic-mj``: where the probe's results (``probe``) and the composed
    scenes (``scene``) are kept."""
    env = os.environ.get("TELEHAPTIC_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "telehaptic-mj"
