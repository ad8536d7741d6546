"""The benchmark and the sweeps.

Claims: the bare run of the benchmark retraces the loop's trajectory exactly (so it makes
the same contacts), the command reports every number beside its target and writes them as
JSON; a sweep runs the product grid, checks every value before running, keeps a failing
point as a failed row and goes on, gives the same rows on one process or two, and an
interrupted sweep writes its finished points. Runs are 1.1-1.2 s (valid with holds of up to
0.5 s at each end) to keep the file fast.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from sweep_stubs import InterruptAfterFirst

from telehaptic_mj.benchmarks.bench import Check
from telehaptic_mj.cli import main
from telehaptic_mj.errors import OptionError
from telehaptic_mj.sweeps.grid import PARAMS, csv_text, flatten, parse_param
from telehaptic_mj.sweeps.sweep import _curves, make_spec, point_config, run_sweep

# Timing-dependent columns: everything else must match between two runs of one point.
TIMING = {"wall_s", "realtime_factor"}


def _call(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


# --- benchmark --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, str]:
    """One ``telehaptic bench`` of case 2 for 1.2 s with a 3-entry profile, the start-up and
    a batch of 3: (JSON, stdout)."""
    import contextlib

    out_json = tmp_path_factory.mktemp("bench") / "bench.json"
    argv = ["bench", "--case", "2", "--duration", "1.2", "--profile", "3", "--batch", "3",
            "--json", str(out_json)]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = _call(argv)
    assert rc == 0
    return json.loads(out_json.read_text()), buf.getvalue()


def test_bare_replay_retraces_the_loop_exactly_so_contacts_are_the_same(
    bench_run: tuple[dict, str],
) -> None:
    doc, _ = bench_run
    # MuJoCo is deterministic: the same model, state and inputs give the same bits.
    assert doc["replay_max_qpos_error"] == 0.0
    assert doc["loop_contact_fraction"] > 0.5  # the run does touch the curve
    # The loop sees a step's contact at the next step; shifted by one, every step agrees.
    assert doc["contact_steps_agree"] == 1.0
    assert abs(doc["loop_contact_fraction"] - doc["bare_contact_fraction"]) <= 1.5 / doc["steps"]


def test_bench_reports_each_number_beside_its_target(bench_run: tuple[dict, str]) -> None:
    doc, printed = bench_run
    assert doc["steps"] == 1200
    assert doc["loop_us_per_step"] == pytest.approx(1e6 * doc["loop_s"] / doc["steps"])
    assert doc["realtime_factor"] == pytest.approx(doc["simulated_s"] / doc["loop_s"])
    assert doc["loop_over_bare"] == pytest.approx(doc["loop_s"] / doc["bare_s"])
    targets = doc["targets"]
    assert targets["realtime_factor"]["target"] == 60.0
    assert targets["realtime_factor_recording"]["target"] == 10.0
    assert targets["loop_over_bare"]["target"] == 1.5
    assert targets["startup_s"]["target"] == 0.5
    assert targets["batch_3_fraction_of_bare"]["target"] == 0.8
    for name in ("realtime_factor", "loop_over_bare", "startup_s", "batch_3_fraction_of_bare"):
        assert targets[name]["status"] in ("PASS", "MISS")
        assert targets[name]["status"] in printed
    assert doc["recording_s"] > 0 and doc["recording_bytes"] > 0
    assert targets["realtime_factor_recording"]["status"] in ("PASS", "MISS")
    top = doc["profile"]["top"]
    assert len(top) == 3
    assert [r["own_us"] for r in top] == sorted((r["own_us"] for r in top), reverse=True)


def test_bench_times_the_start_up_of_fresh_processes(bench_run: tuple[dict, str]) -> None:
    doc, printed = bench_run
    runs = doc["startup_runs_s"]
    assert len(runs) == 3 and all(r > 0 for r in runs)
    assert doc["startup_s"] == sorted(runs)[1]  # the median of three
    # A fresh interpreter importing numpy and MuJoCo cannot reach a step in under 50 ms.
    assert min(runs) > 0.05
    assert "start-up to the first step" in printed


def test_batched_bare_replay_retraces_every_simulation_of_the_batch(
    bench_run: tuple[dict, str],
) -> None:
    doc, printed = bench_run
    (b,) = doc["batches"]
    assert b["n_sim"] == 3 and b["nthread"] == 2 and b["steps"] == 1200
    # The bare batch replays each simulation's own inputs: the same states, bit for bit.
    assert b["replay_max_qpos_error"] == 0.0
    assert b["fraction_of_bare"] == pytest.approx(b["bare_s"] / b["loop_s"])
    assert b["realtime_factor"] == pytest.approx(3 * 1.2 / b["loop_s"])
    assert "batch of 3 on 2 threads" in printed


@pytest.mark.parametrize(
    ("value", "target", "at_least", "status"),
    [
        (25.0, 20.0, True, "PASS"),
        (15.0, 20.0, True, "MISS"),
        (2.0, 3.0, False, "PASS"),
        (4.0, 3.0, False, "MISS"),
        (None, 10.0, True, "N/A"),
    ],
)
def test_check_compares_against_its_target_in_the_stated_direction(
    value: float | None, target: float, at_least: bool, status: str
) -> None:
    assert Check("x", value, target, at_least).status == status


def test_bench_rejects_a_bad_duration_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert _call(["bench", "--duration", "nan"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--duration" in err


# --- sweep: grid and checks -------------------------------------------------------------------


def test_unknown_parameter_lists_every_valid_name() -> None:
    with pytest.raises(OptionError) as info:
        parse_param("stiffness=1,2")
    for name in PARAMS:
        assert name in str(info.value)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("lam=0.9,0", "out of range"),
        ("lam=1.5", "(0, 1]"),
        ("contact_k=-0.1", "out of range"),
        ("contact_b=nan", "out of range"),
        ("kp_scale=1,x", "not a number"),
        ("push_force=", "not a number"),
        ("lam=0.9,0.9", "twice"),
        ("lam", "NAME=V1,V2"),
    ],
)
def test_bad_parameter_values_are_rejected_naming_the_parameter(text: str, words: str) -> None:
    with pytest.raises(OptionError) as info:
        parse_param(text)
    msg = str(info.value)
    assert words in msg and "\n" not in msg
    assert msg.startswith(f"--param {text.partition('=')[0]}")


def test_grid_is_the_product_in_order_with_seeds_innermost() -> None:
    spec = make_spec(
        ["2", "3"],
        [parse_param("contact_k=0.3,0.6,1.2"), parse_param("lam=0.95,0.98")],
        [0, 1],
        2.0,
    )
    points = spec.points()
    assert len(points) == 2 * 3 * 2 * 2
    assert [p.index for p in points] == list(range(len(points)))
    assert (points[0].case, points[0].seed, points[0].params) == (
        "2",
        0,
        (("contact_k", 0.3), ("lam", 0.95)),
    )
    assert points[1].seed == 1 and points[2].params[1] == ("lam", 0.98)
    assert points[-1].case == "3" and points[-1].params == (("contact_k", 1.2), ("lam", 0.98))


def test_a_combination_no_run_accepts_fails_before_running_naming_the_point() -> None:
    with pytest.raises(OptionError, match=r"point 0 \(case 2, seed 0, contact_k=0, contact_b=0\)"):
        make_spec(["2"], [parse_param("contact_k=0"), parse_param("contact_b=0,0.4")], [0], 2.0)
    with pytest.raises(OptionError, match="given twice"):
        make_spec(["2"], [parse_param("lam=0.9"), parse_param("lam=0.8")], [0], 2.0)
    with pytest.raises(OptionError, match="unknown case"):
        make_spec(["7"], [], [0], 2.0)
    with pytest.raises(OptionError, match="duration"):
        make_spec(["1"], [], [0], 0.0)


def test_parameters_reach_the_run_configuration() -> None:

    spec = make_spec(
        ["3"],
        [
            parse_param(t)
            for t in (
                "contact_k=1.2",
                "contact_b=0.2",
                "lam=0.9",
                "kp_scale=2",
                "push_force=3",
                "trainee_mass=0.3",
            )
        ],
        [4],
        2.0,
    )
    config = point_config(spec.points()[0], _curves(None), 2.0)
    assert (config.contact.stiffness, config.contact.damping) == (1200.0, 200.0)
    assert config.rls.lam == 0.9 and config.seeds == (4,) and config.nthread == 1
    assert config.gains.kp == (80.0, 80.0, 60.0)
    assert config.behaviour.push_force == 3.0 and config.trainee.mass == 0.3


def test_flatten_names_per_joint_and_rls_columns() -> None:
    row = flatten(
        {
            "relative_tracking_error": [0.1, 0.2, 0.3],
            "rms_tip_error_mm": 0.5,
            "rls_coefficients": {
                "order": ["a1", "a2", "b1", "b2"],
                "per_joint": [[1, 2, 3, 4]] * 3,
            },
        }
    )
    assert row["relative_tracking_error_th2"] == 0.2
    assert row["mean_relative_tracking_error"] == pytest.approx(0.2)
    assert row["rls_th3_b1"] == 3 and row["rms_tip_error_mm"] == 0.5


# --- sweep: running -----------------------------------------------------------------------------

# Point 2 (trainee_b = 500 N s/m on a 10 g hand: an explicit damper far past h B / m < 2)
# goes unstable within a few steps; the others run.
GRID = [
    "--case",
    "1",
    "--param",
    "trainee_b=6.45,500",
    "--param",
    "trainee_mass=0.01,0.554",
    "--duration",
    "1.1",
]


def _read(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.fixture(scope="module")
def serial_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, Path]:
    """``telehaptic sweep`` of GRID on one process: (exit code, CSV text, path)."""
    out = tmp_path_factory.mktemp("sweep") / "grid.csv"
    rc = _call(["sweep", *GRID, "--jobs", "1", "--quiet", "--out", str(out)])
    return rc, out.read_text(), out


def test_failed_point_is_a_failed_row_and_the_sweep_goes_on(
    serial_sweep: tuple[int, str, Path],
) -> None:
    rc, text, _ = serial_sweep
    rows = _read(text)
    assert rc == 3  # some point failed; the table is written all the same
    assert [r["index"] for r in rows] == ["0", "1", "2", "3"]
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "ok"]
    assert "unstable at step" in rows[2]["error"]
    assert (rows[2]["trainee_b"], rows[2]["trainee_mass"]) == ("500.0", "0.01")
    assert int(rows[2]["steps"]) < 1100 and rows[3]["steps"] == "1100"
    assert all(r["error"] == "" for r in (rows[0], rows[1], rows[3]))
    assert float(rows[0]["rms_tip_error_mm"]) > 0


def test_parallel_sweep_gives_the_same_rows_as_one_process(
    serial_sweep: tuple[int, str, Path],
) -> None:
    _, text, _ = serial_sweep
    spec = make_spec(
        ["1"],
        [parse_param("trainee_b=6.45,500"), parse_param("trainee_mass=0.01,0.554")],
        [0],
        1.1,
    )
    seen = []
    rows = run_sweep(spec, jobs=2, progress=lambda done, total: seen.append((done, total)))
    serial = _read(text)

    parallel = _read(csv_text(rows))
    assert len(parallel) == len(serial)
    for a, b in zip(serial, parallel, strict=True):
        assert {k: v for k, v in a.items() if k not in TIMING} == {
            k: v for k, v in b.items() if k not in TIMING
        }
    assert seen[0] == (0, 4) and seen[-1] == (4, 4)


def test_interrupted_sweep_exits_130_writing_finished_points_and_the_rest_incomplete(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import telehaptic_mj.cli.sweep as cli_sweep

    out = tmp_path / "grid.csv"
    out.write_text("previous,table\n1,2\n")
    monkeypatch.setattr(cli_sweep, "Progress", InterruptAfterFirst)
    rc = _call(["sweep", *GRID, "--jobs", "1", "--out", str(out)])
    assert rc == 130
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("telehaptic sweep: interrupted; wrote")
    rows = _read(out.read_text())
    # trainee_mass changes the model: two batches, (0, 2) and (1, 3); the first finished.
    assert [r["status"] for r in rows] == ["ok", "incomplete", "failed", "incomplete"]
    assert [p.name for p in tmp_path.iterdir()] == ["grid.csv"]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--param", "lam=2"], "--param lam"),
        (["--param", "bogus=1"], "valid names"),
        (["--seeds", "0,x"], "--seeds"),
        (["--jobs", "0"], "--jobs"),
        (["--case", "1,9"], "--case 9"),
        (["--duration", "-1"], "--duration"),
    ],
)
def test_bad_sweep_options_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], words: str
) -> None:
    out = tmp_path / "s.csv"
    assert _call(["sweep", *argv, "--out", str(out)]) == 2
    o, err = capsys.readouterr()
    assert len(err.splitlines()) == 1 and words in err and o == ""
    assert not out.exists()


def test_sweep_table_must_be_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _call(["sweep", "--out", str(tmp_path / "s.parquet")]) == 2
    assert ".csv" in capsys.readouterr().err


def test_interrupted_parallel_sweep_stops_its_workers_at_once() -> None:
    import multiprocessing
    import time

    # Four 12 s points: without stopping them, the workers would run ~1 s longer each.
    spec = make_spec(["1"], [parse_param("push_force=0.5,1,1.5,2")], [0], 12.0)
    stopped_at: list[float] = []

    def interrupt(done: int, total: int) -> None:
        if done >= 1:
            stopped_at.append(time.perf_counter())
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, jobs=2, progress=interrupt)
    assert time.perf_counter() - stopped_at[0] < 0.5
    deadline = time.perf_counter() + 2.0
    while multiprocessing.active_children() and time.perf_counter() < deadline:
        time.sleep(0.05)
    assert multiprocessing.active_children() == []
