"""The numpy cubic spline of the curves' path equals scipy's CubicSpline, and a run does not
import scipy."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.linalg import solve_banded

from telehaptic_mj.world.curve_files import builtin_curve, builtin_curve_names
from telehaptic_mj.world.spline import cubic_spline_coefficients, solve_tridiagonal

ENDS = [
    ("not-a-knot", "not-a-knot"),
    ((1, 0.3), (2, -1.0)),
    ("natural", "clamped"),
]


def _chord_parameters(pts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def _scipy_ends(bc: object, k: int) -> object:
    """scipy's spelling of an end condition for k-dimensional points."""
    if bc == "not-a-knot":
        return bc
    order, value = {"natural": (2, 0.0), "clamped": (1, 0.0)}.get(bc, bc)  # type: ignore[arg-type]
    return (order, np.full(k, value))


@pytest.mark.parametrize("name", builtin_curve_names())
def test_every_shipped_path_has_scipys_coefficients_bit_for_bit(name: str) -> None:
    # Bit for bit, not to a tolerance: the golden results were simulated on scipy's path,
    # and any difference in a coefficient's last bit would move every contact.
    pts = builtin_curve(name).control_points
    u = _chord_parameters(pts)
    want = CubicSpline(u, pts, axis=0, bc_type="not-a-knot").c
    got = cubic_spline_coefficients(u, pts)
    assert got.shape == want.shape
    assert np.array_equal(got, want)


@pytest.mark.parametrize("ends", ENDS, ids=["not-a-knot", "derivatives", "natural-clamped"])
def test_random_splines_equal_scipys_bit_for_bit(ends: tuple) -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.integers(4, 30))
        x = np.cumsum(rng.uniform(1e-3, 2.0, n))
        y = rng.normal(size=(n, 3))
        bc = tuple(_scipy_ends(e, 3) for e in ends)
        want = CubicSpline(x, y, axis=0, bc_type=bc).c
        assert np.array_equal(cubic_spline_coefficients(x, y, *ends), want)


def test_a_cubic_is_reproduced_exactly_by_not_a_knot_ends() -> None:
    # Independent of scipy: not-a-knot ends make the spline of a cubic's samples that cubic.
    x = np.array([0.0, 0.3, 1.0, 1.4, 2.5, 3.0])
    y = 2.0 * x**3 - x**2 + 0.5 * x - 1.0
    c = cubic_spline_coefficients(x, y)
    for i in range(len(x) - 1):
        t = np.linspace(x[i], x[i + 1], 7)
        dt = t - x[i]
        got = ((c[0, i] * dt + c[1, i]) * dt + c[2, i]) * dt + c[3, i]
        # Rounding of O(10) values over a few operations.
        np.testing.assert_allclose(got, 2.0 * t**3 - t**2 + 0.5 * t - 1.0, rtol=0, atol=1e-12)


def test_natural_ends_have_zero_curvature_and_clamped_ends_zero_slope() -> None:
    x = np.array([0.0, 1.0, 2.5, 3.0, 4.2])
    y = np.array([0.0, 1.0, -0.5, 2.0, 1.0])
    c = cubic_spline_coefficients(x, y, "natural", "clamped")
    h = x[-1] - x[-2]
    assert c[1, 0] == 0.0  # second derivative at x[0] is 2 c[1, 0]
    slope_end = 3 * c[0, -1] * h**2 + 2 * c[1, -1] * h + c[2, -1]
    assert abs(slope_end) < 1e-12


def test_the_tridiagonal_solve_pivots_like_lapack() -> None:
    # Sub-diagonal entries larger than the diagonal force row interchanges.
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 12))
        d, dl, du = rng.normal(size=n), 3 * rng.normal(size=n - 1), rng.normal(size=n - 1)
        b = rng.normal(size=(n, 3))
        ab = np.zeros((3, n))
        ab[0, 1:], ab[1], ab[2, :-1] = du, d, dl
        want = solve_banded((1, 1), ab, b)
        assert np.array_equal(solve_tridiagonal(dl, d, du, b), want)


def test_building_a_run_does_not_import_scipys_subpackages() -> None:
    # scipy.interpolate alone costs about a second of start-up; the run path must load none
    # of scipy's subpackages (scipy stays for the Chapter 3 analysis). The bare package
    # (a few ms) is imported by numba when it is installed.
    code = (
        "import sys\n"
        "from telehaptic_mj.engine.actors import build_actors\n"
        "from telehaptic_mj.experiments.cases import case_config\n"
        "build_actors(case_config('3', duration=0.01))\n"
        "heavy = ('interpolate', 'optimize', 'linalg', 'signal', 'special', 'integrate',\n"
        "         'sparse', 'spatial', 'stats')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'\n"
        "             and len(m.split('.')) > 1 and m.split('.')[1] in heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


@pytest.mark.parametrize("shape", [(5000,), (3808, 10)])
def test_the_splines_speed_is_the_norm_of_its_derivative_bit_for_bit(shape: tuple) -> None:
    # world/curves.py's _speed, a component at a time, against numpy's norm of the
    # derivative's (…, 3) vectors: the arc-length inversion (the hands' plans, the golden
    # runs) depends on every bit of it. Magnitudes from 1e-3 to 10 per piece, offsets of up
    # to a piece's length.
    from telehaptic_mj.world.curves import _cubic, _rate_planes, _speed

    rng = np.random.default_rng(3)
    k = shape[0]
    c = rng.normal(size=(4, k, 3)) * rng.uniform(1e-3, 10.0, (1, k, 1))
    dt = rng.uniform(0.0, 0.05, shape)
    want = np.linalg.norm(_cubic(c[:, :, None, :] if len(shape) == 2 else c, dt, 1), axis=-1)
    np.testing.assert_array_equal(_speed(_rate_planes(c), dt), want)
