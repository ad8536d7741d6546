"""The Z-width atlas: the sampled wall's energy, Colgate & Schenkel's bound, the classes,
the batch and the command.

Independent references: Colgate & Schenkel's passivity condition b > KT/2 (exact for a
zero-order-held spring with exact sensing), the held spring's closed-form energy
K/2 sum (d_{k+1} - d_k)^2 computed from the recorded motion, MuJoCo's own tip Jacobian and
joint damping for b, and single runs for the batch.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.devices.mjcf import hinge_angles
from telehaptic_mj.studies import zwidth
from telehaptic_mj.studies.zwidth import (
    ENERGY_TOLERANCE,
    PASSIVE,
    UNSTABLE,
    ZWidthSettings,
    colgate_stiffness,
    run_zwidth,
    tip_damping,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("device", ["phantom15", "desktop"])
def test_tip_damping_is_the_joint_damping_seen_through_mujocos_jacobian(device):
    s = ZWidthSettings(device=device)
    model, tip, _ = zwidth._build_model(s)
    data = mujoco.MjData(model)
    theta = np.array([0.1, 0.2, -0.15])
    data.qpos[:] = hinge_angles(theta)
    mujoco.mj_forward(model, data)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, tip)
    # hinge_angles is linear: its matrix maps theta rates to the five hinge rates.
    hinge = np.stack([hinge_angles(e) for e in np.eye(3)], axis=1)
    j_mj = jacp @ hinge
    n = s.normal
    rates = hinge @ np.linalg.solve(j_mj, n)  # hinge rates of a unit tip speed along n
    b_mujoco = rates @ (model.dof_damping * rates)  # power of 1 m/s: b [N s/m]
    # Two routes through the same kinematics: agreement to rounding of the Jacobians.
    assert tip_damping(s.params, theta, n) == pytest.approx(b_mujoco, rel=1e-6)


def _at(device: str, sensing: str, factors: tuple[float, ...], k_star: float) -> np.ndarray:
    s = ZWidthSettings(device=device, sensing=sensing,
                       stiffness=tuple(k_star * f for f in factors))
    return run_zwidth(s).classes


@pytest.mark.parametrize("device", ["phantom15", "desktop"])
def test_exact_sensing_reproduces_colgate_and_schenkels_bound_at_zero_damping(device):
    # At exact sensing and B = 0, the held spring generates exactly K/2 sum(dd^2) and the
    # damping dissipates b sum(v^2) T along the same motion (v constant over a step), so
    # the run is passive iff K <= 2b/T (1 + ENERGY_TOLERANCE), to the pose-dependence of b
    # over the few mm of travel (J changes by ~(travel / l2)^2, under 0.1 %) and the
    # lateral motion's extra dissipation (it only helps). Hence passive at 0.97 K* and
    # not passive past (1 + tolerance) x 1.03 K*.
    s = ZWidthSettings(device=device)
    k_star = float(colgate_stiffness(tip_damping(s.params, np.zeros(3), s.normal), s.period))
    above = (1 + ENERGY_TOLERANCE) * 1.03
    classes = _at(device, "ideal", (0.5, 0.97, above, 1.5), k_star)
    assert list(classes[:2]) == [PASSIVE, PASSIVE]
    assert PASSIVE not in classes[2:]


@pytest.mark.parametrize("device", ["phantom15", "desktop"])
@pytest.mark.parametrize("sensing", ["realistic", "unquantised"])
def test_delayed_sensing_follows_the_delay_corrected_bound(device, sensing):
    # One sample of computation delay lags the held force by T/2 + T: the bound becomes
    # K* = b / (3T/2), first order in omega t_d (omega ~ 40 rad/s here: ~4 %); the encoders'
    # and DAC's rounding move it within their quantum energy. So within 20 %.
    s = ZWidthSettings(device=device)
    b = tip_damping(s.params, np.zeros(3), s.normal)
    k_d = float(colgate_stiffness(b, s.period, delay=s.period))
    classes = _at(device, sensing, (0.8, 1.25), k_d)
    assert classes[0] == PASSIVE
    assert classes[1] != PASSIVE


def test_a_soft_wall_is_passive_and_a_very_stiff_one_unstable():
    # 20 N/m is a tenth of the delay-corrected bound; 50 N/mm is ten times the stiffness
    # at which a 0.6 kg, 6.8 N s/m load behind one sample of delay and a hold goes
    # unstable (~2 x 6.8 / 3T = 4.5 N/mm).
    s = ZWidthSettings(stiffness=(20.0, 50000.0))
    r = run_zwidth(s)
    assert list(r.classes) == [PASSIVE, UNSTABLE]


def test_a_held_spring_generates_exactly_its_hold_term_and_nothing_as_the_period_vanishes():
    # A passive spring's energy over a closed cycle is zero; the held one's port sums
    # W + K d^2 / 2 = K/2 sum (d_{k+1} - d_k)^2, computed here from the recorded true
    # motion, independently of the kernel's torque-times-angle sum. The hold term is O(T):
    # ten times the rate, a tenth of it (to the slightly different motion, 20 %).
    k = 400.0
    holds, ports, absorbed = [], [], []
    for rate in (1000.0, 10000.0):
        s = ZWidthSettings(sensing="ideal", stiffness=(k,), rate=rate)
        r = run_zwidth(s, record=True)
        d = r.trace[:, 0]
        assert d.min() >= -1e-12  # stays in contact: the closed form holds
        holds.append(0.5 * k * np.sum(np.diff(np.concatenate([[0.0], d])) ** 2))
        ports.append(r.work[0] + 0.5 * k * d[-1] ** 2)
        absorbed.append(r.absorbed[0])
    for hold, port in zip(holds, ports, strict=True):
        # The motors' work reaches the tip through the parallelogram's soft loop closure,
        # which holds F^2 / (2 k_loop) at the end (0.5 N over ~3e6 N/m: ~5e-8 J) whatever
        # the rate; a slip of the bookkeeping (a step's offset, a sign) would be of the
        # order of the stored energy, ~1e-3 J.
        assert abs(port - hold) < 1e-7
    assert holds[1] == pytest.approx(holds[0] / 10, rel=0.2)
    # At 10 kHz the held spring is all but the passive one: its port sums to ~0 against
    # the ~1e-3 J it held.
    assert abs(ports[1]) < 2e-3 * absorbed[1]


def test_batch_rows_equal_single_runs_bit_for_bit():
    ks, bs = (100.0, 2000.0, 30000.0), (0.0, 0.5)
    batch = run_zwidth(ZWidthSettings(stiffness=ks, damping=bs))
    i = 0
    for b in bs:
        for k in ks:
            one = run_zwidth(ZWidthSettings(stiffness=(k,), damping=(b,)))
            for name in ("classes", "generated", "work", "dissipated", "absorbed",
                         "speed_ratio", "penetration", "flags"):
                assert np.array_equal(getattr(one, name)[0], getattr(batch, name)[i]), name
            i += 1


def test_the_command_writes_the_map_the_table_and_the_numbers(tmp_path, capsys):
    png, csv_path, js = tmp_path / "a.png", tmp_path / "a.csv", tmp_path / "a.json"
    rc = main(["zwidth", "--device", "both", "--k", "50:5000:3:log", "--b", "0:0.5:2",
               "--png", str(png), "--csv", str(csv_path), "--json", str(js), "--quiet"])
    assert rc == 0
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    rows = csv_path.read_text().strip().splitlines()
    assert len(rows) == 1 + 2 * 3 * 2
    assert {r.split(",")[6] for r in rows[1:]} <= {"passive", "stable", "unstable"}
    summary = json.loads(js.read_text())
    assert set(summary["devices"]) == {"PHANToM 1.5", "PHANToM Desktop"}
    out = capsys.readouterr().out
    assert "12 walls" in out and "Colgate" in out


@pytest.mark.parametrize("argv", [
    ["--k", "1000:100:3"],
    ["--k", "0:100:3:log"],
    ["--k", "10:100"],
    ["--k", "10:100:0"],
    ["--b", "0:1:3:log"],
    ["--rate", "300"],
    ["--delay", "0.5"],
    ["--duration", "1.5"],
    ["--sensing", "exact"],
    ["--sensing", "ideal", "--delay", "2"],
    ["--k", "10:100:200", "--b", "0:1:200"],
])
def test_the_command_refuses_bad_ranges_in_one_line(argv, tmp_path, capsys):
    try:
        rc = main(["zwidth", "--device", "15", *argv, "--csv", str(tmp_path / "x.csv"),
                   "--quiet"])
    except SystemExit as exc:  # argparse's own refusals exit from inside parse_args
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "x.csv").exists()
