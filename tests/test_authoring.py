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
from telehaptic_mj.devices.params import asset_path
from telehaptic_mj.errors import CurveFileError, InputError
from telehaptic_mj.world import authoring
from telehaptic_mj.world.curve_files import load_curve

SINE = "0.02*sin(2*pi*x/0.12)"


def _sine(x: np.ndarray) -> np.ndarray:
    """The reference, written in numpy directly (not through the evaluator)."""
    return 0.02 * np.sin(2 * np.pi * x / 0.12)


def _control(text: str, x_range: tuple[float, float] = (-0.06, 0.06)) -> np.ndarray:
    """A formula in metres as the command makes its control points."""
    return authoring.resample_by_arc_length(authoring.sample_function(text, x_range))


def test_the_evaluator_computes_what_numpy_computes() -> None:
    x = np.linspace(-0.06, 0.06, 101)
    f = authoring.compile_expression("0.01*x**2/0.06**2 - abs(x) + exp(-x)*cos(tau*x) % 0.5")
    ref = 0.01 * x**2 / 0.06**2 - np.abs(x) + np.exp(-x) * np.cos(2 * np.pi * x) % 0.5
    np.testing.assert_allclose(f(x), ref, rtol=1e-15, atol=1e-18)  # same float operations
    assert authoring.compile_expression("0.01")(x).shape == x.shape  # a constant broadcasts


@pytest.mark.parametrize(
    "text", ["x^2 - 2*x^3 + 1", "y = x**2 - 2*x**3 + 1", "f(x) = x^2 - 2*x^3 + 1",
             "  y=x^2-2*x^3+1 "],
)
def test_formulas_are_read_as_people_write_them(text: str) -> None:
    x = np.linspace(-2.0, 2.0, 41)
    np.testing.assert_array_equal(authoring.compile_expression(text)(x), x**2 - 2 * x**3 + 1)


def test_a_caret_power_keeps_the_power_precedence() -> None:
    x = np.linspace(-2.0, 2.0, 9)
    np.testing.assert_array_equal(authoring.compile_expression("-x^2")(x), -(x**2))
    np.testing.assert_array_equal(authoring.compile_expression("2^x^2")(x), 2.0 ** (x**2))


