"""Making curve files for a lesson: a line graph from a function or from data.

* :func:`compile_expression` (:mod:`telehaptic_mj.world.formula`, re-exported) — a safe
  evaluator of ``y = f(x)`` text as people write it (``x^2`` is a power, ``y =`` optional);
* :func:`sample_function`, :func:`resample_by_arc_length` — a formula sampled finely, then
  its line resampled at equal arc length, so a steep or fast graph keeps its shape;
* :func:`read_csv_points` — x, y columns from a CSV file, every problem one line naming
  the file and the line;
* :func:`fit_points`, :func:`scale_points` — data units to metres in the workspace;
* :func:`graph_curve` — graph points (x, y) [m] to a curve file's data (spheres or a
  tube whose tip ride line is the graph), checked by
  :func:`telehaptic_mj.world.curve_files.curve_from_dict` exactly as ``load_curve`` checks
  a file, plus the primitives' spacing;
* :func:`check_followable`, :func:`graph_warnings` — a line whose strokes come closer than
  its bumps' width is refused, and a nearly flat or too finely bent line is warned about, in
  the teacher's words;
* :func:`axis_curves` — the tactile x and y axes (optionally dotted at the tick marks)
  as separate, lower sphere curves, one file each.

The graph lies in a vertical plane facing the user (the built-in curves' layout): the tip
rides on the plane z = ``plane_z``; spheres sit behind it so their tops carry the tip there.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.errors import CurveFileError, InputError
from telehaptic_mj.world.curve_files import MAX_CONTROL_POINTS, MIN_CONTROL_POINTS, curve_from_dict
from telehaptic_mj.world.curves import Curve

# Re-exported: the evaluator is part of making a lesson's curve.
from telehaptic_mj.world.formula import FUNCTIONS as FUNCTIONS
from telehaptic_mj.world.formula import ExpressionError as ExpressionError
from telehaptic_mj.world.formula import compile_expression as compile_expression
from telehaptic_mj.world.formula import normalise_formula as normalise_formula

CONTROL_STEP = 0.0025
"""[m] Arc length between the control points resampled from a function: the cubic spline
then stays within ~1e-7 m of a smooth graph of the workspace's size (the round-trip test)."""
FINE_SAMPLES = 20001
"""Samples of a formula over its x range before the arc-length resampling (6 um apart on
a 120 mm range): fine enough to follow any graph whose bumps could be felt apart."""
FLAT_HEIGHT = 0.010
"""[m] A graph whose height (max - min of y) is below this feels nearly flat: about one
8 mm bump plus the pen tip's 4 mm radius of play."""
SPHERE_RADIUS = 0.004
"""[m] Default sphere radius (the built-in curves' 8 mm bumps)."""
SPHERE_SPACING = 0.0041
"""[m] Default sphere spacing (the built-ins': a continuous raised line, 0.27 mm dips)."""
TORUS_MAJOR = TIP_RADIUS + 0.0003 + 0.002
"""[m] Default tube ring radius: the 4 mm tip, 0.3 mm clearance, a 2 mm wall."""
TORUS_MINOR = 0.002
TORUS_SPACING = 0.0026
"""[m] Default ring spacing: neighbouring 4 mm thick walls overlap (closed wall)."""
FIT_WIDTH = 0.12
FIT_HEIGHT = 0.06
"""[m] The box ``--fit`` maps the data into, centred on the origin (the built-in sine's
size: inside both devices' reach with margin)."""
AXIS_RADIUS = 0.0015
"""[m] Sphere radius of the tactile axes: 3 mm bumps, finer than the graph's 8 mm."""
AXIS_DROP = 0.003
"""[m] How much lower than the graph the axes' tops are (the tip rides on the axes
3 mm behind the graph's ride plane): the student feels the graph stand out of them."""
AXIS_SPACING = 0.0028
"""[m] Spacing of a continuous axis's spheres (< their 3 mm diameter: no gap)."""


