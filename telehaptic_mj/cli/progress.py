"""Progress of long work on stderr, and the announcement of a compile before it starts.

* :class:`Progress` — on a terminal, one bar redrawn at most 10 times a second; otherwise
  (a log file, a pipe, CI) an occasional line: the first update of each stage, then at
  most one every :data:`LINE_EVERY` seconds, and the stage's end;
* :func:`compile_first` — builds the 1 kHz loop's kernels ahead of time if they are not
  built yet, saying so first (a minute or more, once after an install).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

LINE_EVERY = 15.0
"""[s] At most one progress line this often when stderr is not a terminal."""


class Progress:
    """``update(label, done, total)``: a bar on a terminal, occasional lines elsewhere."""

    def __init__(self, enabled: bool = True, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.bar = enabled and getattr(self.stream, "isatty", lambda: False)()
        self._last = 0.0
        self._label = ""
        self._drawn = False
        self._start = time.monotonic()

    def update(self, label: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        frac = done / total if total else 1.0
        if not self.bar:
            self._line(label, done, total, frac, now)
            return
        if done < total and now - self._last < 0.1 and label == self._label:
            return
        self._last = now
        self._label = label
        width = 30
        fill = int(round(frac * width))
        self.stream.write(f"\r{label:<8} [{'#' * fill}{'.' * (width - fill)}] {100 * frac:5.1f}%")
        self.stream.flush()
        self._drawn = True

    def _line(self, label: str, done: int, total: int, frac: float, now: float) -> None:
        """A whole line: a new stage, its end, or :data:`LINE_EVERY` since the last one."""
        new = label != self._label
        finished = total and done >= total
        if not (new or finished or now - self._last >= LINE_EVERY):
            return
        if finished and not new and self._done_label == label:
            return  # the end of a stage is said once
        self._label = label
        self._last = now
        self._done_label = label if finished else ""
        self.stream.write(f"{label.strip()}: {100 * frac:.0f} % ({done}/{total}, "
                          f"{now - self._start:.0f} s)\n")
        self.stream.flush()

    _done_label = ""

    def close(self) -> None:
        if self.bar and self._drawn:
            self.stream.write("\n")
            self.stream.flush()


def compile_first(command: str, stream: TextIO | None = None) -> None:
    """Build the loop's kernels ahead of time if any is missing, announcing it on
    ``stream`` (stderr) first as ``telehaptic COMMAND: compiling ...``; a failed build is
    said in one line and the work goes on with numba's just-in-time kernels."""
    from telehaptic_mj.experiments.ahead import compile_ahead, kernels_to_compile

    out = stream or sys.stderr
    if not kernels_to_compile():
        return
    print(f"telehaptic {command}: compiling the 1 kHz loop (once after an install, an update "
          "or an edit of its sources; a minute or more)", file=out, flush=True)
    try:
        compile_ahead()
    except Exception as exc:  # noqa: BLE001 - numba's just-in-time kernels still run
        print(f"telehaptic {command}: the ahead-of-time build failed ({type(exc).__name__}: "
              f"{exc}); running with numba's kernels", file=out, flush=True)


LARGE_BYTES = 2e9
"""[B] A run that will hold more than this in memory says so before it starts."""
LARGE_SECONDS = 600.0
"""[s] A run estimated to take longer than this says so before it starts."""
ASSUMED_RATE = 3.0
"""Simulated seconds per wall second of one simulation of one case, for the estimate:
what a 4 s case 3 ran at on a loaded 2-core machine (load average 5); an idle or faster
machine is faster, and a batch of seeds costs less per seed."""


def warn_if_large(command: str, simulated_s: float, runs: int, held_bytes: float,
                  stream: TextIO | None = None) -> bool:
    """Say on ``stream`` (stderr), in one line, that a run is large before it starts:
    ``held_bytes`` [B] of memory, or ``simulated_s`` [s] of simulation for each of ``runs``
    (cases x seeds) at :data:`ASSUMED_RATE` over the limits. Returns whether it did."""
    wall = simulated_s * runs / ASSUMED_RATE
    if held_bytes <= LARGE_BYTES and wall <= LARGE_SECONDS:
        return False
    when = f"{wall / 60:.0f} min" if wall < 5400 else f"{wall / 3600:.1f} h"
    print(f"telehaptic {command}: a large run: about {held_bytes / 1e9:.1f} GB of memory and "
          f"{when} ({runs} simulation{'s' if runs > 1 else ''} of {simulated_s:g} s, at about "
          f"{ASSUMED_RATE:g} simulated s per wall s each); Ctrl-C stops it",
          file=stream or sys.stderr, flush=True)
    return True
