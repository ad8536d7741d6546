"""Curve files: spline and arc length, validation messages, geoms, and the torus tube."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from dm_control import mjcf  # noqa: E402
from scipy.integrate import quad  # noqa: E402
from scipy.interpolate import CubicSpline  # noqa: E402

from telehaptic_mj.devices.closedform import fk, ik  # noqa: E402
from telehaptic_mj.devices.mjcf import TIP_RADIUS  # noqa: E402
from telehaptic_mj.devices.params import PHANTOM_15, PHANTOM_DESKTOP, asset_path  # noqa: E402
from telehaptic_mj.errors import CurveFileError, InputError  # noqa: E402
from telehaptic_mj.experiments.cases import TUBE_CLEARANCE
from telehaptic_mj.world.curve_files import (  # noqa: E402
    builtin_curve,
    builtin_curve_names,
    curve_from_dict,
    load_curve,
)
from telehaptic_mj.world.curve_geoms import CURVE_CONTACT, add_curve_geoms, torus_capsules  # noqa: E402
from telehaptic_mj.world.curves import (  # noqa: E402
    TORUS_SEGMENTS,
    Curve,
    quat_z_to,
    torus_ring_deviation,
    torus_sdf,
)

BUILTINS = builtin_curve_names()
THESIS_CURVES = ("cubic_spheres", "cubic_tori")


def _compile(
    curve: Curve, prefix: str = "curve", probe: bool = False, probe_solref: str | None = None
) -> mjcf.Physics:
    root = mjcf.RootElement(model="t")
    root.option.timestep = 0.001
    root.option.gravity = (0.0, 0.0, 0.0)
    add_curve_geoms(root.worldbody, curve, name_prefix=prefix)
    if probe:
        # A tip-sized sphere on three slide joints (body at the origin: qpos = position),
        # with the device tips' contact classes; like a tip it carries the contact's solref.
        body = root.worldbody.add("body", name="probe")
        for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
            body.add("joint", type="slide", axis=axis)
        geom = body.add(
            "geom",
            name="probe",
            type="sphere",
            size=[TIP_RADIUS],
            mass=0.03,
            contype=2,
            conaffinity=0,
            condim=1,
            priority=1,
        )
        if probe_solref is not None:
            geom.solref = probe_solref
    return mjcf.Physics.from_mjcf_model(root)


# --- the path -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTINS)
def test_spline_passes_through_every_control_point(name: str) -> None:
    c = builtin_curve(name)
    # 1e-9 m: the Newton inversion of arc length converges to ~1e-15 m; 1e-9 leaves room.
    np.testing.assert_allclose(c.point_at(c.control_arc_lengths), c.control_points, atol=1e-9)
    assert c.control_arc_lengths[-1] == pytest.approx(c.length, rel=1e-12)


@pytest.mark.parametrize("name", BUILTINS)
def test_primitives_are_equally_spaced_in_arc_length(name: str) -> None:
    """Arc length between neighbouring centres, recomputed independently, is L/(n-1)."""
    c = builtin_curve(name)
    pts = c.control_points
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    spline = CubicSpline(u, pts, axis=0, bc_type="not-a-knot")
    deriv = spline.derivative()
    # Parameter of each centre: nearest point of the independent spline on a dense grid,
    # refined by Newton's method on (S(t) - p) . S'(t) = 0.
    dense = np.linspace(0.0, u[-1], 20001)
    dist = np.linalg.norm(spline(dense)[None] - c.centres[:, None], axis=2)
    t = dense[np.argmin(dist, axis=1)]
    dd = spline.derivative(2)
    for _ in range(8):
        r, d1, d2 = spline(t) - c.centres, deriv(t), dd(t)
        g = np.sum(r * d1, axis=1)
        t = np.clip(t - g / (np.sum(d1 * d1, axis=1) + np.sum(r * d2, axis=1)), 0.0, u[-1])
    np.testing.assert_allclose(spline(t), c.centres, atol=1e-9)  # centres lie on the spline
    gaps = np.array(
        [
            quad(lambda x: np.linalg.norm(deriv(x)), a, b, epsabs=1e-13, epsrel=1e-12)[0]
            for a, b in zip(t[:-1], t[1:], strict=True)
        ]
    )
    # The brief's tolerance: equal spacing to 1e-6 relative.
    np.testing.assert_allclose(gaps, c.spacing, rtol=1e-6)
    assert c.spacing == pytest.approx(c.length / (c.count - 1))


def test_point_and_tangent_are_vectorised_and_tangents_unit() -> None:
    c = builtin_curve("sine_spheres")
    s = np.linspace(0.0, c.length, 12).reshape(3, 4)
    assert c.point_at(s).shape == (3, 4, 3)
    tan = c.tangent_at(s)
    np.testing.assert_allclose(np.linalg.norm(tan, axis=-1), 1.0, atol=1e-12)
    # The tangent is the derivative of the point along arc length (central difference,
    # h = 1e-6 m: truncation ~h^2 * curvature' ~ 1e-9, rounding ~1e-16/1e-6).
    h = 1e-6
    s1 = s.ravel()[1:-1]
    fd = (c.point_at(s1 + h) - c.point_at(s1 - h)) / (2 * h)
    np.testing.assert_allclose(fd, c.tangent_at(s1), atol=1e-6)
    np.testing.assert_allclose(c.sample(5), c.point_at(np.linspace(0, c.length, 5)))


def test_ride_offset_and_start_point() -> None:
    spheres = builtin_curve("cubic_spheres")
    assert spheres.ride_offset(TIP_RADIUS) == pytest.approx(spheres.radius + TIP_RADIUS)
    start = spheres.start_point(TIP_RADIUS)
    np.testing.assert_allclose(
        start, spheres.centres[0] + (spheres.radius + TIP_RADIUS) * spheres.touch_normal
    )
    tori = builtin_curve("cubic_tori")
    assert tori.ride_offset(TIP_RADIUS) == 0.0
    np.testing.assert_allclose(tori.start_point(), tori.control_points[0], atol=1e-12)


# --- the built-in curves ------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_curve_is_reachable_inside_both_devices_limits(name: str) -> None:
    c = builtin_curve(name)
    ride = c.ride_point_at(np.linspace(0.0, c.length, 400))
    for dev in (PHANTOM_15, PHANTOM_DESKTOP):
        theta = ik(dev, ride)
        # 1e-9 m: IK and FK are mutually exact to ~1e-15 inside the workspace.
        np.testing.assert_allclose(fk(dev, theta), ride, atol=1e-9)
        assert dev.in_limits(theta).all(), dev.name


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_curve_geometry_fits_the_design(name: str) -> None:
    """Start free of the primitives; sphere bumps touch; a tube's bore is clear everywhere."""
    c = builtin_curve(name)
    assert c.penetration(c.start_point()[None]).max() <= 1e-4
    assert c.length / 12.0 < 0.02  # traced in 12 s at under 20 mm/s
    if c.primitive == "sphere":
        assert c.spacing <= 2 * c.radius  # a continuous raised line
    else:
        bore = c.penetration(c.point_at(np.linspace(0, c.length, 1500)))
        # The tip on the path clears every wall by the design's clearance (snug: the
        # trainee's deviations must reach the wall), to 1 um.
        assert bore.max() <= -TUBE_CLEARANCE + 1e-6


