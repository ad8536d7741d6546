"""The networked link's figure: tracking, drift and energy against round-trip delay.

* :func:`figure_link_delay` — one line per coupling, unstable runs marked;
* :func:`write_link_figure` — the figure as PNG and a short markdown page beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from telehaptic_mj.io import atomic_write_bytes
from telehaptic_mj.outputs.figures import png_bytes, styled

COLORS = {"position": "#1f5fa8", "position-force": "#c8452c", "wave": "#2e8b3a",
          "tdpa": "#7a3fa0", "tdpa-ref": "#d08a1c"}


def figure_link_delay(rows: Sequence[dict[str, Any]]) -> Figure:
    """Three panels against round-trip delay [ms]: the tips' RMS tracking error [mm], the
    largest drift from the delayed master [mm], the link's lowest energy [J] (below zero:
    generated); a cross marks an unstable run (watchdog or limit cycle)."""
    fig = Figure(figsize=(10.5, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    panels = (("tracking_rms_mm", "tracking error, RMS [mm]"),
              ("drift_max_mm", "drift from the delayed master, max [mm]"),
              ("energy_min_J", "link energy, lowest [J]"))
    names = list(dict.fromkeys(r["coupling"] for r in rows))
    for ax, (key, label) in zip(axes, panels, strict=True):
        for name in names:
            rs = sorted((r for r in rows if r["coupling"] == name),
                        key=lambda r: r["round_trip_s"])
            x = [1e3 * r["round_trip_s"] for r in rs]
            y = [float("nan") if r[key] is None else r[key] for r in rs]
            color = COLORS.get(name, "0.3")
            ax.plot(x, y, marker="o", markersize=3, color=color, label=name)
            bad = [(xi, yi) for xi, yi, r in zip(x, y, rs, strict=True) if not r["stable"]]
            if bad:
                ax.plot(*zip(*bad, strict=True), linestyle="none", marker="x", markersize=8,
                        color=color)
        ax.set_xlabel("round-trip delay [ms]")
        ax.set_title(label)
        if key == "energy_min_J":
            ax.set_yscale("symlog", linthresh=1e-3)
            ax.axhline(0.0, color="0.35", linestyle="--", linewidth=1.0)
        else:
            ax.set_yscale("log")
    axes[0].legend(title="x: unstable")
    fig.suptitle("Trainer and trainee over a network: case 3's curve, jitter and loss as listed")
    return fig


def write_link_figure(out_dir: str | Path, sweep: dict[str, Any]) -> list[Path]:
    """``link_delay.png`` and ``link.md`` in ``out_dir`` from a ``telehaptic link sweep``
    JSON (its ``rows``)."""
    out = Path(out_dir)
    rows = sweep["rows"]
    with styled():
        png = atomic_write_bytes(out / "link_delay.png", png_bytes(figure_link_delay(rows)))
    r0 = rows[0]
    lines = [
        "# The networked link against delay", "",
        "![link against delay](link_delay.png)", "",
        f"Lockstep runs of {sweep.get('duration_s', '?')} s, seed {sweep.get('seed', '?')}, "
        f"slave compensation {sweep.get('compensation', '?')}; each direction delayed by half "
        f"the round trip, +-{100 * r0['jitter']:g} % uniform jitter, {100 * r0['loss']:g} % "
        f"loss in bursts of {r0['burst']:g} packets, a jitter buffer at the longest one-way "
        "delay. From `telehaptic link sweep`.", "",
        "| coupling | first unstable round trip |", "|---|---|",
    ]
    for name, d in sweep.get("first_unstable_round_trip_s", {}).items():
        lines.append(f"| {name} | {'none' if d is None else f'{1e3 * d:g} ms'} |")
    md = atomic_write_bytes(out / "link.md", ("\n".join(lines) + "\n").encode())
    return [png, md]