def sample_function(
    text: str, x_range: tuple[float, float], n: int = FINE_SAMPLES
) -> np.ndarray:
    """Graph points (n, 2) of ``y = text`` at ``n`` equally spaced ``x`` over ``x_range``,
    in the graph's own units (the caller fits or scales them; then
    :func:`resample_by_arc_length` makes the control points).

    Raises :class:`ExpressionError` if the range is empty or the function is not finite
    (or not real) somewhere on it.
    """
    f = compile_expression(text)
    a, b = (float(v) for v in x_range)
    if not (math.isfinite(a) and math.isfinite(b) and b > a):
        raise ExpressionError(text, f"x range {a:g}:{b:g} must have its start below its end")
    x = np.linspace(a, b, max(int(n), MIN_CONTROL_POINTS))
    y = f(x)
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        raise ExpressionError(text, f"is not finite at x = {x[bad[0]]:g}")
    return np.stack([x, y], axis=1)


def resample_by_arc_length(points: np.ndarray, step: float = CONTROL_STEP,
                           source: str = "<authoring>") -> np.ndarray:
    """Control points (m, 2) [m] every ~``step`` [m] of arc length along the polyline
    ``points`` (n, 2) [m], its first and last points kept.

    Equal arc length, not equal x: a graph that rises steeply or swings fast gets as many
    control points on its strokes as on its gentle parts, so the spline through them
    follows the line instead of cutting across its swings (a 10 mm wave sampled every
    2.5 mm of x is a zig-zag). Raises :class:`CurveFileError` if the line is so long that
    more than ``MAX_CONTROL_POINTS`` would be needed.
    """
    p = np.asarray(points, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    length = float(s[-1])
    m = max(MIN_CONTROL_POINTS, int(math.ceil(length / step)) + 1)
    if m > MAX_CONTROL_POINTS:
        raise CurveFileError(
            source, "path",
            f"the graph's line is {1e3 * length:.0f} mm long: it swings up and down far too "
            "often to be felt; make it gentler (fewer waves, a wider --x range or a lower graph)",
        )
    keep = np.concatenate([[True], np.diff(s) > 0])  # drop repeated points (flat x steps)
    p, s = p[keep], s[keep]
    t = np.linspace(0.0, length, m)
    return np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])


# --- data files ---------------------------------------------------------------------------


