"""Authoring curve files for lessons: the safe evaluator, CSV data, and the round trip
function -> file -> spline."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.errors import CurveFileError, InputError
from telehaptic_mj.world import authoring
from telehaptic_mj.world.curve_files import load_curve

SINE = "0.02*sin(2*pi*x/0.12)"


def _sine(x: np.ndarray) -> np.ndarray:
    """The reference, written in numpy directly (not through the evaluator)."""
    return 0.02 * np.sin(2 * np.pi * x / 0.12)


def test_the_evaluator_computes_what_numpy_computes() -> None:
    x = np.linspace(-0.06, 0.06, 101)
    f = authoring.compile_expression("0.01*x**2/0.06**2 - abs(x) + exp(-x)*cos(tau*x) % 0.5")
    ref = 0.01 * x**2 / 0.06**2 - np.abs(x) + np.exp(-x) * np.cos(2 * np.pi * x) % 0.5
    np.testing.assert_allclose(f(x), ref, rtol=1e-15, atol=1e-18)  # same float operations
    assert authoring.compile_expression("0.01")(x).shape == x.shape  # a constant broadcasts


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("x.__class__", "attribute access"),
        ("().__class__.__bases__[0]", "not allowed"),
        ("__import__('os').system('true')", "attribute access"),
        ("__import__('os')", "calling '__import__' is not allowed"),
        ("open('/etc/passwd')", "calling 'open' is not allowed"),
        ("eval('1')", "calling 'eval' is not allowed"),
        ("(lambda: 1)()", "lambda is not allowed"),
        ("sum([x for x in (1, 2)])", "not allowed"),
        ("[t for t in x]", "comprehensions are not allowed"),
        ("2**10**10", "exponent"),
        ("9**9**9", "exponent"),
        ("x**1000", "exponent"),
        ("x[0]", "indexing"),
        ("x if x > 0 else 0", "not allowed"),
        ("y + 1", "unknown name 'y'"),
        ("sin", "is a function"),
        ("sin(x, 2)", "takes 1 argument"),
        ("sin(x=1)", "keyword arguments"),
        ("'text'", "only numbers"),
        ("x +", "not a formula"),
        ("", "is empty"),
        ("+".join(["x"] * 160), "more than 300 terms"),
        ("-" * 600 + "x", "longer than 500 characters"),
    ],
)
def test_the_evaluator_refuses_with_one_line(text: str, why: str) -> None:
    with pytest.raises(authoring.ExpressionError) as info:
        authoring.compile_expression(text)(np.zeros(3))
    message = str(info.value)
    assert "\n" not in message and why in message


def test_a_function_not_finite_on_the_range_is_refused() -> None:
    with pytest.raises(authoring.ExpressionError, match=r"not finite at x = -0.06"):
        authoring.sample_function("log(x)", (-0.06, 0.06))


@pytest.mark.parametrize("primitive", ["sphere", "torus"])
def test_a_sampled_function_round_trips_through_the_file(tmp_path: Path, primitive: str) -> None:
    out = tmp_path / "sine.json"
    assert main(["curve", "--expr", SINE, "--x", "-0.06:0.06", "--primitive", primitive,
                 "--out", str(out)]) == 0
    curve = load_curve(out)
    assert curve.primitive == primitive
    ride = curve.ride_point_at(np.linspace(0.0, curve.length, 4001))
    # The tip's ride line is the graph: on the plane z = 0, y = f(x). 10 um is far below
    # what a hand feels (the bumps between spheres are 0.27 mm); the spline through control
    # points every 2.5 mm is within ~1e-7 m of a sine of this size.
    np.testing.assert_allclose(ride[:, 2], 0.0, atol=1e-12)
    assert np.abs(ride[:, 1] - _sine(ride[:, 0])).max() < 1e-5
    assert ride[0, 0] == pytest.approx(-0.06) and ride[-1, 0] == pytest.approx(0.06)
    spacing = curve.spacing
    assert spacing <= (authoring.SPHERE_SPACING if primitive == "sphere"
                       else authoring.TORUS_SPACING) + 1e-12


def test_a_graph_out_of_reach_gets_load_curves_error(tmp_path: Path, capsys) -> None:
    out = tmp_path / "far.json"
    code = main(["curve", "--expr", "0.3 + 0*x", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1
    assert f"{out}: field 'path': the tip's ride point" in err and "reach" in err


def test_spacing_wider_than_a_sphere_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CurveFileError, match="exceeds the spheres' diameter"):
        authoring.graph_curve(authoring.sample_function(SINE, (-0.06, 0.06)), "s",
                              authoring.Primitives(spacing=0.009))


def test_a_tight_zigzag_tube_is_pinched(tmp_path: Path) -> None:
    with pytest.raises(CurveFileError, match="pinched"):
        authoring.graph_curve(authoring.sample_function("0.01*sin(2*pi*x/0.04)", (-0.06, 0.06)),
                              "z", authoring.Primitives(primitive="torus"))


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "points.csv"
    p.write_text(text, encoding="utf-8")
    return p


def test_csv_fit_maps_the_data_into_the_box(tmp_path: Path) -> None:
    x = np.arange(1990, 2021)
    y = 3.0 + 0.5 * np.sin(x / 3.0)
    rows = "".join(f"{a},{b}\n" for a, b in zip(x, y, strict=True))
    csv = _write(tmp_path, "year,value\n" + rows)
    out = tmp_path / "data.json"
    assert main(["curve", "--csv", str(csv), "--fit", "--out", str(out)]) == 0
    curve = load_curve(out)
    ride = curve.ride_point_at(curve.control_arc_lengths)  # the data points themselves
    np.testing.assert_allclose(ride[:, 0], (x - 2005) * 0.12 / 30, atol=1e-9)
    lo, hi = y.min(), y.max()
    np.testing.assert_allclose(ride[:, 1], (y - 0.5 * (lo + hi)) * 0.06 / (hi - lo), atol=1e-9)


def test_csv_scale_keeps_the_data_where_it_is(tmp_path: Path) -> None:
    csv = _write(tmp_path, "-40,0\n-20,10\n0,15\n20,10\n40,0\n")
    out = tmp_path / "mm.json"
    assert main(["curve", "--csv", str(csv), "--scale", "0.001", "--out", str(out)]) == 0
    ride = load_curve(out).ride_point_at(load_curve(out).control_arc_lengths)
    np.testing.assert_allclose(ride[:, :2], [[-0.04, 0], [-0.02, 0.01], [0, 0.015],
                                             [0.02, 0.01], [0.04, 0]], atol=1e-9)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("x,y\n1,2\n2,abc\n3,4\n4,5\n", "line 3: '2', 'abc' are not two numbers"),
        ("1,2\n2,3\n2,4\n3,5\n", "line 3: x = 2 does not increase"),
        ("1\n2\n3\n4\n", "line 1: needs two columns"),
        ("1,2\n2,3\n3,nan\n4,1\n", "line 3: x and y must be finite"),
        ("1,2\n2,3\n", "needs at least 4 points, got 2"),
    ],
)
def test_a_bad_csv_gets_one_line_naming_the_line(tmp_path: Path, text: str, why: str) -> None:
    csv = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        authoring.read_csv_points(csv)
    message = str(info.value)
    assert message.startswith(f"{csv}: {why}") and "\n" not in message


def test_axes_are_lower_separate_files_through_the_origin(tmp_path: Path) -> None:
    out = tmp_path / "sine.json"
    assert main(["curve", "--expr", SINE, "--axes", "--ticks", "0.02:0.01",
                 "--out", str(out)]) == 0
    graph = load_curve(out)
    xaxis = load_curve(tmp_path / "sine_xaxis.json")
    yaxis = load_curve(tmp_path / "sine_yaxis.json")
    top_graph = graph.ride_point_at(np.zeros(1))[0, 2]
    for axis in (xaxis, yaxis):
        top = axis.centres[:, 2] + axis.radius  # the top of the axis bumps
        assert np.all(top + TIP_RADIUS < top_graph - 0.002)  # felt lower than the graph
    # One bump per tick, and one of them on the origin of each axis.
    np.testing.assert_allclose(np.diff(xaxis.centres[:, 0]), 0.02, atol=1e-9)
    np.testing.assert_allclose(np.diff(yaxis.centres[:, 1]), 0.01, atol=1e-9)
    assert np.min(np.linalg.norm(xaxis.centres[:, :2], axis=1)) < 1e-9
    assert np.min(np.linalg.norm(yaxis.centres[:, :2], axis=1)) < 1e-9
    assert yaxis.centres[:, 1].min() <= -0.02 and yaxis.centres[:, 1].max() >= 0.02


def test_the_written_file_is_the_documented_format(tmp_path: Path) -> None:
    out = tmp_path / "g.json"
    assert main(["curve", "--expr", "0.01*x/0.06", "--out", str(out), "--name", "slope"]) == 0
    data = json.loads(out.read_text())
    assert set(data) <= {"name", "description", "primitive", "count", "size", "path",
                         "touch_normal"}
    assert data["name"] == "slope" and data["primitive"] == "sphere"


def test_the_command_help_is_fast_and_names_the_options() -> None:
    proc = subprocess.run([sys.executable, "-m", "telehaptic_mj", "curve", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for option in ("--expr", "--csv", "--fit", "--scale", "--primitive", "--axes", "--out"):
        assert option in proc.stdout
