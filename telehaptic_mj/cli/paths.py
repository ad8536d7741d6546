"""Checks that an output can be written, made before any simulation starts, and the
writing of a command's JSON (to a file, or to standard output for ``--json -``).

The rules for output names: ``--json`` takes any name (or ``-``); ``--rrd``, ``--trace``
and ``sweep --out`` must end in their format's suffix (``.rrd``, ``.npz``, ``.csv``),
compared without regard to case; an output is a regular file (a symlink to one is
followed), never a device, FIFO, socket or folder, never an input of the command nor
another of its outputs.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

from telehaptic_mj.errors import OptionError, TelehapticError
from telehaptic_mj.io import atomic_write_json, json_text

STDOUT = "-"
"""``--json -``: the JSON goes to standard output, the human-readable text to stderr."""


def is_stdout(path: Path | None) -> bool:
    """Whether an output option names standard output (``-``)."""
    return path is not None and str(path) == STDOUT


def human(json_path: Path | None) -> TextIO:
    """Where a command prints its tables and ``wrote`` lines: stdout, or stderr while the
    JSON goes to stdout (``--json -``), so that stdout holds the JSON alone."""
    return sys.stderr if is_stdout(json_path) else sys.stdout


def check_suffix(option: str, path: Path | None, suffix: str, what: str) -> None:
    """Fail (exit 2) unless ``path``'s name ends in ``suffix`` (any case: ``.RRD`` too)."""
    if path is not None and path.suffix.lower() != suffix:
        raise OptionError(f"{option} {path}: {what}; its name must end in {suffix}")


def write_json(option: str, path: Path, data: Any) -> bool:
    """Write ``data`` as JSON to ``path`` atomically, or to stdout for ``-``; returns
    whether a file was written (so the caller says ``wrote PATH``)."""
    if is_stdout(path):
        sys.stdout.write(json_text(data))
        sys.stdout.flush()
        return False
    try:
        atomic_write_json(path, data)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise TelehapticError(f"{option} {path}: cannot write ({why})") from None
    return True


def _check_folder(option: str, shown: Path, folder: Path) -> None:
    """Create ``folder`` if missing (as the atomic write would) and make and remove a
    temporary file in it; ``shown`` is the path the message names."""
    blocker = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise OptionError(f"{option} {shown}: {blocker} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise OptionError(
            f"{option} {shown}: cannot write in the folder {folder} ({why})"
        ) from None


def check_output_path(option: str, path: Path) -> None:
    """Fail (exit 2) if the file ``path`` cannot be written: it is a folder, or something
    other than a regular file (a device, a FIFO, a socket), which an atomic write would
    replace. A symlink is followed: the file it points to is checked (and replaced)."""
    try:
        _check_output_path(option, path)
    except OSError as exc:  # a name too long, ...
        why = exc.strerror or type(exc).__name__
        raise OptionError(f"{option} {path}: cannot be written ({why})") from None
    except RuntimeError:  # Path.resolve's "Symlink loop"
        raise OptionError(f"{option} {path}: cannot be written (a symlink loop)") from None


def _check_output_path(option: str, path: Path) -> None:
    if str(path) == "":
        raise OptionError(f"{option}: the file name is empty")
    if is_stdout(path):
        if option != "--json":
            raise OptionError(f"{option} -: only --json can go to standard output")
        return
    if path.is_dir():
        raise OptionError(f"{option} {path}: is a folder; give a file name")
    target = path.resolve()
    if path.is_symlink() and not target.parent.is_dir():
        # A dangling link into a missing folder: writing through it would create folders
        # the link names, somewhere the user did not ask for.
        raise OptionError(f"{option} {path}: is a link to {target}, whose folder does not "
                          "exist; remove the link or give another name")
    if target.exists() and not target.is_file():
        raise OptionError(
            f"{option} {path}: is not a regular file (a device, FIFO or socket); "
            "outputs are written as regular files"
        )
    _check_folder(option, path, target.parent)


