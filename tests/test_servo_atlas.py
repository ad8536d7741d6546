"""The Z-width atlas and the cases agree: along a grid of wall stiffnesses, the first one the
cases' servo rendering cannot hold stably (the watchdog or the limit-cycle check) is the
atlas's first unstable wall, at the same pose and hand, to within one step of its grid."""

from __future__ import annotations

import numpy as np

from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.params import PHANTOM_15
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.metrics import case_metrics, summarize
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.studies.zwidth import UNSTABLE, ZWidthSettings, run_zwidth
from telehaptic_mj.world.contact import ContactParams

GRID = tuple(1000.0 * np.geomspace(1.0, 20.0, 8)[1:5])
"""[N/m] Four points of the atlas's grid 1:20 N/mm, 8 log-spaced (1.5 to 5.5 N/mm),
around both boundaries."""
DAMPING = 2.0
"""[N s/m] A damping the servo can render (docs/rendering.md)."""


def _first(flags: list[bool]) -> int:
    """The index of the first True (len when none)."""
    return next((i for i, f in enumerate(flags) if f), len(flags))


def test_the_cases_servo_boundary_is_the_atlases_to_within_its_grid() -> None:
    base = case_config("3", render="servo")
    curve = base.curve
    # The atlas at the pose in the middle of the cases' path, with the cases' trainee hand,
    # pushing along -touch_normal (into the spheres).
    middle = curve.ride_point_at(np.array([0.5 * curve.length]))[0]
    theta0 = tuple(float(t) for t in closedform.ik(PHANTOM_15, middle))
    assert np.allclose(curve.touch_normal, (0.0, 0.0, 1.0))
    atlas = run_zwidth(ZWidthSettings(device="phantom15", stiffness=GRID, damping=(DAMPING,),
                                      theta0=theta0, hand=base.trainee, push_direction="-z"),
                       nthread=1)
    atlas_bad = _first(list(atlas.classes == UNSTABLE))
    case_bad = []
    for k in GRID:
        result = simulate(case_config("3", render="servo", contact=ContactParams(k, DAMPING)),
                          bounded=True)
        m = summarize(case_metrics(result))
        case_bad.append(result.failure is not None or m["limit_cycle_s"] is not None)
    first = _first(case_bad)
    # Both boundaries are inside the grid, and every wall past a case's first unstable one
    # is unstable too (a boundary, not noise).
    assert 0 < atlas_bad < len(GRID) and 0 < first < len(GRID)
    assert all(case_bad[first:])
    assert abs(first - atlas_bad) <= 1, (GRID, atlas.classes, case_bad)
