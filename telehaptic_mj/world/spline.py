"""An interpolating cubic spline in numpy (the curves' path), without scipy's import cost.

* :func:`cubic_spline_coefficients` — the piecewise-cubic coefficients of the C2 cubic
  spline through points ``y`` at increasing parameters ``x``, with not-a-knot, clamped
  (first derivative) or natural (second derivative) ends;
* :func:`solve_tridiagonal` — the tridiagonal solve it uses (Gaussian elimination with
  partial pivoting, the order of operations of LAPACK's ``dgtsv``).

The slopes ``s`` at the knots solve the tridiagonal system of C2 continuity (de Boor, "A
Practical Guide to Splines", Chapter IV), set up as ``scipy.interpolate.CubicSpline``
sets it up, and the coefficients follow from the slopes as a cubic Hermite spline's. The
operations are done in the same order as scipy's (which solves the system with ``dgtsv``),
so a curve's path and everything simulated on it do not depend on which of the two built
it (``tests/test_spline.py`` compares them).
"""

from __future__ import annotations

import numpy as np

Boundary = str | tuple[int, float | np.ndarray]
"""``"not-a-knot"``, ``"natural"``, ``"clamped"`` (zero slope), or ``(order, value)``:
order 1 fixes the first derivative at that end, order 2 the second."""


def solve_tridiagonal(
    dl: np.ndarray, d: np.ndarray, du: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """The solution x of A x = b for tridiagonal A, (n,) or (n, k).

    ``dl`` (n - 1,) is the sub-diagonal, ``d`` (n,) the diagonal, ``du`` (n - 1,) the
    super-diagonal. Gaussian elimination with partial pivoting (rows i and i + 1 swap when
    |A[i+1, i]| > |A[i, i]|), in the order of operations of LAPACK's ``dgtsv``; the
    columns of ``b`` are independent. Raises ``ZeroDivisionError`` for a singular A.
    """
    n = d.shape[0]
    dl = np.array(dl, dtype=float)
    d = np.array(d, dtype=float)
    du = np.array(du, dtype=float)
    x = np.array(b, dtype=float)
    du2 = np.zeros(max(n - 2, 0))
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] == 0.0:
                raise ZeroDivisionError(f"singular tridiagonal matrix (pivot {i})")
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            x[i + 1] = x[i + 1] - fact * x[i]
            if i < n - 2:
                du2[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                du2[i] = du[i + 1]
                du[i + 1] = -fact * du2[i]
            du[i] = temp
            temp_b = x[i].copy()
            x[i] = x[i + 1]
            x[i + 1] = temp_b - fact * x[i + 1]
    if d[n - 1] == 0.0:
        raise ZeroDivisionError(f"singular tridiagonal matrix (pivot {n - 1})")
    # Back substitution with the upper factor (diagonal d, super-diagonals du and du2).
    x[n - 1] = x[n - 1] / d[n - 1]
    if n > 1:
        x[n - 2] = (x[n - 2] - du[n - 2] * x[n - 1]) / d[n - 2]
    for i in range(n - 3, -1, -1):
        x[i] = (x[i] - du[i] * x[i + 1] - du2[i] * x[i + 2]) / d[i]
    return x


def _boundary(bc: Boundary) -> str | tuple[int, float | np.ndarray]:
    if bc == "clamped":
        return (1, 0.0)
    if bc == "natural":
        return (2, 0.0)
    if bc == "not-a-knot" or (isinstance(bc, tuple) and len(bc) == 2 and bc[0] in (1, 2)):
        return bc
    raise ValueError(f"unknown spline boundary condition {bc!r}")


def cubic_spline_coefficients(
    x: np.ndarray,
    y: np.ndarray,
    bc_start: Boundary = "not-a-knot",
    bc_end: Boundary = "not-a-knot",
) -> np.ndarray:
    """Coefficients (4, n - 1, k) of the cubic spline through ``y`` (n, k) at ``x`` (n,).

    Piece i is ``sum_p c[p, i] (t - x[i])**(3 - p)`` for t in [x[i], x[i + 1]] (highest
    power first, ``scipy.interpolate.PPoly``'s layout). ``x`` must increase strictly;
    n >= 4 for not-a-knot ends (with three points both not-a-knot conditions are one),
    n >= 2 otherwise. Units: those of ``y`` per unit of ``x`` to the power.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        return cubic_spline_coefficients(x, y[:, None], bc_start, bc_end)[:, :, 0]
    n = x.shape[0]
    if y.shape[0] != n or n < 2:
        raise ValueError(f"need matching x and y with at least 2 points, got {n}, {y.shape}")
    dx = np.diff(x)
    if not (dx > 0.0).all():
        raise ValueError("x must be strictly increasing")
    start, end = _boundary(bc_start), _boundary(bc_end)
    if n < 4 and "not-a-knot" in (start, end):
        raise ValueError("not-a-knot ends need at least 4 points")
    dxr = dx[:, None]
    slope = np.diff(y, axis=0) / dxr
    # The system for the slopes, row i = 1..n-2:
    # dx[i] s[i-1] + 2 (dx[i-1] + dx[i]) s[i] + dx[i-1] s[i+1]
    #     = 3 (dx[i] slope[i-1] + dx[i-1] slope[i]).
    diag = np.zeros(n)
    upper = np.zeros(n - 1)
    lower = np.zeros(n - 1)
    b = np.empty_like(y)
    diag[1:-1] = 2 * (dx[:-1] + dx[1:])
    upper[1:] = dx[:-1]
    lower[:-1] = dx[1:]
    b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    if start == "not-a-knot":
        diag[0] = dx[1]
        upper[0] = x[2] - x[0]
        d = x[2] - x[0]
        b[0] = ((dxr[0] + 2 * d) * dxr[1] * slope[0] + dxr[0] ** 2 * slope[1]) / d
    elif start[0] == 1:
        diag[0] = 1
        upper[0] = 0
        b[0] = start[1]
    else:
        diag[0] = 2 * dx[0]
        upper[0] = dx[0]
        b[0] = -0.5 * start[1] * dx[0] ** 2 + 3 * (y[1] - y[0])
    if end == "not-a-knot":
        diag[-1] = dx[-2]
        lower[-1] = x[-1] - x[-3]
        d = x[-1] - x[-3]
        b[-1] = (dxr[-1] ** 2 * slope[-2] + (2 * d + dxr[-1]) * dxr[-2] * slope[-1]) / d
    elif end[0] == 1:
        diag[-1] = 1
        lower[-1] = 0
        b[-1] = end[1]
    else:
        diag[-1] = 2 * dx[-1]
        lower[-1] = dx[-1]
        b[-1] = 0.5 * end[1] * dx[-1] ** 2 + 3 * (y[-1] - y[-2])
    s = solve_tridiagonal(lower, diag, upper, b)
    # The cubic Hermite pieces with slopes s at the knots.
    t = (s[:-1] + s[1:] - 2 * slope) / dxr
    return np.stack((t / dxr, (slope - s[:-1]) / dxr - t, s[:-1], y[:-1]))