def test_thesis_curves_have_the_thesis_counts_on_the_same_tip_path() -> None:
    spheres, tori = (builtin_curve(n) for n in THESIS_CURVES)
    assert (spheres.count, tori.count) == (39, 60)
    # Same tip trajectory: the tube's path is the line the tip rides on the spheres.
    s = np.linspace(0.0, spheres.length, 50)
    np.testing.assert_allclose(spheres.ride_point_at(s), tori.point_at(s), atol=1e-6)


def test_builtin_curve_unknown_name_lists_the_available_ones() -> None:
    with pytest.raises(CurveFileError, match="cubic_spheres"):
        builtin_curve("no_such_curve")


# --- validation ---------------------------------------------------------------------------


def _good_sphere() -> dict:
    return json.loads(asset_path("curves/cubic_spheres.json").read_text())


def _good_torus() -> dict:
    return json.loads(asset_path("curves/cubic_tori.json").read_text())


def _set(data: dict, key: str, value: object) -> dict:
    data[key] = value
    return data


def _drop(data: dict, key: str) -> dict:
    del data[key]
    return data


def _path(data: dict, fn) -> dict:
    data["path"] = fn(data["path"])
    return data


def _straight_up(data: dict) -> dict:
    # A path along +z with the touch normal along it: the start ride point lies inside
    # the sphere two places down the line.
    data["path"] = [[0.0, 0.0, z] for z in np.linspace(-0.03, 0.03, 7)]
    data["touch_normal"] = [0, 0, 1]
    return data