def read_csv_points(path: str | Path, warnings: list[str] | None = None) -> np.ndarray:
    """x, y rows (n, 2) in data units from a CSV file.

    The first two columns are read; a first row that is not numbers is a header; blank
    lines are skipped; x must increase strictly (a line graph is a function of x). Raises
    :class:`InputError` naming the file and the line; a file whose one column holds ';'
    or tabs gets the hint that its columns are not separated by commas. Columns beyond
    the second are named in a line appended to ``warnings``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a CSV file") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None
    rows: list[tuple[float, float]] = []
    try:
        lines = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise InputError(f"{path}: not CSV ({exc})") from None
    extra_noted = False
    for lineno, cells in enumerate(lines, start=1):
        cells = [c.strip() for c in cells]
        if not any(cells):
            continue
        if len(cells) < 2:
            sep = next((name for ch, name in ((";", "';'"), ("\t", "tabs")) if ch in cells[0]),
                       None)
            hint = (f" (the columns look separated by {sep}: separate them with commas, e.g. "
                    "save as 'CSV (comma delimited)')" if sep else "")
            raise InputError(
                f"{path}: line {lineno}: needs two columns x, y, got {len(cells)}{hint}")
        if len(cells) > 2 and warnings is not None and not extra_noted:
            extra_noted = True
            names = ", ".join(repr(c) for c in cells[2:5]) + (", ..." if len(cells) > 5 else "")
            warnings.append(f"{path}: only the first two columns (x, y) are read; "
                            f"{len(cells) - 2} more ignored, from line {lineno}: {names}")
        try:
            x, y = float(cells[0]), float(cells[1])
        except ValueError:
            if not rows and lineno == next(i for i, c in enumerate(lines, 1) if any(c)):
                continue  # the header
            raise InputError(
                f"{path}: line {lineno}: {cells[0]!r}, {cells[1]!r} are not two numbers"
            ) from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"{path}: line {lineno}: x and y must be finite")
        if rows and not x > rows[-1][0]:
            raise InputError(
                f"{path}: line {lineno}: x = {x:g} does not increase (previous {rows[-1][0]:g}); "
                "sort the rows by x"
            )
        rows.append((x, y))
        if len(rows) > MAX_CONTROL_POINTS:
            raise InputError(f"{path}: more than {MAX_CONTROL_POINTS} points")
    if len(rows) < MIN_CONTROL_POINTS:
        raise InputError(f"{path}: needs at least {MIN_CONTROL_POINTS} points, got {len(rows)}")
    return np.array(rows)


def scale_points(points: np.ndarray, scale: float, offset: tuple[float, float] = (0.0, 0.0)
                 ) -> np.ndarray:
    """Data (n, 2) to metres: ``scale`` [m per data unit] times the data, plus ``offset`` [m]."""
    return np.asarray(points, dtype=float) * scale + np.asarray(offset, dtype=float)


def fit_points(points: np.ndarray, width: float = FIT_WIDTH, height: float = FIT_HEIGHT
               ) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """Data (n, 2) mapped into a box ``width`` x ``height`` [m] centred on the origin.

    x and y are scaled separately (as a plot's axes are); a flat graph stays on y = 0.
    Returns the points [m] and the map (k, 2) data -> metres (for the axes).
    """
    p = np.asarray(points, dtype=float)
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = hi - lo
    mid = 0.5 * (lo + hi)
    k = np.array([width / span[0], height / span[1] if span[1] > 0 else 0.0])

    def to_m(q: np.ndarray) -> np.ndarray:
        return (np.asarray(q, dtype=float) - mid) * k

    return to_m(p), to_m


# --- curve data ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Primitives:
    """What the graph is made of. Lengths in [m]."""

    primitive: str = "sphere"
    radius: float = SPHERE_RADIUS
    major_radius: float = TORUS_MAJOR
    minor_radius: float = TORUS_MINOR
    spacing: float | None = None
    """Arc length between neighbouring primitives; None: the default for the primitive."""

    def default_spacing(self) -> float:
        return SPHERE_SPACING if self.primitive == "sphere" else TORUS_SPACING


def _path_length(points3: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points3, axis=0), axis=1).sum())


def graph_curve(
    graph: np.ndarray,
    name: str,
    prim: Primitives = Primitives(),
    plane_z: float = 0.0,
    description: str = "",
    source: str = "<authoring>",
) -> tuple[dict[str, Any], Curve]:
    """The curve-file data and the checked curve of a line graph.

    ``graph`` (n, 2) [m]: the points (x, y) the tip's centre should ride through, on the
    plane z = ``plane_z``. Spheres sit radius + tip radius behind that plane (touch normal
    +z) so the tip riding on their tops traces the graph; a tube's path is the graph
    itself. The count places primitives every ``spacing`` or closer (equal arc length).
    Checked exactly as ``load_curve`` checks a file (same one-line
    :class:`CurveFileError`, named after ``source``), the spacing must leave no gap (at
    most a sphere's diameter, or a torus's wall thickness 2 r), and the line must pass
    :func:`check_followable` first, so a graph too fast for its bumps gets that reason
    rather than a consequence of it (a tube's pinched start).
    """
    g = np.asarray(graph, dtype=float)
    spacing = prim.default_spacing() if prim.spacing is None else float(prim.spacing)
    if prim.primitive == "sphere":
        gap_limit, what = 2.0 * prim.radius, "the spheres' diameter"
        size = {"radius": prim.radius}
        depth = prim.radius + TIP_RADIUS
    elif prim.primitive == "torus":
        gap_limit, what = 2.0 * prim.minor_radius, "the tori's wall thickness 2 r"
        size = {"major_radius": prim.major_radius, "minor_radius": prim.minor_radius}
        depth = 0.0
    else:
        raise CurveFileError(source, "primitive", f"unknown primitive {prim.primitive!r}")
    if not (math.isfinite(spacing) and spacing > 0):
        raise CurveFileError(source, "count", f"spacing must be > 0, got {spacing:g} m")
    if spacing > gap_limit:
        raise CurveFileError(
            source, "count",
            f"spacing {1e3 * spacing:.3g} mm exceeds {what} {1e3 * gap_limit:.3g} mm: the line "
            "would have gaps",
        )
    check_followable(g, bump_radius(prim), prim.primitive, source)
    points3 = np.column_stack([g[:, 0], g[:, 1], np.full(len(g), plane_z - depth)])
    count = int(math.ceil(_path_length(points3) / spacing)) + 1
    data: dict[str, Any] = {
        "name": name,
        "description": description,
        "primitive": prim.primitive,
        "count": count,
        "size": size,
        "touch_normal": [0.0, 0.0, 1.0],
        "path": [[round(float(v), 9) for v in p] for p in points3],
    }
    curve = curve_from_dict(data, source=source)
    if curve.spacing > gap_limit:  # the arc is longer than the chords' sum
        raise CurveFileError(
            source, "count", f"spacing {1e3 * curve.spacing:.3g} mm exceeds {what}"
        )
    return data, curve


def bump_radius(prim: Primitives) -> float:
    """[m] How far a primitive reaches from the line: a sphere's radius, a torus's outer
    radius R + r (the tube's half width)."""
    if prim.primitive == "torus":
        return prim.major_radius + prim.minor_radius
    return prim.radius


FOLLOW_SAMPLES = 2000
"""At most this many points of the line are compared pairwise (a 32 MB distance matrix)."""


def check_followable(graph: np.ndarray, reach: float, primitive: str = "sphere",
                     source: str = "<authoring>") -> None:
    """Refuse a line (n, 2) [m] whose strokes come closer than its primitives' width.

    Two points of the line more than pi * ``reach`` apart along it (more than half a turn
    round a bump) and less than 2 * ``reach`` apart in space carry bumps (or rings) that
    touch: the trainee cannot feel the two strokes apart, and a tube's rings would cut into
    each other. A line bent no tighter than ``reach`` never triggers it (a half circle of
    radius ``reach`` has its ends exactly 2 * ``reach`` apart). Raises
    :class:`CurveFileError` (field ``path``) in the teacher's words, naming where.
    """
    g = np.asarray(graph, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(g, axis=0), axis=1))])
    length = float(s[-1])
    if length <= 0.0:
        return
    n = int(min(FOLLOW_SAMPLES, max(MIN_CONTROL_POINTS, math.ceil(length / 5e-4) + 1)))
    t = np.linspace(0.0, length, n)
    p = np.column_stack([np.interp(t, s, g[:, 0]), np.interp(t, s, g[:, 1])])
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    apart = np.abs(t[:, None] - t[None, :]) > math.pi * reach
    close = apart & (d < 2.0 * reach)
    if not close.any():
        return
    i = int(np.flatnonzero(close.any(axis=1))[0])  # the first place from the start
    j = int(np.argmin(np.where(close[i], d[i], np.inf)))
    what = ("bumps" if primitive == "sphere" else "rings")
    width = ("bumps" if primitive == "sphere" else "tube")
    consequence = ("a trainee would feel the bumps of two strokes as one" if primitive == "sphere"
                   else "the rings of two strokes would cut into each other")
    raise CurveFileError(
        source, "path",
        f"the line comes back within {1e3 * d[i, j]:.1f} mm of itself near x = "
        f"{round(1e3 * p[i, 0])} mm: its strokes are closer than its {1e3 * 2 * reach:.0f} mm "
        f"{width}, so {consequence}; make the graph gentler (fewer waves, a wider x range "
        f"or a lower graph){'' if what == 'bumps' else ' or use bumps'}",
    )


