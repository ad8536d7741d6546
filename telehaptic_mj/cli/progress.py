"""A progress bar on stderr for long work (quiet when disabled or not a terminal)."""

from __future__ import annotations

import sys
import time


class Progress:
    """``update(label, done, total)`` redraws one line at most 10 times a second."""

    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.stream = stream or sys.stderr
        # Redrawing a line only makes sense on a terminal; a log file gets nothing.
        self.enabled = enabled and getattr(self.stream, "isatty", lambda: False)()
        self._last = 0.0
        self._label = ""
        self._drawn = False

    def update(self, label: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if done < total and now - self._last < 0.1 and label == self._label:
            return
        self._last = now
        self._label = label
        frac = done / total if total else 1.0
        width = 30
        fill = int(round(frac * width))
        self.stream.write(f"\r{label:<8} [{'#' * fill}{'.' * (width - fill)}] {100 * frac:5.1f}%")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