def _hairpin(data: dict) -> dict:
    # A tube bent into a hairpin 10 mm wide: the rings of the way back cut through the bore
    # of the way out (the start, 20 mm before the bend, stays clear).
    data["path"] = [
        [-0.04, 0.0, 0.0],
        [-0.02, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.005, 0.005, 0.0],
        [0.0, 0.01, 0.0],
        [-0.02, 0.01, 0.0],
    ]
    data["count"] = 40
    return data


# (id, how the file is broken, field the message must name, words it must contain)
BAD_FILES = [
    ("not_json", "{ not json", "(file)", "not valid JSON"),
    ("not_object", "[1, 2, 3]", "(file)", "JSON object"),
    ("duplicate_key", '{"name": "a", "name": "b"}', "name", "twice"),
    ("missing_field", lambda: _drop(_good_sphere(), "count"), "count", "missing"),
    ("unknown_field", lambda: _set(_good_sphere(), "colour", "red"), "colour", "unknown"),
    ("count_not_int", lambda: _set(_good_sphere(), "count", "39"), "count", "integer"),
    ("count_bool", lambda: _set(_good_sphere(), "count", True), "count", "integer"),
    ("count_float", lambda: _set(_good_sphere(), "count", 39.5), "count", "integer"),
    ("count_zero", lambda: _set(_good_sphere(), "count", 0), "count", "at least 1"),
    ("count_huge", lambda: _set(_good_sphere(), "count", 100000), "count", "at most"),
    ("name_empty", lambda: _set(_good_sphere(), "name", ""), "name", "non-empty"),
    ("description_type", lambda: _set(_good_sphere(), "description", 3), "description", "string"),
    (
        "primitive_unknown",
        lambda: _set(_good_sphere(), "primitive", "cube"),
        "primitive",
        "unknown primitive",
    ),
    ("size_not_object", lambda: _set(_good_sphere(), "size", 0.004), "size", "object"),
    ("size_missing_key", lambda: _set(_good_sphere(), "size", {}), "size.radius", "missing"),
    (
        "size_wrong_key",
        lambda: _set(_good_sphere(), "size", {"radius": 0.004, "r2": 1}),
        "size.r2",
        "unknown",
    ),
    (
        "radius_negative",
        lambda: _set(_good_sphere(), "size", {"radius": -0.004}),
        "size.radius",
        "positive",
    ),
    ("radius_zero", lambda: _set(_good_sphere(), "size", {"radius": 0}), "size.radius", "positive"),
    (
        "radius_string",
        lambda: _set(_good_sphere(), "size", {"radius": "4mm"}),
        "size.radius",
        "number",
    ),
    (
        "radius_nan",
        '{"name": "a", "primitive": "sphere", "count": 3, "size": {"radius": NaN},'
        ' "path": [[0,0,0],[0.01,0,0],[0.02,0,0],[0.03,0,0]]}',
        "size.radius",
        "finite",
    ),
    (
        "torus_sphere_size",
        lambda: _set(_good_torus(), "size", {"radius": 0.004}),
        "size.radius",
        "unknown",
    ),
    (
        "torus_minor_ge_major",
        lambda: _set(_good_torus(), "size", {"major_radius": 0.009, "minor_radius": 0.009}),
        "size.minor_radius",
        "smaller",
    ),
    (
        "torus_hole_too_small",
        lambda: _set(_good_torus(), "size", {"major_radius": 0.006, "minor_radius": 0.002}),
        "size",
        "hole",
    ),
    ("path_not_list", lambda: _set(_good_sphere(), "path", "cubic"), "path", "list"),
    ("too_few_points", lambda: _path(_good_sphere(), lambda p: p[:3]), "path", "at least 4"),
    (
        "point_not_3",
        lambda: _path(_good_sphere(), lambda p: p[:2] + [[0, 0]] + p[3:]),
        "path[2]",
        "3 numbers",
    ),
    (
        "point_infinite",
        '{"name": "a", "primitive": "sphere", "count": 3, "size": {"radius": '
        '0.004}, "path": [[0,0,0],[0.01,Infinity,0],[0.02,0,0],[0.03,0,0]]}',
        "path[1]",
        "finite",
    ),
    (
        "repeated_point",
        lambda: _path(_good_sphere(), lambda p: p[:5] + [p[4]] + p[5:]),
        "path[5]",
        "repeats",
    ),
    (
        "normal_zero",
        lambda: _set(_good_sphere(), "touch_normal", [0, 0, 0]),
        "touch_normal",
        "zero",
    ),
    (
        "normal_not_3",
        lambda: _set(_good_sphere(), "touch_normal", [0, 1]),
        "touch_normal",
        "3 numbers",
    ),
    (
        "out_of_reach",
        lambda: _path(_good_sphere(), lambda p: [[x + 0.5, y, z] for x, y, z in p]),
        "path",
        "out of its reach for the PHANToM",
    ),
    (
        "outside_limits",
        lambda: _path(_good_sphere(), lambda p: [[x, y, z + 0.05] for x, y, z in p]),
        "path",
        "outside its joint limits for the PHANToM Desktop",
    ),
    ("start_overlaps", lambda: _straight_up(_good_sphere()), "path", "tip's start"),
    ("tube_pinched", lambda: _hairpin(_good_torus()), "path", "pinched"),
]


