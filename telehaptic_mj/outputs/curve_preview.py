"""A lesson's curves drawn as the trainee meets them: to scale, seen from the user.

:func:`preview_figure` draws each curve's primitives in the plane facing the user (x right,
y up, in mm): a sphere as a disc of its radius, a torus as the ring it shows from the
front (outer radius R + r, hole R - r); the tip's ride line; the pen tip (its radius) at
the start of the first curve; and the region of that plane both devices reach inside
their joint limits (closed-form IK, FK round trip), so the picture says whether the graph
fits the workspace. :func:`write_preview` writes it as PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Annulus, Circle, Patch

from telehaptic_mj.devices.closedform import fk, ik
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.devices.params import PHANTOM_15, PHANTOM_DESKTOP
from telehaptic_mj.io import atomic_write_bytes
from telehaptic_mj.world.curves import Curve

PREVIEW_DPI = 200
REACH_GRID = 0.002
"""[m] Grid spacing of the reachable-region map."""
REACH_TOL = 1e-6
"""[m] IK -> FK round-trip error above which a grid point is out of reach (the curve
check's tolerance)."""
_COLOURS = ("#2a9d4b", "#7a7a7a", "#7a7a7a", "#9467bd", "#8c564b")


def reachable(points: np.ndarray) -> np.ndarray:
    """Whether both devices reach each point (n, 3) [m] inside their joint limits, (n,)."""
    ok = np.ones(len(points), dtype=bool)
    for dev in (PHANTOM_15, PHANTOM_DESKTOP):
        theta = ik(dev, points)
        ok &= (np.linalg.norm(fk(dev, theta) - points, axis=1) < REACH_TOL) & dev.in_limits(theta)
    return ok


def preview_figure(curves: Sequence[Curve]) -> Figure:
    """The figure: ``curves[0]`` is the graph (green), the others (its axes) grey."""
    first = curves[0]
    ride_all = [c.ride_point_at(np.linspace(0.0, c.length, 400)) for c in curves]
    lo = np.min([r.min(axis=0) for r in ride_all], axis=0)
    hi = np.max([r.max(axis=0) for r in ride_all], axis=0)
    margin = 0.06  # [m] enough to show the edge of the reachable region round a graph
    x = np.arange(lo[0] - margin, hi[0] + margin + REACH_GRID, REACH_GRID)
    y = np.arange(lo[1] - margin, hi[1] + margin + REACH_GRID, REACH_GRID)
    gx, gy = np.meshgrid(x, y)
    plane = first.start_point()[2]  # the plane the tip rides on
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, plane)])
    ok = reachable(pts).reshape(gx.shape)

    fig = Figure(figsize=(7.0, 4.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.contourf(1e3 * gx, 1e3 * gy, ok.astype(float), levels=[0.5, 1.5], colors=["#e8f1fb"])
    ax.contour(1e3 * gx, 1e3 * gy, ok.astype(float), levels=[0.5], colors=["#6b8fb8"],
               linewidths=0.8)
    handles = [Patch(facecolor="#e8f1fb", edgecolor="#6b8fb8",
                     label="both devices reach (at the ride plane)")]
    for k, (c, ride) in enumerate(zip(curves, ride_all, strict=True)):
        colour = _COLOURS[min(k, len(_COLOURS) - 1)]
        centres = 1e3 * c.centres
        if c.primitive == "sphere":
            patches = [Circle((p[0], p[1]), 1e3 * c.radius) for p in centres]
        else:
            outer, inner = 1e3 * (c.major_radius + c.minor_radius), 1e3 * (c.major_radius
                                                                          - c.minor_radius)
            patches = [Annulus((p[0], p[1]), outer, outer - inner) for p in centres]
        ax.add_collection(PatchCollection(patches, facecolor=colour, edgecolor="white",
                                          linewidth=0.3, alpha=0.55 if k else 0.75))
        ax.plot(1e3 * ride[:, 0], 1e3 * ride[:, 1], color="black", linewidth=0.6)
        kind = "spheres" if c.primitive == "sphere" else "rings"
        handles.append(Patch(facecolor=colour, alpha=0.7,
                             label=f"{c.name}: {c.count} {kind}, {1e3 * c.length:.0f} mm"))
    start = 1e3 * first.start_point()
    ax.add_patch(Circle((start[0], start[1]), 1e3 * TIP_RADIUS, facecolor="none",
                        edgecolor="#d62728", linewidth=1.2))
    handles.append(Patch(facecolor="none", edgecolor="#d62728",
                         label=f"pen tip at the start ({2e3 * TIP_RADIUS:.0f} mm)"))
    ax.set_aspect("equal")
    ax.set_xlim(1e3 * x[0], 1e3 * x[-1])
    ax.set_ylim(1e3 * y[0], 1e3 * y[-1])
    ax.set_xlabel("x, to the user's right [mm]")
    ax.set_ylabel("y, up [mm]")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7,
              frameon=False)
    fig.subplots_adjust(left=0.1, right=0.62, bottom=0.12, top=0.95)
    return fig


def write_preview(path: str | Path, curves: Sequence[Curve]) -> None:
    """Write :func:`preview_figure` of ``curves`` to ``path`` as PNG at 200 dpi."""
    import io

    buf = io.BytesIO()
    preview_figure(curves).savefig(buf, format="png", dpi=PREVIEW_DPI)
    atomic_write_bytes(Path(path), buf.getvalue())
