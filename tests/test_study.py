"""The simulated user study: deterministic for a seed, a difference between conditions
only where the trainee model gives one, and the DTW shape error against closed forms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.experiments.cases import curve_pair
from telehaptic_mj.studies import study


@pytest.fixture(scope="module")
def pair():
    return curve_pair()


def test_a_study_is_deterministic_for_a_seed(pair) -> None:
    a = study.explore(*pair, "spheres", study.POPULATIONS["novice"], (4, 5), time_limit=3.0)
    b = study.explore(*pair, "spheres", study.POPULATIONS["novice"], (4, 5), time_limit=3.0)
    for key in ("time", "losses", "loss_time", "rms_deviation", "dtw"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    c = study.explore(*pair, "spheres", study.POPULATIONS["novice"], (6, 7), time_limit=3.0)
    assert not np.array_equal(a.rms_deviation, c.rms_deviation)  # other users differ


def test_a_user_is_the_same_in_a_batch_or_alone(pair) -> None:
    both = study.explore(*pair, "tube", study.POPULATIONS["experienced"], (1, 2),
                         time_limit=2.0)
    alone = study.explore(*pair, "tube", study.POPULATIONS["experienced"], (2,), time_limit=2.0)
    assert both.rms_deviation[1] == alone.rms_deviation[0]


STEADY = dataclasses.replace(study.POPULATIONS["experienced"], name="steady", drift=0.0,
                             heading=0.0, spread=0.0)
"""A trainee who never strays: nothing for a tube or a field to catch."""
SLOPPY = dataclasses.replace(study.POPULATIONS["novice"], name="sloppy", drift=0.006,
                             spread=0.0)
"""A trainee who drifts 6 mm across the line (std): off the spheres now and then."""


def test_without_losses_the_field_changes_nothing_and_the_tube_drags(pair) -> None:
    t = {c: study.explore(*pair, c, STEADY, (0,), time_limit=20.0) for c in study.CONDITIONS}
    for c in study.CONDITIONS:
        assert t[c].done.all() and t[c].losses.sum() == 0
    base = t["spheres"].time[0]
    # The curve at the user's 20 mm/s takes 7.8 s, plus the start from rest.
    assert base == pytest.approx(pair[0].length / STEADY.speed, rel=0.1)
    # On the line the field is zero (a tip pressed into the spheres is on its ribbon):
    # the same time to within a few steps.
    assert t["field"].time[0] == pytest.approx(base, abs=0.05)
    # The bore is not free: the tip grazes the rings' inner edges and their contact
    # damping takes speed, so the tube is slower for a trainee it has nothing to catch.
    assert t["tube"].time[0] > base


def test_a_drifting_trainee_loses_the_spheres_and_not_the_tube(pair) -> None:
    seeds = (0, 1, 2)
    sph = study.explore(*pair, "spheres", SLOPPY, seeds, time_limit=40.0)
    tube = study.explore(*pair, "tube", SLOPPY, seeds, time_limit=40.0)
    assert sph.losses.sum() >= 3 and tube.losses.sum() == 0
    assert tube.time.mean() < sph.time.mean()
    assert tube.rms_deviation.max() < sph.rms_deviation.min()


def test_dtw_of_a_path_is_zero_to_itself_and_the_offset_to_a_parallel_copy() -> None:
    s = np.linspace(0.0, 1.0, 60)
    a = np.stack([s, np.sin(3 * s), 0 * s], axis=1)
    assert study.dtw_distance(a, a) == 0.0
    # A copy 2 mm away along z at every point: every aligned pair is 2 mm apart.
    assert study.dtw_distance(a, a + [0, 0, 0.002]) == pytest.approx(0.002, rel=1e-12)
    # The same path traced with another timing (points bunched at the start) aligns
    # to within the sampling: the mean distance is under half a sample spacing.
    warped = np.stack([s**2, np.sin(3 * s**2), 0 * s], axis=1)
    spacing = np.linalg.norm(np.diff(a, axis=0), axis=1).max()
    assert study.dtw_distance(warped, a) < 0.5 * spacing


def test_the_command_prints_the_table_beside_the_thesis(capsys, tmp_path) -> None:
    png = tmp_path / "fig515.png"
    assert main(["study", "--users", "1", "--time-limit", "1", "--figure", str(png)]) == 0
    out = capsys.readouterr().out
    for word in ("experienced", "novice", "spheres", "tube", "field", "19 %", "25 %"):
        assert word in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