def check_input_file(option: str, path: Path | None) -> None:
    """Fail (exit 2) if the input ``path`` exists but is neither a regular file nor a
    folder (a FIFO would block the read forever, a device reads as endless or empty
    bytes); a missing file or a folder is left to the reader's own message."""
    if path is None:
        return
    try:
        odd = path.exists() and not path.is_file() and not path.is_dir()
    except OSError as exc:  # a name too long, ...
        why = exc.strerror or type(exc).__name__
        raise OptionError(f"{option} {path}: cannot be read ({why})") from None
    if not odd and path.is_symlink() and not path.exists():
        try:
            os.stat(path)
        except OSError as exc:  # a dangling link is left to the reader's "no such file"
            if exc.errno == errno.ELOOP:
                raise OptionError(f"{option} {path}: cannot be read (a symlink loop)") from None
    if odd:
        raise OptionError(f"{option} {path}: is not a regular file (a device, FIFO or "
                          "socket); give a file")


def check_distinct(outputs: dict[str, Path | None], inputs: dict[str, Path | None]) -> None:
    """Fail (exit 2) if two outputs of one command, or an output and one of its inputs,
    are the same file (after following symlinks): the second write would destroy the
    first, or the input."""
    try:
        _check_distinct(outputs, inputs)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise OptionError(f"an output or input path cannot be used ({why})") from None



def _check_distinct(outputs: dict[str, Path | None], inputs: dict[str, Path | None]) -> None:
    seen: dict[Path, str] = {}
    for option, path in inputs.items():
        if path is not None:
            seen[_resolve(option, path)] = f"the input {option}"
    for option, path in outputs.items():
        if path is None or is_stdout(path):
            continue
        key = _resolve(option, path)
        if key in seen:
            raise OptionError(f"{option} {path}: is the same file as {seen[key]}")
        seen[key] = option


def _resolve(option: str, path: Path) -> Path:
    """``path`` with its symlinks followed; a symlink loop is refused naming the option
    (Python's ``Path.resolve`` raises RuntimeError for one)."""
    try:
        return path.resolve()
    except RuntimeError:
        raise OptionError(f"{option} {path}: cannot be used (a symlink loop)") from None


def check_output_dir(option: str, folder: Path) -> None:
    """Fail (exit 2) if the folder ``folder`` cannot hold output files."""
    try:
        if folder.exists() and not folder.is_dir():
            raise OptionError(f"{option} {folder}: is a file, not a folder")
        _check_folder(option, folder, folder)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise OptionError(f"{option} {folder}: cannot be used ({why})") from None


REPORT_SUFFIXES = frozenset({".png", ".pdf", ".svg", ".md", ".json"})
"""What a report folder holds; a folder with anything else is not replaced."""


def check_replaceable_folder(option: str, folder: Path) -> None:
    """Fail (exit 2) unless ``folder`` is missing, empty, or a previous report (it holds
    report.md or report.json and nothing but files of :data:`REPORT_SUFFIXES`): the new
    report replaces the whole folder, which must not delete a user's other files."""
    check_output_dir(option, folder)
    try:
        entries = list(folder.iterdir()) if folder.is_dir() else []
    except OSError as exc:
        raise OptionError(f"{option} {folder}: cannot be read ({exc.strerror})") from None
    if not entries:
        return
    names = {p.name for p in entries}
    other = next((p for p in sorted(entries) if not p.is_file() or p.is_symlink()
                  or p.suffix.lower() not in REPORT_SUFFIXES), None)
    if other is not None or not names & {"report.md", "report.json"}:
        what = f"{other.name} is not a report's file" if other is not None else \
            "it holds no report.md"
        raise OptionError(f"{option} {folder}: not empty and not a previous report ({what}); "
                          "the report replaces the whole folder: give a new or empty one")


@contextlib.contextmanager
def built_beside(folder: Path) -> Iterator[Path]:
    """A temporary folder beside ``folder`` to build into, swapped in for ``folder`` when
    the block ends normally; removed, with ``folder`` untouched, if it raises (an error or
    an interrupt). After the swap no file of the previous folder remains."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".partial",
                                dir=folder.parent))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)  # mkdtemp's 0700 would hide a report others may read
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if folder.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
        os.rmdir(old)
        folder.rename(old)
        tmp.rename(folder)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(folder)