@pytest.mark.parametrize(
    ("content", "field", "words"), [b[1:] for b in BAD_FILES], ids=[b[0] for b in BAD_FILES]
)
def test_bad_curve_file_gives_one_line_naming_file_and_field(
    tmp_path: Path, content: object, field: str, words: str
) -> None:
    path = tmp_path / "bad_curve.json"
    text = content if isinstance(content, str) else json.dumps(content(), indent=1)
    path.write_text(text)
    with pytest.raises(CurveFileError) as info:
        load_curve(path)
    err = info.value
    assert isinstance(err, InputError) and err.exit_code == 2
    msg = str(err)
    assert "\n" not in msg
    assert str(path) in msg
    assert f"field '{field}'" in msg
    assert words in msg, msg


def test_missing_curve_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.json"
    with pytest.raises(CurveFileError, match=r"nowhere\.json: field '\(file\)': no such file"):
        load_curve(path)


def test_curve_from_dict_accepts_a_hand_written_minimal_file() -> None:
    c = curve_from_dict(
        {
            "name": "line",
            "primitive": "sphere",
            "count": 11,  # 6 mm apart: the 6 mm spheres touch (no gap)
            "size": {"radius": 0.003},
            "path": [
                [-0.03, 0.0, -0.007],
                [-0.01, 0.0, -0.007],
                [0.01, 0.0, -0.007],
                [0.03, 0.0, -0.007],
            ],
        }
    )
    np.testing.assert_allclose(c.touch_normal, [0, 0, 1])  # the documented default
    assert c.length == pytest.approx(0.06, rel=1e-12)  # a straight spline stays straight


