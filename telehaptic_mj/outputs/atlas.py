"""The Z-width atlas: the map of each device's walls, its table and its numbers.

* :func:`atlas_figure` — one panel per device: K on x, B on y, each grid point coloured by
  its class, Colgate & Schenkel's line and the device's render figure drawn;
* :func:`csv_text` — the grid as CSV, one row per point;
* :func:`atlas_json` — the summaries (:func:`telehaptic_mj.studies.zwidth.summary`);
* :func:`caption` — a sentence for the report.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from telehaptic_mj.studies.zwidth import CLASSES, ZWidthResult, boundary, summary

CLASS_COLORS = ("#4f9d5d", "#e0b040", "#c8452c")
"""passive, stable, unstable."""


def _edges(values: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around sorted grid ``values`` (geometric midpoints if ``log``)."""
    v = np.asarray(values, float)
    if v.size == 1:
        half = 0.1 * abs(v[0]) if v[0] != 0 else 0.5
        return np.array([v[0] - half, v[0] + half])
    if log:
        lv = np.log(v)
        mid = 0.5 * (lv[1:] + lv[:-1])
        return np.exp(np.concatenate([[2 * lv[0] - mid[0]], mid, [2 * lv[-1] - mid[-1]]]))
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _log_axis(ks: np.ndarray) -> bool:
    return ks.size > 2 and ks[0] > 0 and np.allclose(np.diff(np.log(ks)), np.log(ks[1] / ks[0]))


def _panel(ax: Any, r: ZWidthResult) -> None:
    s = r.settings
    ks = np.asarray(s.stiffness, float)
    bs = np.asarray(s.damping, float)
    ko, bo = np.argsort(ks), np.argsort(bs)
    grid = r.grid(r.classes)[np.ix_(bo, ko)]
    log = _log_axis(ks[ko])
    cmap = ListedColormap(CLASS_COLORS)
    ax.pcolormesh(_edges(ks[ko], log), _edges(bs[bo], False), grid, cmap=cmap,
                  norm=BoundaryNorm([-0.5, 0.5, 1.5, 2.5], 3), shading="flat")
    if log:
        ax.set_xscale("log")
    # Colgate & Schenkel: b = K T / 2 + |B|, i.e. |B| = b - K T / 2.
    kline = np.linspace(0.0, 2.0 * r.tip_damping / s.period, 200)
    blin = r.tip_damping - 0.5 * s.period * kline
    keep = kline > 0
    ax.plot(kline[keep], blin[keep], color="black", lw=1.6,
            label=r"Colgate & Schenkel: $b = KT/2 + |B|$")
    ax.plot(kline[keep], -blin[keep], color="black", lw=1.6)
    t_d = s.delay_samples * s.period
    if t_d > 0:
        kd = np.linspace(0.0, r.tip_damping / (0.5 * s.period + t_d), 200)
        bd = r.tip_damping - (0.5 * s.period + t_d) * kd
        ax.plot(kd[kd > 0], bd[kd > 0], color="black", lw=1.2, ls="--",
                label=rf"with the delay: $b = K(T/2 + {1e3 * t_d:g}\,$ms$) + |B|$")
        ax.plot(kd[kd > 0], -bd[kd > 0], color="black", lw=1.2, ls="--")
    meas = boundary(r)
    fin = np.isfinite(meas)
    ax.plot(meas[fin], bs[fin], "o", ms=3.5, mfc="white", mec="black", mew=0.8,
            label="measured passive boundary")
    k_render = s.params.max_stiffness
    ax.axvline(k_render, color="#1f5fa8", lw=1.4, ls=":",
               label=f"render figure {k_render / 1000:g} N/mm")
    ax.set_xlim(_edges(ks[ko], log)[[0, -1]])
    ax.set_ylim(_edges(bs[bo], False)[[0, -1]])
    ax.set_xlabel("wall stiffness K [N/m]")
    ax.set_ylabel("wall damping B [N s/m]")
    delay = f"{s.delay_samples} sample{'s' if s.delay_samples != 1 else ''} of delay"
    ax.set_title(f"{s.params.name}: {s.sensing} sensing, {s.rate:g} Hz, {delay}\n"
                 f"b = {r.tip_damping:.3g} N s/m at the tip ({s.push_direction}), "
                 f"hand {s.hand.mass:g} kg, {s.hand.stiffness:g} N/m, "
                 f"{s.hand.damping:g} N s/m", fontsize=9)