def test_a_comparison_is_still_refused_after_the_left_side() -> None:
    with pytest.raises(authoring.ExpressionError, match="comparisons are not allowed"):
        authoring.compile_expression("y == x")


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
        ("y = ", "has no right-hand side"),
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
    assert main(["curve", "--expr", SINE, "--x", "-0.06:0.06", "--scale", "1",
                 "--primitive", primitive, "--out", str(out)]) == 0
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
    code = main(["curve", "--expr", "0.3 + 0*x", "--scale", "1", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1
    assert f"{out}: field 'path': the tip's ride point" in err and "reach" in err


def test_spacing_wider_than_a_sphere_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CurveFileError, match="exceeds the spheres' diameter"):
        authoring.graph_curve(_control(SINE), "s",
                              authoring.Primitives(spacing=0.009))


def test_a_tight_zigzag_tube_is_pinched(tmp_path: Path) -> None:
    with pytest.raises(CurveFileError, match="pinched"):
        authoring.graph_curve(_control("0.01*sin(2*pi*x/0.04)"), "z",
                              authoring.Primitives(primitive="torus"))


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
    assert main(["curve", "--expr", SINE, "--scale", "1", "--axes", "--ticks", "0.02:0.01",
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


def test_a_formula_in_graph_units_is_fitted_into_the_workspace(tmp_path: Path) -> None:
    out = tmp_path / "parabola.json"
    assert main(["curve", "--expr", "x^2", "--x", "-3:3", "--out", str(out)]) == 0
    curve = load_curve(out)
    ride = curve.ride_point_at(np.linspace(0.0, curve.length, 2001))
    # x in [-3, 3] -> [-60, 60] mm, y = x^2 in [0, 9] -> [-30, 30] mm (the fit box).
    x_graph = ride[:, 0] / 0.02
    np.testing.assert_allclose(ride[:, 1], (x_graph**2 - 4.5) * 0.06 / 9.0, atol=1e-5)
    assert ride[:, 0].min() == pytest.approx(-0.06) and ride[:, 0].max() == pytest.approx(0.06)


def test_a_steep_formula_is_laid_out_by_arc_length_and_keeps_its_shape(tmp_path: Path) -> None:
    # A 30 mm step over 4 mm of x: sampled every 2.5 mm of x it would be two corners.
    text = "0.015*tanh(x/0.002)"
    graph = _control(text)
    chords = np.linalg.norm(np.diff(graph, axis=0), axis=1)
    assert chords.max() <= authoring.CONTROL_STEP + 1e-9
    out = tmp_path / "step.json"
    assert main(["curve", "--expr", text, "--scale", "1", "--out", str(out)]) == 0
    curve = load_curve(out)
    ride = curve.ride_point_at(np.linspace(0.0, curve.length, 4001))[:, :2]
    fine_x = np.linspace(-0.06, 0.06, 400001)
    fine = np.column_stack([fine_x, 0.015 * np.tanh(fine_x / 0.002)])
    # Distance of each ride point to the graph (nearest of 0.3 um-spaced graph points):
    # 0.1 mm is far below the 8 mm bumps a hand feels.
    near = [np.min(np.linalg.norm(fine - p, axis=1)) for p in ride[::10]]
    assert max(near) < 1e-4


@pytest.mark.parametrize(("extra", "words"), [
    (["--scale", "1"], "a trainee would feel the bumps of two strokes as one"),
    ([], "a trainee would feel the bumps of two strokes as one"),
    (["--scale", "1", "--primitive", "torus"], "the rings of two strokes would cut into"),
])
def test_a_wave_too_fast_for_its_bumps_is_refused_in_the_teachers_words(
        tmp_path: Path, capsys, extra: list[str], words: str) -> None:
    out = tmp_path / "fast.json"
    code = main(["curve", "--expr", "0.02*sin(2*pi*x/0.01)", "--x", "-0.06:0.06", *extra,
                 "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists() and len(err.splitlines()) == 1
    assert words in err and "comes back within" in err and "gentler" in err


@pytest.mark.parametrize(("radius", "refused"), [(0.0099, False), (0.0090, True)])
def test_the_follow_check_refuses_a_half_turn_tighter_than_the_bumps(
        radius: float, refused: bool) -> None:
    # A U of two 60 mm legs joined by a half circle: its legs are 2 * radius apart, so
    # bumps reaching 4.75 mm touch across it exactly when radius < 4.75 mm (x 2 here:
    # reach 9.5 mm).
    reach = 0.0095
    a = np.linspace(0.0, np.pi, 200)
    leg = np.linspace(0.0, 0.06, 100)
    u = np.concatenate([
        np.column_stack([leg[::-1], np.full(100, radius)]),
        np.column_stack([-radius * np.sin(a), radius * np.cos(a)])[1:-1],
        np.column_stack([leg, np.full(100, -radius)]),
    ])
    if refused:
        with pytest.raises(CurveFileError, match="comes back within"):
            authoring.check_followable(u, reach)
    else:
        authoring.check_followable(u, reach)


def test_a_nearly_flat_graph_is_warned_about(tmp_path: Path, capsys) -> None:
    out = tmp_path / "flat.json"
    assert main(["curve", "--expr", "x**2", "--scale", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "nearly flat" in err and "3.6 mm high" in err and out.exists()
    assert main(["curve", "--expr", "x**2", "--out", str(out)]) == 0  # fitted: 60 mm
    assert "nearly flat" not in capsys.readouterr().err


def test_a_corner_sharper_than_the_bumps_is_warned_about(tmp_path: Path, capsys) -> None:
    assert main(["curve", "--expr", "abs(x)", "--out", str(tmp_path / "v.json")]) == 0
    err = capsys.readouterr().err
    assert "bends tighter than its 4 mm bumps near x = 0 mm" in err
    assert main(["curve", "--expr", "x^2", "--out", str(tmp_path / "u.json")]) == 0
    assert "bends tighter" not in capsys.readouterr().err  # bend radius 30 mm at the bottom


def test_one_sphere_on_a_long_path_is_refused_by_run(tmp_path: Path, capsys) -> None:
    data = json.loads(asset_path("curves/sine_spheres.json").read_text())
    data["count"] = 1
    one = tmp_path / "one.json"
    one.write_text(json.dumps(data))
    assert main(["run", "--case", "3", "--curve", str(one), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "leaves gaps" in err and "count of at least" in err
    data["count"] = 30  # 161 mm / 29 = 5.6 mm apart, more than 4 mm spheres' diameter
    data["size"] = {"radius": 0.002}
    one.write_text(json.dumps(data))
    with pytest.raises(CurveFileError, match="more than the spheres' diameter 4.00 mm"):
        load_curve(one)


def test_dotted_axes_are_marked_and_pass_the_gap_check(tmp_path: Path) -> None:
    out = tmp_path / "g.json"
    assert main(["curve", "--expr", "x", "--x", "-3:3", "--axes", "--ticks", "1:1",
                 "--out", str(out)]) == 0
    data = json.loads((tmp_path / "g_xaxis.json").read_text())
    assert data["dotted"] is True
    data.pop("dotted")
    with pytest.raises(CurveFileError, match="leave gaps"):
        from telehaptic_mj.world.curve_files import curve_from_dict
        curve_from_dict(data)


def test_the_preview_is_a_200_dpi_png_of_the_lesson(tmp_path: Path) -> None:
    out, png = tmp_path / "p.json", tmp_path / "p.png"
    assert main(["curve", "--expr", "x^2", "--axes", "--out", str(out),
                 "--preview", str(png)]) == 0
    head = png.read_bytes()
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    assert (width, height) == (1400, 920)  # 7 x 4.6 in at 200 dpi


def test_the_preview_marks_what_both_devices_reach() -> None:
    from telehaptic_mj.outputs.curve_preview import reachable
    from telehaptic_mj.world.curve_files import builtin_curve

    curve = builtin_curve("sine_spheres")
    ride = curve.ride_point_at(np.linspace(0.0, curve.length, 50))
    assert reachable(ride).all()  # the curve check passed on the same points
    assert not reachable(np.array([[0.0, 0.0, 0.5]])).any()  # half a metre out