# --- geoms --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", THESIS_CURVES)
def test_geoms_compile_with_names_classes_and_places(name: str) -> None:
    c = builtin_curve(name)
    physics = _compile(c, prefix="cv")
    m = physics.model.ptr
    per = 1 if c.primitive == "sphere" else TORUS_SEGMENTS
    assert m.ngeom == c.count * per
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    if c.primitive == "sphere":
        assert names == [f"cv_sphere_{i:02d}" for i in range(c.count)]
        np.testing.assert_allclose(physics.data.geom_xpos, c.centres, atol=1e-9)
        np.testing.assert_allclose(m.geom_size[:, 0], c.radius)
    else:
        assert names == [
            f"cv_torus_{i:02d}_seg_{j:02d}" for i in range(c.count) for j in range(TORUS_SEGMENTS)
        ]
        assert (m.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE).all()
    assert (m.geom_contype == int(CURVE_CONTACT["contype"])).all()
    assert (m.geom_conaffinity == int(CURVE_CONTACT["conaffinity"])).all()
    assert (m.geom_condim == 1).all() and (m.geom_group == 1).all()


def test_each_torus_ring_lies_across_the_path_tangent() -> None:
    """Every capsule of torus i sits in the plane through centre i normal to tangent i."""
    c = builtin_curve("cubic_tori")
    physics = _compile(c)
    xpos = physics.data.geom_xpos.reshape(c.count, TORUS_SEGMENTS, 3)
    axis = physics.data.geom_xmat.reshape(c.count, TORUS_SEGMENTS, 3, 3)[..., 2]
    rel = xpos - c.centres[:, None]
    # The MJCF stores 9 significant digits: ~1e-10 m on 6 cm coordinates, so 1e-9 m for
    # positions and, over a 4.7 mm chord, 1e-7 for the capsule axes' direction.
    assert np.abs(np.einsum("csk,ck->cs", rel, c.tangents)).max() < 1e-9
    assert np.abs(np.einsum("csk,ck->cs", axis, c.tangents)).max() < 1e-7
    mid = np.linalg.norm(rel, axis=2)  # capsule centres: the chords' midpoints
    c_n = math.cos(math.pi / TORUS_SEGMENTS)
    np.testing.assert_allclose(mid, 2 * c.major_radius * c_n / (1 + c_n), rtol=1e-8)


def test_quat_z_to_turns_z_onto_the_direction() -> None:
    rng = np.random.default_rng(3)
    d = rng.normal(size=(200, 3))
    d = np.concatenate([d / np.linalg.norm(d, axis=1, keepdims=True), [[0, 0, 1], [0, 0, -1]]])
    out = np.zeros(3)
    for q, t in zip(quat_z_to(d), d, strict=True):
        mujoco.mju_rotVecQuat(out, np.array([0.0, 0.0, 1.0]), q)
        np.testing.assert_allclose(out, t, atol=1e-12)


def test_capsule_ring_stays_within_the_stated_bound_of_the_torus() -> None:
    """|sdf(capsule ring) - sdf(torus)| <= R (1 - cos(pi/N)) / (1 + cos(pi/N)), and is tight."""
    c = builtin_curve("cubic_tori")
    ends, radius = torus_capsules(c)
    rng = np.random.default_rng(0)
    i = rng.integers(0, c.count, 4000)
    # Points within 3 mm of the wall of random tori (inside the hole, outside, around).
    local = rng.normal(size=(4000, 3))
    local /= np.linalg.norm(local, axis=1, keepdims=True)
    pts = c.centres[i] + rng.uniform(0.0, c.major_radius + 3e-3, (4000, 1)) * local
    a, b = ends[i, :, 0], ends[i, :, 1]  # (k, N, 3)
    ab = b - a
    h = np.clip(
        np.einsum("knj,knj->kn", pts[:, None] - a, ab) / np.einsum("knj,knj->kn", ab, ab), 0.0, 1.0
    )
    d_caps = np.linalg.norm(pts[:, None] - a - h[..., None] * ab, axis=2).min(1) - radius
    d_torus = torus_sdf(pts - c.centres[i], c.tangents[i], c.major_radius, c.minor_radius)
    bound = torus_ring_deviation(c.major_radius)
    err = np.abs(d_caps - d_torus)
    assert err.max() <= bound + 1e-12
    assert err.max() > 0.8 * bound  # the bound is tight: the formula is the real error