def graph_warnings(curve: Curve, tip_radius: float = TIP_RADIUS) -> list[str]:
    """What a teacher should know about a graph that is made but may not read well, one
    line each: nearly flat (its height, the spread of the ride line across the plane's
    vertical y, below :data:`FLAT_HEIGHT`), or, for spheres, bent tighter than a bump's
    radius somewhere (a corner is felt there, not the bend's shape). The bend radius is
    the ride line's: arc length over turning angle between points 0.5 mm apart."""
    out: list[str] = []
    s = np.linspace(0.0, curve.length, max(8, int(math.ceil(curve.length / 5e-4)) + 1))
    ride = curve.ride_point_at(s, tip_radius)
    height = float(np.ptp(ride[:, 1]))
    width = float(np.ptp(ride[:, 0]))
    if height < FLAT_HEIGHT:
        out.append(
            f"the graph is only {1e3 * height:.1f} mm high over its {1e3 * width:.0f} mm: a "
            f"trainee feels it as nearly flat (fit it into the workspace with --fit, or give "
            f"a larger --scale)"
        )
    if curve.primitive == "sphere":
        seg = np.diff(ride, axis=0)
        h = np.linalg.norm(seg, axis=1)
        u = seg / h[:, None]
        turn = np.arccos(np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0))
        with np.errstate(divide="ignore"):
            bend = np.where(turn > 0, 0.5 * (h[:-1] + h[1:]) / turn, np.inf)
        k = int(np.argmin(bend))
        if bend[k] < curve.radius:
            out.append(
                f"the line bends tighter than its {1e3 * curve.radius:.0f} mm bumps near x = "
                f"{round(1e3 * ride[k + 1, 0])} mm (bend radius {1e3 * bend[k]:.1f} mm): a trainee "
                "feels a corner there, not the bend's shape"
            )
    return out


