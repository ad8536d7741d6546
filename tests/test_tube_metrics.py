"""The curves' metrics (a tube's distance from the path, escape from the bore and
penetration into the tori; the penetration into spheres) are exact maxima over every step,
found by bounds without k-d trees and without scipy, which a run would otherwise import
inside its timed loop."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.engine import metrics
from telehaptic_mj.world.curve_files import load_curve

CURVES = Path(__file__).resolve().parents[1] / "assets" / "curves"


@pytest.fixture(scope="module", params=["cubic_tori", "sine_tori", "arc_tori"])
def curve(request: pytest.FixtureRequest):  # noqa: ANN201
    return load_curve(CURVES / f"{request.param}.json")


def _walk(curve, n: int = 6000, seed: int = 0) -> np.ndarray:  # noqa: ANN001
    """Two tips (n, 2, 3) [m] along the path with a slow wobble across it, each with a few
    jumps of several millimetres (a tip is not always smooth: a run's first steps, a
    rigid-body kick), the second further off the path than the tube allows."""
    rng = np.random.default_rng(seed)
    base = curve.point_at(np.linspace(0.0, min(curve.length, 0.6), n))
    wobble = 3e-3 * np.stack([np.sin(np.arange(n) * 2e-3 * k + k) for k in (1, 2, 3)], -1)
    tips = np.stack([base + wobble, base - 2.5 * wobble], axis=1)
    jumps = rng.choice(n, 5, replace=False)
    tips[jumps] += rng.normal(0.0, 4e-3, (5, 2, 3))
    return tips


def test_the_distance_to_the_path_is_the_least_over_every_sample(curve) -> None:  # noqa: ANN001
    # Points near the path and up to 5 cm away. Brute force: the distance to every one of
    # the PATH_SAMPLES samples. 1e-15 relative: both are square roots of a sum of the same
    # three squares, the search picking its sample by squared distances, so a sample tied
    # with another to within one rounding may be the other one.
    rng = np.random.default_rng(1)
    path = curve.point_at(np.linspace(0.0, curve.length, metrics.PATH_SAMPLES))
    pts = (curve.point_at(rng.uniform(0.0, curve.length, 3000))
           + rng.normal(0.0, 1.0, (3000, 3)) * rng.choice([1e-3, 1e-2, 5e-2], (3000, 1)))
    want = np.linalg.norm(pts[:, None, :] - path[None, :, :], axis=-1).min(axis=1)
    got = metrics.path_distance(curve, pts)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0.0)


def test_the_largest_over_steps_is_the_maximum_over_every_step(curve) -> None:  # noqa: ANN001
    # Every tip evaluated against the pruned search: the same values, so exactly the same
    # maxima (a point's value does not depend on which other points are evaluated).
    tips = _walk(curve)
    pts = tips.reshape(-1, 3)
    for f in (lambda p: metrics.path_distance(curve, p),
              lambda p: metrics._torus_depth(curve, p)):
        want = f(pts).reshape(tips.shape[:2]).max(axis=0)
        np.testing.assert_array_equal(metrics.largest_over_steps(f, tips), want)


def test_the_tubes_penetration_is_the_deepest_over_every_torus(curve) -> None:  # noqa: ANN001
    # Against Curve.penetration over all tori at every step; the walk's second tip reaches
    # into the wall, so the maximum is a real penetration, not the floor at 0.
    tips = _walk(curve)
    want = np.maximum(curve.penetration(tips.reshape(-1, 3)).max(axis=1)
                      .reshape(tips.shape[:2]).max(axis=0), 0.0)
    got = metrics.penetration(curve, tips)
    assert (want > 0).any()
    np.testing.assert_array_equal(got, want)


def test_a_bounded_case_4_run_imports_no_scipy() -> None:
    # Longer than one chunk, so the tube's metrics run at a flush inside the timed loop.
    code = (
        "import sys\n"
        "from telehaptic_mj.engine.loop import TelehapticLoop\n"
        "from telehaptic_mj.experiments.cases import case_config\n"
        "from telehaptic_mj.engine.actors import build_actors\n"
        "r = TelehapticLoop(build_actors(case_config('4', duration=10.5))).run(bounded=True)\n"
        "print(r.metrics['max_path_deviation_mm'][0] > 0, 'scipy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ),
                         capture_output=True, text=True, timeout=600)
    assert out.stdout.split() == ["True", "False"], out.stderr


def test_a_sphere_curves_penetration_is_the_deepest_over_every_step() -> None:
    # The same pruned maximum on spheres: Curve.penetration at every step, floored at 0.
    curve = load_curve(CURVES / "cubic_spheres.json")
    tips = _walk(curve) + curve.ride_offset() * np.asarray(curve.touch_normal)
    want = np.maximum(curve.penetration(tips.reshape(-1, 3)).max(axis=1)
                      .reshape(tips.shape[:2]).max(axis=0), 0.0)
    assert (want > 0).all()
    np.testing.assert_array_equal(metrics.penetration(curve, tips), want)
