"""Numbers as text, for the printed tables and report.md.

* :func:`number` — a value through a format spec, a placeholder when it is missing;
* :func:`percent` — a fraction [1] as a percentage;
* :func:`shorter_or_longer` — a time reduction [%] in words.
"""

from __future__ import annotations

import math


def number(x: float | None, spec: str, scale: float = 1.0, missing: str = "n/a") -> str:
    """``scale * x`` formatted with ``spec``; ``missing``, right-aligned to the spec's
    width, when ``x`` is None or not finite (a failed run's metrics)."""
    if x is None or not math.isfinite(x):
        return missing.rjust(len(format(0.0, spec)))
    return format(scale * x, spec)


def percent(x: float | None, spec: str = ".3g", missing: str = "n/a") -> str:
    """The fraction ``x`` [1] in percent, formatted with ``spec`` (no % sign)."""
    return number(x, spec, 100.0, missing)


def shorter_or_longer(red: float) -> str:
    """A time reduction [%] in words: "12 % shorter", "3 % longer", or "the same" (below
    0.5 %, which a whole percent cannot show)."""
    if abs(red) < 0.5:
        return "the same"
    return f"{abs(red):.0f} % {'shorter' if red > 0 else 'longer'}"