def atlas_figure(results: Sequence[ZWidthResult]) -> Figure:
    """One panel per result (device), side by side."""
    n = len(results)
    fig = Figure(figsize=(6.2 * n, 5.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, r in zip(axes, results, strict=True):
        _panel(ax, r)
    handles, labels = axes[0].get_legend_handles_labels()
    handles += [Patch(facecolor=c, label=name) for c, name in zip(CLASS_COLORS, CLASSES,
                                                                     strict=True)]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    return fig


CSV_COLUMNS = ("device", "sensing", "rate_hz", "delay_samples", "k_n_per_m", "b_n_s_per_m",
               "class", "generated_j", "dissipated_j", "absorbed_j", "speed_ratio",
               "min_penetration_m", "max_penetration_m", "stopped", "colgate_k_n_per_m",
               "colgate_delayed_k_n_per_m")


def csv_text(results: Sequence[ZWidthResult]) -> str:
    """Every grid point of every result, one row each (:data:`CSV_COLUMNS`; SI units)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in results:
        s = r.settings
        plain, delayed = r.colgate(), r.colgate(delayed=True)
        for i in range(r.n):
            w.writerow([
                s.params.name, s.sensing, f"{s.rate:g}", s.delay_samples,
                f"{r.stiffness[i]:.6g}", f"{r.damping[i]:.6g}", CLASSES[r.classes[i]],
                f"{r.generated[i]:.6g}", f"{r.dissipated[i]:.6g}", f"{r.absorbed[i]:.6g}",
                f"{r.speed_ratio[i]:.6g}", f"{r.penetration[i, 0]:.6g}",
                f"{r.penetration[i, 1]:.6g}", r.flag_names[r.flags[i]],
                f"{plain[i]:.6g}", f"{delayed[i]:.6g}",
            ])
    return buf.getvalue()


def atlas_json(results: Sequence[ZWidthResult], extra: dict[str, Any] | None = None
               ) -> dict[str, Any]:
    """The summaries by device name, with ``extra`` (timings, load) beside them."""
    out: dict[str, Any] = {"devices": {r.settings.params.name: summary(r) for r in results}}
    out.update(extra or {})
    return out


def _k(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "beyond the grid" if x is not None and x > 0 else "below the grid"
    return f"{x:.0f} N/m"


def caption(results: Sequence[ZWidthResult]) -> str:
    """A sentence per device: b, Colgate's K*, the measured boundary and the ratio."""
    parts = []
    for r in results:
        m = summary(r)
        ratio = m["ratio_to_colgate"]
        rd = m["ratio_to_colgate_delayed"]
        text = (f"{m['device']} ({m['sensing']} sensing): b = {m['tip_damping_n_s_per_m']:.3g} "
                f"N s/m, Colgate's 2b/T = {_k(m['colgate_k_n_per_m'])}, measured boundary at "
                f"B = {m['b_row_n_s_per_m']:g}: {_k(m['measured_k_n_per_m'])}")
        if ratio is not None:
            text += f" (ratio {ratio:.2f}"
            if m["delay_samples"] and rd is not None:
                text += f"; {rd:.2f} of the delay-corrected bound"
            text += ")"
        c = m["counts"]
        text += (f"; {c['passive']} passive, {c['stable']} stable, {c['unstable']} unstable "
                 f"of {m['points']} walls.")
        parts.append(text)
    return " ".join(parts)
