"""Plausibility: physically absurd runs are marked suspect, plausible ones are not.

Claims: the check flags a synthetic sustained limit cycle and none of a decaying ring, a
noise of the same size, slow motion or one-off smooth pushes; a tip outside the reachable
box and an error beyond the curve's span are flagged; every case on seeds 0-2 is not
suspect (3 s runs, and one full 12 s pass of case 3); a stiff trainee (5 kN/m, in range)
is suspect in the sweep and in ``run`` (exit 3, the reason on stderr, the JSON marked).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.devices.closedform import fk
from telehaptic_mj.devices.params import DEVICES
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments import experiment
from telehaptic_mj.experiments import plausibility as P
from telehaptic_mj.experiments.cases import CASES, case_config, curve_pair

DT = 1e-3
T = np.arange(0.0, 6.0, DT)
SLOW = 0.002 + 0.001 * np.sin(2 * np.pi * 0.1 * T)
"""[m] A slowly varying tracking error, as a moving master and a smooth hand give."""


def _cycle(series: np.ndarray) -> str | None:
    return P.limit_cycle(series[None, :], DT)[0]


def test_a_sustained_12_hz_oscillation_of_3_mm_is_a_limit_cycle_with_its_period() -> None:
    why = _cycle(SLOW + 0.003 * np.sin(2 * np.pi * 12.0 * T))
    assert why is not None and "limit cycle" in why
    # The period named is the oscillation's, 1/12 s, to a few samples.
    period_ms = float(why.split("period of ")[1].split(" ms")[0])
    assert abs(period_ms - 1e3 / 12.0) < 3.0


def test_a_250_hz_chatter_of_2_mm_is_a_limit_cycle() -> None:
    assert _cycle(SLOW + 0.002 * np.sign(np.sin(2 * np.pi * 250.0 * T))) is not None


def test_an_oscillation_that_rings_down_is_not_a_limit_cycle() -> None:
    assert _cycle(SLOW + 0.003 * np.exp(-T / 0.5) * np.sin(2 * np.pi * 12.0 * T)) is None


def test_a_sustained_oscillation_below_the_amplitude_is_not_a_limit_cycle() -> None:
    # 0.5 mm RMS (0.7 mm amplitude) stays under the 1 mm RMS threshold.
    assert _cycle(SLOW + 0.0007 * np.sin(2 * np.pi * 12.0 * T)) is None


def test_white_noise_of_the_same_size_is_not_a_limit_cycle() -> None:
    rng = np.random.default_rng(0)
    assert _cycle(SLOW + 0.003 * rng.standard_normal(T.size)) is None


def test_one_off_smooth_pushes_and_slow_motion_are_not_a_limit_cycle() -> None:
    # Pushes like the trainee's: 0.6 s raised-cosine bumps of 10 mm at irregular times.
    pushes = np.zeros_like(T)
    for start in (0.7, 2.1, 3.2, 4.9):
        u = (T - start) / 0.6
        inside = (u >= 0) & (u <= 1)
        pushes[inside] += 0.005 * (1 - np.cos(2 * np.pi * u[inside]))
    assert _cycle(SLOW + pushes) is None
    assert _cycle(SLOW) is None


def test_a_decimated_series_is_judged_as_the_full_one() -> None:
    full = SLOW + 0.003 * np.sin(2 * np.pi * 12.0 * T)
    assert P.limit_cycle(full[None, ::4], 4 * DT)[0] is not None
    assert P.limit_cycle(SLOW[None, ::4], 4 * DT)[0] is None


def _reasons(err: np.ndarray, tips: np.ndarray, limit: float = 0.1) -> list[str | None]:
    box = P.workspace_box(DEVICES["phantom15"])
    return P.suspect_reasons(err, tips, DT, limit, box)


def test_the_workspace_box_holds_the_forward_kinematics_of_the_joint_limits() -> None:
    p = DEVICES["phantom15"]
    lo, hi = P.workspace_box(p)
    # An independent sample (another seed) of poses in the limits lies in the box, but for
    # the faces the first sample only approached (well under the 5 mm margin).
    tips = fk(p, p.sample_in_limits(np.random.default_rng(7), 5000))
    assert (tips >= lo - 0.002).all() and (tips <= hi + 0.002).all()
    # The box is no wider than the arm's reach l1 + l2 either way, in every direction.
    assert ((hi - lo) <= 2 * (p.l1 + p.l2)).all()


def test_a_tip_outside_the_workspace_and_an_error_beyond_the_bound_are_suspect() -> None:
    p = DEVICES["phantom15"]
    inside = fk(p, np.zeros(3))
    n = 800
    tips = np.repeat(inside[None, None, :], 3, axis=0).repeat(n, axis=1)
    err = np.full((3, n), 0.001)
    tips[1, 500] = [0.0, 0.0, 1.0]  # 1 m from the base: beyond any reach
    err[2, 300] = 0.15  # beyond a 0.1 m bound
    why = _reasons(err, tips)
    assert why[0] is None
    assert why[1] is not None and "workspace" in why[1] and "0.500 s" in why[1]
    assert why[2] is not None and "150 mm" in why[2] and "100 mm" in why[2]


def test_the_error_bound_is_the_span_of_the_thesis_curve() -> None:
    spheres, _ = curve_pair()
    pts = spheres.control_points
    # The thesis's cubic spans 120 x 80 mm in its plane: a diagonal of 144 mm.
    span = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    assert P.error_bound(spheres) == pytest.approx(span, rel=0.02)


@pytest.mark.parametrize("key", list(CASES))
def test_no_case_on_seeds_0_to_2_is_suspect(key: str) -> None:
    # 3 s: the first part of the pass, long enough for the 2 s limit-cycle window.
    result = simulate(case_config(key, duration=3.0, seeds=(0, 1, 2)))
    assert result.failure is None
    assert P.check_run(result) == [None, None, None]


def test_a_full_12_s_pass_of_case_3_on_seeds_0_to_2_is_not_suspect() -> None:
    result = simulate(case_config("3", seeds=(0, 1, 2)))
    assert result.failure is None and P.check_run(result) == [None, None, None]


def _call(argv: Sequence[str]) -> int:
    return main(list(argv))


def test_sweep_marks_a_stiff_trainee_suspect_with_the_reason(tmp_path: Path, capsys) -> None:
    out = tmp_path / "s.csv"
    rc = _call(["sweep", "--case", "3", "--param", "trainee_k=5000", "--duration", "2",
                "--jobs", "1", "--quiet", "--out", str(out)])
    assert rc == 3
    import csv

    rows = list(csv.DictReader(out.open()))
    assert rows[0]["status"] == "suspect" and "exceeds" in rows[0]["error"]
    assert "suspect" in capsys.readouterr().err


def test_run_exits_3_on_a_suspect_run_and_still_writes_its_json(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    original = experiment.case_config

    def stiff(key, curves=None, **overrides):
        c = original(key, curves, **overrides)
        return dataclasses.replace(c, trainee=dataclasses.replace(c.trainee, stiffness=5000.0))

    monkeypatch.setattr(experiment, "case_config", stiff)
    out = tmp_path / "r.json"
    rc = _call(["run", "--case", "3", "--duration", "2", "--no-probe", "--quiet",
                "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 3
    assert len(err.splitlines()) == 1 and "case 3: suspect" in err and "exceeds" in err
    doc = json.loads(out.read_text())
    assert doc["status"] == "suspect" and doc["cases"]["3"]["status"] == "suspect"
    assert "exceeds" in doc["cases"]["3"]["suspect"]


def _too_fast_curve(path: Path) -> Path:
    """The zig-zag that y = 0.02 sin(2 pi x / 0.01) becomes sampled every 2.5 mm of x over
    [-60, 60] mm: 20 mm up and down every 2.5 mm, a 974 mm path in a 120 mm box (written
    here, not by ``telehaptic curve``, which may refuse the formula)."""
    x = np.linspace(-0.06, 0.06, 49)
    y = 0.02 * np.sin(2 * np.pi * x / 0.01)
    data = {"name": "too_fast", "description": "a zig-zag faster than the task allows",
            "primitive": "sphere", "count": 237, "size": {"radius": 0.004},
            "touch_normal": [0.0, 0.0, 1.0],
            "path": [[float(a), float(b), -0.008] for a, b in zip(x, y, strict=True)]}
    path.write_text(json.dumps(data))
    return path


def test_run_case_3_alone_on_a_too_fast_curve_exits_3_suspect_with_the_reason(
    tmp_path: Path, capsys
) -> None:
    """Measured: 13.7 mm RMS tip error (40 mm largest), the command saturated 46 % of the
    steps. Judged on its own: case 2's chatter reference is run for it."""
    curve = _too_fast_curve(tmp_path / "fast.json")
    out = tmp_path / "r.json"
    rc = _call(["run", "--case", "3", "--curve", str(curve), "--no-probe", "--quiet",
                "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 3
    assert "case 3: suspect" in err and "primitive" in err
    case = json.loads(out.read_text())["cases"]["3"]
    assert case["status"] == "suspect" and "not on the curve" in case["suspect"]
    assert case["chatter_free"] is False  # no case 2 in the run, its reference was run


def test_an_rms_error_beyond_the_primitive_and_a_saturated_run_are_suspect() -> None:
    p = DEVICES["phantom15"]
    n = 800
    tips = np.repeat(fk(p, np.zeros(3))[None, None, :], 3, axis=0).repeat(n, axis=1)
    err = np.full((3, n), 0.001)
    err[1] = 0.006  # 6 mm RMS on a 4 mm sphere
    sat = np.array([0.0, 0.0, 0.5])
    box = P.workspace_box(p)
    why = P.suspect_reasons(err, tips, DT, 0.1, box, saturated=sat, feature=0.004)
    assert why[0] is None
    assert why[1] is not None and "6 mm" in why[1] and "4 mm" in why[1]
    assert why[2] is not None and "50 %" in why[2]
    # At the threshold, not beyond it: not suspect.
    edge = P.suspect_reasons(err[:1], tips[:1], DT, 0.1, box,
                             saturated=np.array([P.SUSPECT_SATURATION]), feature=0.004)
    assert edge == [None]


def test_the_chatter_verdict_of_a_case_run_alone_needs_no_case_2() -> None:
    alone = experiment.run_cases(("3pd",), duration=3.0, seeds=(0,))
    verdict = experiment.chatter(alone)
    assert verdict["3pd"] is not None
    with_2 = experiment.run_cases(("2", "3pd"), duration=3.0, seeds=(0,))
    assert experiment.chatter(with_2)["3pd"] == verdict["3pd"]
    assert alone[0].reference_torque_step == with_2[0].summary["rms_torque_step_n_m"]
