"""Which processes are still running, for the tests that check a command left none behind."""

from __future__ import annotations

from pathlib import Path


def processes_naming(path: Path) -> list[int]:
    """The running (not zombie) processes whose command line names ``path``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if str(path).encode() in cmd and state != "Z":
            out.append(int(entry.name))
    return out
