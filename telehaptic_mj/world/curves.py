"""Curves of haptic objects: a spline path with spheres or tori placed along it.

* :class:`Curve` — the path (the cubic spline through the control points over cumulative
  chord length, not-a-knot ends: no artificial straightening at the ends, a cubic path
  reproduced exactly) and its primitives at equal *arc length* along it (Gauss-Legendre
  arc length, Newton inversion); points, tangents, the ride line, penetration;
* :func:`torus_ring`, :func:`torus_sdf`, :func:`torus_ring_deviation` — a torus as a ring
  of capsules (:data:`TORUS_SEGMENTS`), and how far that ring is from the torus;
* :func:`quat_z_to`, :func:`quat_to_mat` — the primitives' orientations.

Spheres are bumps the tip rides on, on the side ``touch_normal`` points to; tori are
threaded on the path with their axis along the tangent, so the tip passes through their
holes and their inner walls hold it: a tube. Files: :mod:`telehaptic_mj.world.curve_files`;
MJCF: :mod:`telehaptic_mj.world.curve_geoms`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.world.spline import cubic_spline_coefficients

PRIMITIVES = ("sphere", "torus")
SIZE_FIELDS: dict[str, tuple[str, ...]] = {
    "sphere": ("radius",),
    "torus": ("major_radius", "minor_radius"),
}
TORUS_SEGMENTS = 12
"""Capsules per torus, chosen by ``scripts/measure_torus.py`` (``assets/curves/README.md``).
The chords of a regular N-gon, inscribed so the deviation is split evenly inward and
outward (:func:`torus_ring`), keep the capsule ring's surface within
R (1 - cos(pi/N)) / (1 + cos(pi/N)) of the torus: 0.156 mm for R = 9 mm, N = 12. More
capsules are more exact but more of them touch the tip at once (a 4 mm tip in a 7 mm hole
overlaps a wide arc of the ring), so the wall gets stiffer than one exact torus contact:
about 2.1x with N = 12, nearly independent of depth; 2.4x rising with depth with N = 16,
3.1x with N = 24. N = 12 is also the cheapest of the three."""

# Gauss-Legendre rule for arc length; each spline interval is split in _SUBDIV pieces, so a
# piece sees a nearly polynomial |c'(t)| and the rule is exact to ~1e-15 relative.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(10)
_SUBDIV = 8
_NEWTON_STEPS = 4
_CHUNK = 8192
"""Arc lengths inverted per batch of work arrays: the Gauss-Legendre and Newton temporaries
are ~1.7 kB a point, so a long run's million points go in pieces (each point's result
does not depend on which others share its piece)."""
"""From the linear guess on a sub-piece (relative error ~1e-3), quadratic convergence
reaches rounding in 3 steps; 4 for margin."""


@dataclass(frozen=True, eq=False)
class Curve:
    """A path and the primitives along it. Lengths in [m], world frame.

    Build one with :func:`load_curve`, :func:`curve_from_dict` or :func:`builtin_curve`
    (which validate it); constructing it directly does not validate.
    """

    name: str
    description: str
    primitive: str
    """``"sphere"`` or ``"torus"``."""
    count: int
    """Number of primitives, placed at equal arc length from the path's start to its end."""
    radius: float | None
    """Sphere radius [m] (None for tori)."""
    major_radius: float | None
    """Torus ring radius, axis to tube centre [m] (None for spheres)."""
    minor_radius: float | None
    """Torus tube radius [m] (None for spheres)."""
    control_points: np.ndarray
    """Shape (n, 3) [m]: the spline passes through every one, in order."""
    touch_normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    """Shape (3,), unit: from the curve toward the side where the tip rides (spheres)."""
    source: str = "<dict>"
    """Where the curve came from (a file path), for messages."""
    _knots: np.ndarray = field(init=False, repr=False)
    _coef: np.ndarray = field(init=False, repr=False)
    _t_table: np.ndarray = field(init=False, repr=False)
    _s_table: np.ndarray = field(init=False, repr=False)
    _centres: np.ndarray = field(init=False, repr=False)
    _tangents: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        pts = np.array(self.control_points, dtype=float)
        normal = np.array(self.touch_normal, dtype=float)
        normal = normal / np.linalg.norm(normal)
        chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        u = np.concatenate([[0.0], np.cumsum(chord)])
        # The piecewise-cubic coefficients, (4, n - 1, 3) highest power first.
        coef = np.ascontiguousarray(cubic_spline_coefficients(u, pts))
        object.__setattr__(self, "_knots", u)
        object.__setattr__(self, "_coef", coef)
        # Arc-length table at _SUBDIV sub-knots per spline interval.
        t_table = np.concatenate(
            [np.linspace(a, b, _SUBDIV, endpoint=False) for a, b in zip(u[:-1], u[1:], strict=True)]
            + [u[-1:]]
        )
        interval = np.arange(len(t_table) - 1) // _SUBDIV
        s_table = np.concatenate(
            [[0.0], np.cumsum(self._length_between(t_table[:-1], t_table[1:], interval))]
        )
        for name, value in (
            ("control_points", pts),
            ("touch_normal", normal),
            ("_t_table", t_table),
            ("_s_table", s_table),
        ):
            object.__setattr__(self, name, value)
        s = np.linspace(0.0, self.length, self.count) if self.count > 1 else np.zeros(1)
        t, i = self._t_of_s(s)
        centres = self._eval(t, i, 0)
        d = self._eval(t, i, 1)
        tangents = d / np.linalg.norm(d, axis=1, keepdims=True)
        for arr in (pts, normal, u, coef, t_table, s_table, centres, tangents):
            arr.flags.writeable = False
        object.__setattr__(self, "_centres", centres)
        object.__setattr__(self, "_tangents", tangents)

    # --- the path -------------------------------------------------------------------------

    @property
    def length(self) -> float:
        """Arc length of the path [m]."""
        return float(self._s_table[-1])

    @property
    def centres(self) -> np.ndarray:
        """Primitive centres, shape (count, 3) [m], at equal arc length (read-only)."""
        return self._centres

    @property
    def tangents(self) -> np.ndarray:
        """Unit path tangents at the centres, shape (count, 3) (read-only)."""
        return self._tangents

    @property
    def control_arc_lengths(self) -> np.ndarray:
        """Arc lengths [m] at which the path passes its control points, shape (n,)."""
        return np.interp(self._knots, self._t_table, self._s_table)

    @property
    def spacing(self) -> float:
        """Arc length between neighbouring primitives [m] (0 for a single one)."""
        return self.length / (self.count - 1) if self.count > 1 else 0.0

    @property
    def size(self) -> dict[str, float]:
        """The size fields as in the file, [m]."""
        if self.primitive == "sphere":
            return {"radius": float(self.radius)}
        return {"major_radius": float(self.major_radius), "minor_radius": float(self.minor_radius)}

    def point_at(self, s: npt.ArrayLike) -> np.ndarray:
        """Path points at arc lengths ``s`` in [0, length] [m]; shape s.shape + (3,).

        A vectorised Newton solve: ~0.1-0.2 ms per call, ~8 ms per 1000 points. Not for a
        1 kHz loop: sample the whole run once (``point_at`` on an array) and index it.
        """
        s = np.asarray(s, dtype=float)
        return self._in_chunks(s, True, False)[0].reshape(s.shape + (3,))

    def _in_chunks(self, s: np.ndarray, point: bool, tangent: bool) -> list[np.ndarray]:
        """Points and/or unit tangents (k, 3) at arc lengths ``s`` (any shape, k entries),
        inverted :data:`_CHUNK` at a time."""
        flat = s.ravel()
        out = [np.empty((flat.shape[0], 3)) for flag in (point, tangent) if flag]
        for a in range(0, flat.shape[0], _CHUNK):
            t, i = self._t_of_s(flat[a : a + _CHUNK])
            k = 0
            if point:
                out[0][a : a + _CHUNK] = self._eval(t, i, 0)
                k = 1
            if tangent:
                d = self._eval(t, i, 1)
                out[k][a : a + _CHUNK] = d / np.linalg.norm(d, axis=1, keepdims=True)
        return out

    def tangent_at(self, s: npt.ArrayLike) -> np.ndarray:
        """Unit tangents at arc lengths ``s`` [m]; shape s.shape + (3,)."""
        s = np.asarray(s, dtype=float)
        return self._in_chunks(s, False, True)[0].reshape(s.shape + (3,))

    def point_and_tangent_at(self, s: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`point_at` and :meth:`tangent_at` with one arc-length inversion."""
        s = np.asarray(s, dtype=float)
        pts, tan = self._in_chunks(s, True, True)
        return pts.reshape(s.shape + (3,)), tan.reshape(s.shape + (3,))

    def sample(self, n: int) -> np.ndarray:
        """``n`` path points at equal arc length from start to end, shape (n, 3) [m]."""
        if n < 1:
            raise ValueError(f"sample needs n >= 1, got {n}")
        return self.point_at(np.linspace(0.0, self.length, n) if n > 1 else np.zeros(1))

    def ride_offset(self, tip_radius: float = TIP_RADIUS) -> float:
        """Distance [m] from the path, along ``touch_normal``, to where a tip rides.

        A tip of ``tip_radius`` [m] resting on top of a sphere rides radius + tip_radius
        above its centre; in a tube of tori it rides on the path itself (0).
        """
        if self.primitive == "sphere":
            return float(self.radius) + float(tip_radius)
        return 0.0

    def ride_point_at(self, s: npt.ArrayLike, tip_radius: float = TIP_RADIUS) -> np.ndarray:
        """Where the tip's centre rides at arc lengths ``s``: shape s.shape + (3,) [m]."""
        return self.point_at(s) + self.ride_offset(tip_radius) * self.touch_normal

    def start_point(self, tip_radius: float = TIP_RADIUS) -> np.ndarray:
        """The tip's start, the first ride point, shape (3,) [m]."""
        return self.ride_point_at(np.zeros(1), tip_radius)[0]

    # --- geometry of the primitives -------------------------------------------------------

    def quaternions(self) -> np.ndarray:
        """Orientation of each primitive, shape (count, 4), MuJoCo (w, x, y, z).

        Rotates the primitive's local z axis onto the path tangent (a torus's axis).
        """
        return quat_z_to(self.tangents)

    def penetration(self, points: npt.ArrayLike, tip_radius: float = TIP_RADIUS) -> np.ndarray:
        """How deep [m] a tip sphere centred at each point sits in each primitive.

        ``points`` (k, 3) [m] -> (k, count); negative where it does not touch. Analytic
        (exact sphere and torus distances), independent of how the geoms are built.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        rel = p[:, None, :] - self.centres[None, :, :]
        if self.primitive == "sphere":
            return float(self.radius) + tip_radius - np.linalg.norm(rel, axis=-1)
        return tip_radius - torus_sdf(rel, self.tangents, self.major_radius, self.minor_radius)

    def _eval(self, t: np.ndarray, i: np.ndarray, deriv: int) -> np.ndarray:
        """Spline (deriv 0) or its derivative (1) at parameters ``t`` in intervals ``i``.

        ``t`` and ``i`` of the same shape (...); returns (..., 3).
        """
        return _cubic(self._coef[:, i], t - self._knots[i], deriv)

    def _length_between(self, a: np.ndarray, b: np.ndarray, i: np.ndarray,
                        piece: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Arc length [m] from parameter ``a`` to ``b`` (both (k,), inside interval ``i``),
        by Gauss-Legendre quadrature of the speed; ``piece``: interval ``i``'s coefficients
        (4, k, 3) and knots (k,), when the caller has them already."""
        rate, knot = piece if piece is not None else (_rate_planes(self._coef[:, i]),
                                                      self._knots[i])
        half = 0.5 * (b - a)
        nodes = (0.5 * (a + b))[:, None] + half[:, None] * _GL_NODES[None, :]
        return half * (_speed(rate, nodes - knot[:, None]) @ _GL_WEIGHTS)

    def _t_of_s(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spline parameter (chord length) and interval index at arc lengths ``s`` (k,) [m]."""
        s = np.clip(s, 0.0, self.length)
        j = np.clip(np.searchsorted(self._s_table, s, side="right") - 1, 0, len(self._s_table) - 2)
        i = j // _SUBDIV
        t0, t1 = self._t_table[j], self._t_table[j + 1]
        s0, s1 = self._s_table[j], self._s_table[j + 1]
        t = t0 + (s - s0) / (s1 - s0) * (t1 - t0)
        # The Newton steps stay in interval i: its derivative's coefficients, once.
        piece = (_rate_planes(self._coef[:, i]), self._knots[i])
        for _ in range(_NEWTON_STEPS):
            # The floor keeps a (pathological) stationary point of the spline finite.
            speed = np.maximum(_speed(piece[0], t - piece[1]), 1e-300)
            t = np.clip(t - (s0 + self._length_between(t0, t, i, piece) - s) / speed, t0, t1)
        return t, i


def _rate_planes(c: np.ndarray) -> np.ndarray:
    """The derivative's coefficients (3 c_3, 2 c_2, c_1) of cubic pieces ``c`` (4, k, 3),
    highest power first, as (3 powers, 3 components, k) contiguous planes for
    :func:`_speed`."""
    return np.ascontiguousarray(np.stack([3.0 * c[0], 2.0 * c[1], c[2]]).transpose(0, 2, 1))


def _speed(rate: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """|d/dt| of cubic pieces, (k,) or (k, n) [1]: their derivative's coefficients ``rate``
    (3, 3, k) (:func:`_rate_planes`), at offsets ``dt`` (k,) or (k, n) from their knots.

    The same arithmetic per element as ``np.linalg.norm(_cubic(c, dt, 1), axis=-1)``
    (Horner's rule per component, then sqrt((x^2 + y^2) + z^2), the order of numpy's
    reduction over three elements; ``tests/test_spline.py`` holds the two bit for bit), a
    component at a time on (k, n) arrays instead of (k, n, 3) ones, whose broadcasting
    over a trailing axis of three is several times slower."""
    if dt.ndim == 2:
        rate = rate[..., None]
    sq = None
    for j in range(3):
        d = (rate[0, j] * dt + rate[1, j]) * dt + rate[2, j]
        sq = d * d if sq is None else sq + d * d
    return np.sqrt(sq)


def _cubic(c: np.ndarray, dt: np.ndarray, deriv: int) -> np.ndarray:
    """A cubic piece (deriv 0) or its derivative (1), by Horner's rule: coefficients ``c``
    (4, ..., 3), highest power first, at offsets ``dt`` (...) from their knots; (..., 3)."""
    dt = dt[..., None]
    if deriv == 0:
        return ((c[0] * dt + c[1]) * dt + c[2]) * dt + c[3]
    return (3.0 * c[0] * dt + 2.0 * c[1]) * dt + c[2]


def quat_z_to(directions: npt.ArrayLike) -> np.ndarray:
    """Unit quaternions (w, x, y, z), shape (k, 4), turning +z onto each unit direction (k, 3).

    The shortest rotation; a direction equal to -z gets a half turn about x.
    """
    t = np.asarray(directions, dtype=float).reshape(-1, 3)
    # q = (1 + z.t, z x t) normalised; z x t = (-t_y, t_x, 0).
    q = np.stack([1.0 + t[:, 2], -t[:, 1], t[:, 0], np.zeros(len(t))], axis=1)
    norm = np.linalg.norm(q, axis=1)
    flip = norm < 1e-9
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    norm[flip] = 1.0
    return q / norm[:, None]


def quat_to_mat(q: npt.ArrayLike) -> np.ndarray:
    """Rotation matrices (k, 3, 3) of unit quaternions (k, 4) in MuJoCo's (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=float).reshape(-1, 4).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


@njit(cache=True)
def torus_distance(r0: float, r1: float, r2: float, a0: float, a1: float, a2: float,
                   major_radius: float, minor_radius: float) -> float:
    """Signed distance [m] of one point ``r`` (relative to the torus centre) from a torus of
    unit axis ``a``: the distance to the ring circle, hypot(|r - (r.a) a| - R, r.a), minus
    the tube radius (negative inside the tube's material). The one copy: compiled in the
    watchdog's pre-check (:func:`telehaptic_mj.engine.watchdog.watch_kernel`), evaluated by
    numpy over arrays in :func:`torus_sdf` (numpy's ufuncs, so no numba import there)."""
    along = r0 * a0 + r1 * a1 + r2 * a2
    q0, q1, q2 = r0 - along * a0, r1 - along * a1, r2 - along * a2
    radial = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    return np.hypot(radial - major_radius, along) - minor_radius


def torus_sdf(
    rel: npt.ArrayLike, axis: npt.ArrayLike, major_radius: float, minor_radius: float
) -> np.ndarray:
    """Signed distance [m] from points to tori (negative inside the tube's material),
    :func:`torus_distance` over the leading axes.

    ``rel`` (..., 3): points relative to the torus centre; ``axis`` (..., 3): unit torus axes
    (broadcast against ``rel``). Distance to the ring circle minus the tube radius.
    """
    rel, axis = np.broadcast_arrays(np.asarray(rel, dtype=float), np.asarray(axis, dtype=float))
    distance = torus_distance.func  # the kernel's Python function, over arrays
    return np.asarray(distance(rel[..., 0], rel[..., 1], rel[..., 2], axis[..., 0],
                               axis[..., 1], axis[..., 2], float(major_radius),
                               float(minor_radius)))


def torus_ring(
    major_radius: float, minor_radius: float, segments: int = TORUS_SEGMENTS
) -> tuple[np.ndarray, float]:
    """Capsule axes approximating a torus in its own frame (axis z).

    Returns (ends, radius): ``ends`` (segments, 2, 3) [m] are the chord ends on a circle of
    radius R' = 2R / (1 + cos(pi/N)) in the z = 0 plane, so the chords' distance from the
    axis spans [R' cos(pi/N), R'] = R -+ R(1 - cos(pi/N))/(1 + cos(pi/N)): the capsule
    surface deviates from the torus by at most that, inward or outward. ``radius`` is the
    capsule radius, the torus's minor radius.
    """
    c = math.cos(math.pi / segments)
    r_vertex = 2.0 * major_radius / (1.0 + c)
    phi = 2.0 * math.pi * np.arange(segments + 1) / segments
    ring = r_vertex * np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
    return np.stack([ring[:-1], ring[1:]], axis=1), float(minor_radius)


def torus_ring_deviation(major_radius: float, segments: int = TORUS_SEGMENTS) -> float:
    """Largest distance [m] between the capsule ring's surface and the true torus."""
    c = math.cos(math.pi / segments)
    return major_radius * (1.0 - c) / (1.0 + c)