def test_mujoco_contact_depth_matches_the_analytic_torus_within_the_bound() -> None:
    """A tip-sized probe at a known analytic depth: MuJoCo's deepest contact agrees."""
    c = builtin_curve("cubic_tori")
    physics = _compile(c, probe=True)
    m, d = physics.model.ptr, physics.data.ptr
    probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    rng = np.random.default_rng(1)
    bound = torus_ring_deviation(c.major_radius)
    for _ in range(100):
        k = int(rng.integers(5, c.count - 5))
        u = np.cross(c.tangents[k], rng.normal(size=3))
        u /= np.linalg.norm(u)
        pos = c.centres[k] + rng.uniform(0.0, 0.0045) * u  # up to 1.5 mm into the wall
        d.qpos[:] = pos
        mujoco.mj_forward(m, d)
        got = max((-con.dist for con in d.contact[: d.ncon] if probe in con.geom), default=0.0)
        want = max(c.penetration(pos[None])[0].max(), 0.0)
        assert abs(got - want) <= bound + 1e-9


@pytest.mark.parametrize("direction_deg", [0.0, 90.0, 200.0, 315.0])
@pytest.mark.parametrize("where", [0.3, 0.5, 0.8])
def test_probe_pushed_outward_with_2n_stays_inside_the_tube(
    where: float, direction_deg: float
) -> None:
    """A 2 N push across the tube is held by the wall.

    Contact: MuJoCo's default solref form with a 4 ms time constant (the default 20 ms lets
    a 30 g probe sink 4.3 mm into the wall under 2 N and slip out under 5 N).
    """
    c = builtin_curve("cubic_tori")
    physics = _compile(c, probe=True, probe_solref="0.004 1")
    m, d = physics.model.ptr, physics.data.ptr
    s = where * c.length
    start, tangent = c.point_at(np.array([s]))[0], c.tangent_at(np.array([s]))[0]
    e1 = np.cross(tangent, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(tangent, e1)
    a = math.radians(direction_deg)
    push = math.cos(a) * e1 + math.sin(a) * e2
    d.qpos[:] = start
    d.qfrc_applied[:] = 2.0 * push
    far = 0.0
    deepest = 0.0
    for _ in range(1500):
        mujoco.mj_step(m, d)
        far = max(far, float(np.linalg.norm(d.qpos - c.centres, axis=1).min()))
        deepest = max(deepest, float(c.penetration(d.qpos[None]).max()))
    hole = c.major_radius - c.minor_radius
    assert np.isfinite(d.qpos).all()
    # It reached the wall (the centre went past the tip-touches-wall distance) ...
    assert far > hole - TIP_RADIUS
    # ... was held within the project's 2 mm penetration limit ...
    assert deepest < 2e-3
    # ... and never got through: the tip's centre stayed inside the ring circle, which it
    # would have to cross to leave between two rings.
    assert far < c.major_radius


def test_readme_example_is_a_valid_curve_file(tmp_path: Path) -> None:
    readme = Path(__file__).resolve().parents[1] / "assets" / "curves" / "README.md"
    text = readme.read_text()
    example = text.split("```json\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "my_line.json"
    path.write_text(example)
    c = load_curve(path)
    assert (c.name, c.primitive, c.count) == ("my_line", "sphere", 21)
    assert c.spacing <= 2 * c.radius


def _mutations(rng: np.random.Generator) -> list[str]:
    """Texts of curve files broken at random: wrong types, odd numbers, cut-off text."""
    odd = [
        None,
        True,
        "x",
        [],
        {},
        [1, 2],
        -1,
        0,
        1e308,
        -1e308,
        10**400,
        1e-320,
        3.5,
        float("nan"),
        float("inf"),
        [[0, 0, 0]] * 5,
        {"radius": [0.004]},
    ]
    out = []
    for k in range(240):
        base = _good_sphere() if k % 2 else _good_torus()
        kind = k % 6
        if kind == 0:  # a field replaced by an odd value
            key = str(rng.choice(list(base) + ["touch_normal", "extra"]))
            base[key] = odd[int(rng.integers(len(odd)))]
        elif kind == 1:  # one coordinate replaced
            i, j = int(rng.integers(len(base["path"]))), int(rng.integers(3))
            base["path"][i][j] = odd[int(rng.integers(len(odd)))]
        elif kind == 2:  # path scaled: millimetres for metres, or shrunk, or shifted
            f = float(rng.choice([1000.0, 1e-6, -1.0, 3.0]))
            base["path"] = [[f * v + float(rng.normal(0, 0.02)) for v in p] for p in base["path"]]
        elif kind == 3:  # sizes
            base["size"] = {
                key: float(rng.choice([-1.0, 0.0, 1e-9, 0.05, 2.0, 1e300])) for key in base["size"]
            }
        elif kind == 4:  # random points
            n = int(rng.integers(0, 9))
            base["path"] = rng.normal(0.0, float(rng.choice([0.01, 0.1])), (n, 3)).tolist()
        text = json.dumps(base)
        if kind == 5:  # cut-off or garbled text
            cut = int(rng.integers(0, len(text)))
            text = text[:cut] + str(rng.choice(["", "}", "]]", "\x00", "NaN"]))
        out.append(text)
    return out


def test_fuzzed_curve_files_load_or_fail_with_a_clean_one_line_error(tmp_path: Path) -> None:
    rng = np.random.default_rng(2024)
    path = tmp_path / "fuzz.json"
    failed = 0
    for text in _mutations(rng):
        path.write_text(text)
        try:
            load_curve(path)
        except CurveFileError as err:
            failed += 1
            msg = str(err)
            assert msg.startswith(f"{path}: field '") and "\n" not in msg, msg
    assert failed > 150  # most mutations are caught (some, e.g. a 3x scale, may be valid)


def test_the_watchdogs_torus_depth_is_the_curves_torus_distance() -> None:
    from telehaptic_mj.engine.watchdog import watch_geometry, watch_kernel
    from telehaptic_mj.world.curves import torus_distance

    rng = np.random.default_rng(7)
    rel = rng.normal(scale=0.01, size=(50, 3))
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    want = np.array([torus_distance(*r, *a, 0.009, 0.003) for r, a in zip(rel, axis, strict=True)])
    assert np.array_equal(torus_sdf(rel, axis, 0.009, 0.003), want)

    class Tori:  # one torus at the origin, as watch_geometry reads a curve
        primitive = "torus"
        centres = np.zeros((1, 3))
        tangents = np.array([[0.0, 0.0, 1.0]])
        radius, major_radius, minor_radius = None, 0.05, 0.02

    geometry = watch_geometry(Tori())
    tip_r = geometry[-1]
    qvel = np.zeros((1, 3))
    tips = np.array([0])
    skip = np.zeros(1, dtype=bool)
    # Tips just past and just short of the watchdog's penetration bound, in the ring's plane.
    for depth, flagged in ((0.0101, True), (0.0099, False)):
        d = tip_r - depth  # the torus distance of the tip's centre
        x = np.array([[[0.05 + 0.02 + d, 0.0, 0.0]]])
        assert np.isclose(torus_distance(*x[0, 0], 0.0, 0.0, 1.0, 0.05, 0.02), d)
        assert watch_kernel(qvel, x, tips, skip, geometry) == flagged