def axis_curves(
    x_span: tuple[float, float],
    y_span: tuple[float, float],
    origin: tuple[float, float],
    name: str,
    ticks: tuple[float, float] | None = None,
    plane_z: float = 0.0,
    source: str = "<authoring>",
) -> dict[str, tuple[dict[str, Any], Curve]]:
    """The tactile x and y axes as two sphere curves, ``{"xaxis": ..., "yaxis": ...}``.

    Each axis is a straight line of small spheres (:data:`AXIS_RADIUS`) through the
    graph's ``origin`` (x0, y0) [m], spanning ``x_span`` / ``y_span`` [m], its tops
    :data:`AXIS_DROP` lower than the graph's ride plane. Without ``ticks`` the spheres
    touch (a continuous line); with ``ticks`` (dx, dy) [m] there is one sphere per tick
    mark, the spans widened to whole ticks from the origin: a dotted axis whose dots are
    the ticks, one of them on the origin. The file format holds one curve, so each axis
    is its own file; they are checked like any curve file.
    """
    out: dict[str, tuple[dict[str, Any], Curve]] = {}
    z = plane_z - AXIS_DROP - AXIS_RADIUS - TIP_RADIUS
    for k, key in enumerate(("xaxis", "yaxis")):
        lo, hi = (x_span, y_span)[k]
        o = origin[k]
        if ticks is not None:
            step = float(ticks[k])
            if not (math.isfinite(step) and step > 0):
                raise CurveFileError(source, "ticks", f"tick step must be > 0, got {step:g} m")
            lo = o + math.floor((lo - o) / step + 1e-9) * step
            hi = o + math.ceil((hi - o) / step - 1e-9) * step
            count = int(round((hi - lo) / step)) + 1
        else:
            count = int(math.ceil((hi - lo) / AXIS_SPACING)) + 1
        if count < 2 or not hi > lo:
            raise CurveFileError(source, "path", f"the {key} has no length")
        t = np.linspace(lo, hi, MIN_CONTROL_POINTS)
        pts = np.zeros((MIN_CONTROL_POINTS, 3))
        pts[:, k] = t
        pts[:, 1 - k] = origin[1 - k]
        pts[:, 2] = z
        data = {
            "name": f"{name}_{key}",
            "description": f"tactile {'x' if k == 0 else 'y'} axis of {name}"
            + (f", one bump per tick every {1e3 * ticks[k]:.4g} mm" if ticks else ""),
            "primitive": "sphere",
            "count": count,
            "size": {"radius": AXIS_RADIUS},
            "touch_normal": [0.0, 0.0, 1.0],
            "path": [[round(float(v), 9) for v in p] for p in pts],
            **({"dotted": True} if ticks is not None else {}),
        }
        out[key] = (data, curve_from_dict(data, source=f"{source} ({key})"))
    return out
