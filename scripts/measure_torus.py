"""Measure two ways of making a MuJoCo torus: the SDF plugin and a ring of capsules.

    python scripts/measure_torus.py [--samples 300] [--steps 3000] [--json out.json]
    python scripts/measure_torus.py --feel [--seeds 0 1 2 3] [--midphase]
    python scripts/measure_torus.py --cost [--repeats 3] [--midphase]

Constructions: ``mujoco.sdf.torus`` with MuJoCo's default SDF options (40 initial points)
and with 8; capsule rings of N = 8 ... 32 chords (:func:`telehaptic_mj.world.curves.torus_ring`).
Sizes are those of ``assets/curves/cubic_tori.json``; the probe is a sphere of the device
tip's radius on three slide joints (30 g, no gravity, MuJoCo's default contact).

Accuracy, one torus: probe centres at random places around an isolated torus (any azimuth,
any point of the tube's cross section) with a known analytic penetration depth in
[0.05, 2] mm. Printed: the error of the deepest contact's depth, the angle between its
normal and the analytic one, how many contacts MuJoCo makes, and the *net penetration*
|sum_i depth_i n_i| / depth. At rest soft contacts add up (each row's force is its own
aref / R), so that ratio is the total spring force sum_i K depth_i n_i over the force
K depth of one exact torus contact.

Accuracy, tube: probe centres inside the 60-torus tube, pushed from the path in a random
direction across it until the deepest analytic penetration is in [0.05, 2] mm. Printed:
the same net ratio, now against the exact tube (one contact per torus the probe touches,
sum_j K depth_j n_j), and its direction error.

Cost, tube: microseconds per ``mj_step`` for the probe dragged along the tube by a soft
spring while pressed outward against the wall with 1 N ("touch"), and with no press, the
probe on the tube's axis touching nothing ("free"); best of three runs.

Feel, case 4 (``--feel``): the default 12 s case 4 run per seed; of the slave's tip (the
trainee's) the deepest and the RMS analytic penetration into the tube's wall (RMS over the
steps with the tip in the wall) and the contact fraction (steps whose contact torque on the
slave is non-zero, as ``telehaptic run`` counts it), with MuJoCo's contacts per step.

Cost, cases 3 and 4 (``--cost``): CPU and wall time per step of the telehaptic loop alone
(actors built beforehand; bounded memory as ``telehaptic run`` runs it, so the CPU time
includes the metrics accumulated every 10,000 steps and at the end, and the wall time, as
``telehaptic run``'s real-time factor, the first of them), the two cases alternating in one
process, the minimum of ``--repeats`` runs each, and their ratio; and the CPU time per
``mj_forward`` over the states the run kept, replayed, with MuJoCo's profiler timers for
collision and kinematics.
``--midphase`` turns MuJoCo's collision midphase back on in the scenes (the scenes turn it
off; contacts are the same either way, only the cost differs).

Results go in ``assets/curves/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mjcf  # noqa: E402

from telehaptic_mj.devices.closedform import ik  # noqa: E402
from telehaptic_mj.devices.mjcf import TIP_RADIUS  # noqa: E402
from telehaptic_mj.devices.params import PHANTOM_15, PHANTOM_DESKTOP  # noqa: E402
from telehaptic_mj.engine.actors import build_actors  # noqa: E402
from telehaptic_mj.engine.loop import TelehapticLoop  # noqa: E402
from telehaptic_mj.engine.metrics import touching  # noqa: E402
from telehaptic_mj.experiments.cases import case_config  # noqa: E402
from telehaptic_mj.world.curve_files import builtin_curve, builtin_curve_names  # noqa: E402
from telehaptic_mj.world.curve_geoms import add_curve_geoms  # noqa: E402
from telehaptic_mj.world.curves import Curve, torus_ring_deviation  # noqa: E402

PROBE_MASS = 0.03  # [kg], about a PHANToM tip's apparent mass
PRESS_FORCE = 1.0  # [N] outward, against the tube wall
DEPTH_RANGE = (0.05e-3, 2e-3)  # [m]: up to the project's 2 mm penetration limit
SEGMENTS = (8, 12, 16, 24, 32)
DEPTH_BINS = (0.05e-3, 0.5e-3, 1.0e-3, 2e-3)  # [m] for the net ratio vs depth


def _root(name: str, sdf_initpoints: int | None = None) -> mjcf.RootElement:
    root = mjcf.RootElement(model=name)
    root.option.timestep = 0.001
    root.option.gravity = (0.0, 0.0, 0.0)
    if sdf_initpoints is not None:
        root.option.sdf_initpoints = sdf_initpoints
    return root


def _add_probe(root: mjcf.RootElement) -> None:
    # Body at the origin, so the three slide coordinates are the probe's world position.
    body = root.worldbody.add("body", name="probe")
    for axis, name in (((1, 0, 0), "px"), ((0, 1, 0), "py"), ((0, 0, 1), "pz")):
        body.add("joint", name=name, type="slide", axis=axis)
    body.add(
        "geom",
        name="probe",
        type="sphere",
        size=[TIP_RADIUS],
        mass=PROBE_MASS,
        contype=2,
        conaffinity=0,
        condim=1,
    )


def _add_sdf_tori(root: mjcf.RootElement, curve: Curve) -> None:
    """The tori as SDF geoms sharing one plugin instance and its visual mesh."""
    plugin = root.extension.add("plugin", plugin="mujoco.sdf.torus")
    inst = plugin.add("instance", name="torus")
    inst.add("config", key="radius1", value=f"{curve.major_radius:.9g}")
    inst.add("config", key="radius2", value=f"{curve.minor_radius:.9g}")
    mesh = root.asset.add("mesh", name="torus")
    mesh.add("plugin", instance=inst)
    for i, (c, q) in enumerate(zip(curve.centres, curve.quaternions(), strict=True)):
        geom = root.worldbody.add(
            "geom",
            name=f"sdf_torus_{i:02d}",
            type="sdf",
            mesh=mesh,
            pos=c,
            quat=q,
            contype=0,
            conaffinity=2,
            condim=1,
            group=1,
        )
        geom.add("plugin", instance=inst)


def single_torus(curve: Curve) -> Curve:
    """One torus of the curve's size centred at the origin, axis z."""
    pts = np.array([[0, 0, 0.0], [0, 0, 1.0], [0, 0, 2.0], [0, 0, 3.0]]) * curve.major_radius
    return replace(curve, count=1, control_points=pts)


def build(kind: str, curve: Curve) -> mujoco.MjModel:
    """``kind``: 'sdf', 'sdf8' (8 SDF initial points) or 'capN' (ring of N capsules)."""
    root = _root(kind, sdf_initpoints=8 if kind == "sdf8" else None)
    if kind.startswith("sdf"):
        _add_sdf_tori(root, curve)
    else:
        add_curve_geoms(root.worldbody, curve, segments=int(kind[3:]))
    _add_probe(root)
    return mjcf.Physics.from_mjcf_model(root).model.ptr


def _contacts(model: mujoco.MjModel, data: mujoco.MjData, probe: int, pos: np.ndarray):
    """Penetration depths (k,) [m] and normals (k, 3) pushing the probe out, at ``pos``."""
    data.qpos[:] = pos
    mujoco.mj_forward(model, data)
    depth, normal = [], []
    for c in data.contact[: data.ncon]:
        if probe in c.geom:
            sign = 1.0 if c.geom[1] == probe else -1.0  # frame[:3] points geom[0] -> geom[1]
            depth.append(-c.dist)
            normal.append(sign * np.array(c.frame[:3]))
    return np.array(depth), np.array(normal).reshape(-1, 3)


def accuracy_single(model: mujoco.MjModel, curve: Curve, n: int, seed: int) -> dict:
    """Probe around one torus (origin, axis z) at a known analytic depth."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    probe = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    big, small = curve.major_radius, curve.minor_radius
    psi = rng.uniform(0, 2 * np.pi, n)  # azimuth around the torus axis
    theta = rng.uniform(0, 2 * np.pi, n)  # around the tube; pi = the hole's inner wall
    depth = rng.uniform(*DEPTH_RANGE, n)
    radial = np.stack([np.cos(psi), np.sin(psi), np.zeros(n)], 1)
    normal = np.cos(theta)[:, None] * radial + np.sin(theta)[:, None] * np.array([0, 0, 1.0])
    centre = big * radial + (small + TIP_RADIUS - depth)[:, None] * normal
    err = np.full(n, np.nan)
    ang = np.full(n, np.nan)
    ncon = np.zeros(n, int)
    net = np.zeros(n)
    for k in range(n):
        d, nv = _contacts(model, data, probe, centre[k])
        if d.size == 0:
            err[k] = -depth[k]
            continue
        j = int(np.argmax(d))
        err[k] = d[j] - depth[k]
        ang[k] = np.degrees(np.arccos(np.clip(nv[j] @ normal[k], -1, 1)))
        ncon[k] = d.size
        net[k] = np.linalg.norm(d @ nv) / depth[k]
    hit = ncon > 0
    inner = np.cos(theta) < -0.5  # probe in the hole, within 60 deg of the inner equator
    bins = np.digitize(depth, DEPTH_BINS) - 1
    return {
        "samples": n,
        "missed": int(n - hit.sum()),
        "depth_err_mm_rms": float(1e3 * np.sqrt(np.mean(err**2))),
        "depth_err_mm_max": float(1e3 * np.max(np.abs(err))),
        "depth_ratio_mean": float(np.mean((err + depth)[hit] / depth[hit])),
        "normal_err_deg_rms": float(np.sqrt(np.nanmean(ang**2))),
        "normal_err_deg_max": float(np.nanmax(ang)),
        "contacts_mean": float(np.mean(ncon)),
        "contacts_max": int(np.max(ncon)),
        "net_ratio_mean": float(np.mean(net)),
        "net_ratio_max": float(np.max(net)),
        "inner_net_ratio_by_depth": [
            float(np.mean(net[inner & (bins == b)])) for b in range(len(DEPTH_BINS) - 1)
        ],
    }


def accuracy_tube(model: mujoco.MjModel, curve: Curve, n: int, seed: int) -> dict:
    """Probe inside the tube at a known deepest analytic depth; net force vs exact tori."""
    rng = np.random.default_rng(seed + 1)
    data = mujoco.MjData(model)
    probe = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    s = rng.uniform(0.1, 0.9, n) * curve.length
    base, tangent = curve.point_at(s), curve.tangent_at(s)
    ratio, ang, ncon, deepest = np.zeros(n), np.zeros(n), np.zeros(n, int), np.zeros(n)
    for k in range(n):
        u = rng.normal(size=3)
        u -= (u @ tangent[k]) * tangent[k]
        u /= np.linalg.norm(u)
        target = rng.uniform(*DEPTH_RANGE)
        lo, hi = 0.0, curve.major_radius  # bisection on the distance from the path
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if curve.penetration(base[k] + mid * u).max() < target:
                lo = mid
            else:
                hi = mid
        pos = base[k] + hi * u
        deepest[k] = target
        exact_depth = np.maximum(curve.penetration(pos)[0], 0.0)
        rel = pos - curve.centres
        # Exact torus normal: from the nearest ring-circle point to the probe centre.
        along = np.sum(rel * curve.tangents, axis=1)
        radial = rel - along[:, None] * curve.tangents
        ring = curve.major_radius * radial / np.linalg.norm(radial, axis=1, keepdims=True)
        exact_n = rel - ring
        exact_n /= np.linalg.norm(exact_n, axis=1, keepdims=True)
        exact = exact_depth @ exact_n
        d, nv = _contacts(model, data, probe, pos)
        got = d @ nv if d.size else np.zeros(3)
        ratio[k] = np.linalg.norm(got) / np.linalg.norm(exact)
        cosang = got @ exact / max(np.linalg.norm(got) * np.linalg.norm(exact), 1e-30)
        ang[k] = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
        ncon[k] = d.size
    bins = np.digitize(deepest, DEPTH_BINS) - 1
    return {
        "tube_net_ratio_mean": float(np.mean(ratio)),
        "tube_net_ratio_min": float(np.min(ratio)),
        "tube_net_ratio_max": float(np.max(ratio)),
        "tube_net_angle_deg_max": float(np.max(ang)),
        "tube_contacts_mean": float(np.mean(ncon)),
        "tube_net_ratio_by_depth": [
            float(np.mean(ratio[bins == b])) for b in range(len(DEPTH_BINS) - 1)
        ],
    }


def cost(model: mujoco.MjModel, curve: Curve, steps: int, touching: bool) -> dict:
    """Microseconds per mj_step, the probe dragged along the tube, pressed outward or not."""
    data = mujoco.MjData(model)
    s_path = np.linspace(0.15, 0.85, steps) * curve.length
    target = curve.point_at(s_path)
    tangent = curve.tangent_at(s_path)
    side = np.cross(tangent, np.array([0.0, 0.0, 1.0]))  # across the tube, in the curve's plane
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    data.qpos[:] = target[0]
    mujoco.mj_forward(model, data)
    k_drag, b_drag = 200.0, 2.0  # [N/m], [N s/m]: a soft hand spring
    ncon = 0
    elapsed = 0
    worst = -np.inf
    for i in range(steps):
        f = k_drag * (target[i] - data.qpos) - b_drag * data.qvel
        if touching:
            f -= (f @ side[i]) * side[i]  # drag along the tube only, press across it
            f += PRESS_FORCE * side[i]
        data.qfrc_applied[:] = f
        t0 = time.perf_counter_ns()
        mujoco.mj_step(model, data)
        elapsed += time.perf_counter_ns() - t0
        ncon += data.ncon
        if i % 50 == 0:
            worst = max(worst, float(curve.penetration(data.qpos).max()))
    return {
        "us_per_step": elapsed / steps / 1e3,
        "contacts_per_step": ncon / steps,
        "max_penetration_mm": 1e3 * worst,
    }


def limit_margin_deg(dev, points: np.ndarray) -> float:
    """Smallest distance [deg] of the IK angles of ``points`` (k, 3) from any joint limit."""
    th = ik(dev, points)
    rel = th[:, 2] - th[:, 1]
    margins = [
        th[:, 0] - dev.theta1_range[0],
        dev.theta1_range[1] - th[:, 0],
        th[:, 1] - dev.theta2_range[0],
        dev.theta2_range[1] - th[:, 1],
        th[:, 2] - dev.theta3_range[0],
        dev.theta3_range[1] - th[:, 2],
        rel - dev.elbow_range[0],
        dev.elbow_range[1] - rel,
    ]
    return float(np.degrees(np.min(margins)))


def curve_table() -> None:
    """Geometry of every built-in curve, as quoted in ``assets/curves/README.md``."""
    print(
        "curve           prim   count  length_mm  spacing_mm  size_mm      ride x/y/z range mm"
        "                 min_bend_radius_mm  bump_mm/clearance_mm  outer_gap_mm  "
        "limit_margin_deg 1.5/Desktop"
    )
    for name in builtin_curve_names():
        c = builtin_curve(name)
        s = np.linspace(0.0, c.length, 2001)
        ride = c.ride_point_at(s)
        d1 = np.gradient(ride, s, axis=0)
        d2 = np.gradient(d1, s, axis=0)
        kappa = np.linalg.norm(np.cross(d1, d2), axis=1)[5:-5].max()
        lo, hi = 1e3 * ride.min(0), 1e3 * ride.max(0)
        rng = " ".join(f"[{a:6.1f},{b:6.1f}]" for a, b in zip(lo, hi, strict=True))
        if c.primitive == "sphere":
            size = f"r {1e3 * c.radius:.1f}"
            rr = c.radius + TIP_RADIUS
            # Height the riding tip drops between two neighbouring spheres: the bump.
            extra = f"bump {1e3 * (rr - np.sqrt(rr**2 - (c.spacing / 2) ** 2)):.2f}"
            gap = "-"
        else:
            size = f"R {1e3 * c.major_radius:.1f} r {1e3 * c.minor_radius:.1f}"
            extra = f"clear {1e3 * (c.major_radius - c.minor_radius - TIP_RADIUS):.1f}"
            # Ring spacing at the outside of the tightest bend, minus the tube thickness:
            # > 0 is a slit between rings there (the 8 mm tip cannot pass a few tenths).
            outer = c.spacing * (1 + (c.major_radius + c.minor_radius) * kappa)
            gap = f"{1e3 * (outer - 2 * c.minor_radius):.2f}"
        margins = "/".join(
            f"{limit_margin_deg(d, ride):.1f}" for d in (PHANTOM_15, PHANTOM_DESKTOP)
        )
        print(
            f"{name:15s} {c.primitive:6s} {c.count:5d}  {1e3 * c.length:9.1f}  "
            f"{1e3 * c.spacing:10.3f}  {size:11s}  {rng}  {1 / kappa * 1e3:18.1f}  {extra:20s}  "
            f"{gap:>12s}  {margins}"
        )


def _actors(key: str, seed: int, midphase: bool):
    """The actors of case ``key``'s default run with one seed; ``midphase``: MuJoCo's
    collision midphase turned back on in its scene."""
    act = build_actors(case_config(key, seeds=(seed,)))
    if midphase:
        act.scene.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    return act


def feel(seeds: list[int], midphase: bool) -> list[dict]:
    """Case 4 per seed: the slave tip's penetration into the tube and its contact fraction."""
    rows = []
    for seed in seeds:
        act = _actors("4", seed, midphase)
        result = TelehapticLoop(act).run()
        tr, curve = result.trace, act.config.curve
        depth = np.concatenate([
            curve.penetration(tr.tip_slave[a : a + 2000, 0]).max(axis=1)
            for a in range(0, tr.steps_done, 2000)
        ])
        wall = depth[depth > 0.0]
        model, data = act.scene.model, mujoco.MjData(act.scene.model)
        ncon = []
        for q in tr.qpos[::10, 0]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            ncon.append(data.ncon)
        rows.append({
            "seed": seed,
            "max_depth_mm": 1e3 * float(depth.max(initial=0.0)),
            "rms_depth_mm": 1e3 * float(np.sqrt(np.mean(wall**2))) if wall.size else 0.0,
            "wall_fraction": float(wall.size / depth.size),
            "contact_fraction": float(touching(tr.tau_env_slave[:, 0]).mean()),
            "master_contact_fraction": float(touching(tr.tau_env_master[:, 0]).mean()),
            "contacts_per_step": float(np.mean(ncon)),
        })
    return rows


def _forward_cost(model: mujoco.MjModel, qpos: np.ndarray) -> dict:
    """CPU us per mj_forward over the states ``qpos`` (k, nq), and MuJoCo's timers [us]."""
    data = mujoco.MjData(model)
    t0 = time.process_time()
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
    cpu = 1e6 * (time.process_time() - t0) / len(qpos)
    timers = {
        name: 1e6 * data.timer[int(t)].duration / max(data.timer[int(t)].number, 1)
        for name, t in (
            ("collision", mujoco.mjtTimer.mjTIMER_POS_COLLISION),
            ("kinematics", mujoco.mjtTimer.mjTIMER_POS_KINEMATICS),
            ("position", mujoco.mjtTimer.mjTIMER_POSITION),
        )
    }
    return {"forward_us": cpu, **timers}


def loop_cost(repeats: int, midphase: bool) -> dict:
    """Cases 3 and 4 alternating: the loop's CPU and wall us per step (min of ``repeats``)."""
    out: dict[str, dict] = {k: {"cpu": [], "wall": [], "forward": []} for k in ("3", "4")}
    for _ in range(repeats):
        for key in ("3", "4"):
            act = _actors(key, 0, midphase)
            t0 = time.process_time()
            result = TelehapticLoop(act).run(bounded=True)  # as telehaptic run does
            n = act.n_steps
            out[key]["cpu"].append(1e6 * (time.process_time() - t0) / n)
            out[key]["wall"].append(1e6 * result.wall_time / n)
            # The bounded run keeps every TRACE_EVERY-th state: replay those.
            out[key]["forward"].append(_forward_cost(act.scene.model, result.trace.qpos[:, 0]))
            out[key]["ngeom"] = int(act.scene.model.ngeom)
    summary = {}
    for key, r in out.items():
        fwd = min(r["forward"], key=lambda f: f["forward_us"])
        summary[key] = {
            "ngeom": r["ngeom"],
            "cpu_us_per_step": min(r["cpu"]),
            "wall_us_per_step": min(r["wall"]),
            "realtime_factor": 1e3 / min(r["wall"]),
            **fwd,
        }
    summary["ratio_cpu_4_to_3"] = summary["4"]["cpu_us_per_step"] / summary["3"]["cpu_us_per_step"]
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=str, default=None)
    ap.add_argument("--kinds", type=str, default=None, help="comma list, e.g. sdf,cap12")
    ap.add_argument("--curves", action="store_true", help="print the built-in curves' geometry")
    ap.add_argument("--feel", action="store_true", help="case 4's penetration and contact")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--cost", action="store_true", help="cases 3 and 4: the loop's cost")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--midphase", action="store_true", help="MuJoCo's midphase back on")
    args = ap.parse_args()
    if args.curves:
        curve_table()
        return
    if args.feel:
        print(f"case 4, midphase {'on' if args.midphase else 'off'}: seed  max_depth_mm  "
              "rms_depth_mm  wall_fraction  contact_fraction  master_contact_fraction  "
              "contacts/step")
        for r in feel(args.seeds, args.midphase):
            print(f"  {r['seed']:4d}  {r['max_depth_mm']:.6f}  {r['rms_depth_mm']:.6f}  "
                  f"{r['wall_fraction']:.4f}  {r['contact_fraction']:.4f}  "
                  f"{r['master_contact_fraction']:.4f}  {r['contacts_per_step']:.3f}")
        return
    if args.cost:
        res = loop_cost(args.repeats, args.midphase)
        print(f"midphase {'on' if args.midphase else 'off'}; min of {args.repeats} runs each")
        for key in ("3", "4"):
            r = res[key]
            print(f"case {key}: {r['ngeom']} geoms, loop {r['cpu_us_per_step']:.1f} us CPU / "
                  f"{r['wall_us_per_step']:.1f} us wall per step ({r['realtime_factor']:.1f}x "
                  f"real time); mj_forward {r['forward_us']:.1f} us CPU (timers: position "
                  f"{r['position']:.1f}, kinematics {r['kinematics']:.1f}, collision "
                  f"{r['collision']:.1f} us)")
        print(f"case 4 / case 3, CPU per step: {res['ratio_cpu_4_to_3']:.2f}")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(res, fh, indent=2)
        return

    tube = builtin_curve("cubic_tori")
    one = single_torus(tube)
    print(
        f"cubic_tori: {tube.count} tori, major {1e3 * tube.major_radius:.1f} mm, minor "
        f"{1e3 * tube.minor_radius:.1f} mm, tip radius {1e3 * TIP_RADIUS:.1f} mm; "
        f"MuJoCo {mujoco.__version__}; depths {1e3 * DEPTH_RANGE[0]}-{1e3 * DEPTH_RANGE[1]} mm"
    )
    bins = ", ".join(
        f"{1e3 * a:.2g}-{1e3 * b:.2g}" for a, b in zip(DEPTH_BINS[:-1], DEPTH_BINS[1:], strict=True)
    )
    print(
        "kind   ngeom  dev_mm | one torus: depth_err_mm rms/max  normal_err_deg rms/max  "
        f"contacts mean/max  net_ratio mean/max  inner wall net_ratio at {bins} mm | "
        f"tube: net_ratio mean [min, max]  at {bins} mm  angle_max_deg  contacts | "
        "us/step touch  free  "
        "contacts/step  max_pen_mm"
    )
    results = {}
    kinds = args.kinds.split(",") if args.kinds else ["sdf", "sdf8"] + [f"cap{n}" for n in SEGMENTS]
    for kind in kinds:
        acc = accuracy_single(build(kind, one), one, args.samples, args.seed)
        model = build(kind, tube)
        acc_t = accuracy_tube(model, tube, args.samples, args.seed)
        touch = min(
            (cost(model, tube, args.steps, True) for _ in range(3)), key=lambda r: r["us_per_step"]
        )
        free = min(
            (cost(model, tube, args.steps, False) for _ in range(3)), key=lambda r: r["us_per_step"]
        )
        dev = (
            1e3 * torus_ring_deviation(tube.major_radius, int(kind[3:]))
            if kind[:3] == "cap"
            else 0.0
        )
        results[kind] = {
            "ngeom": int(model.ngeom),
            "ring_deviation_mm": dev,
            **acc,
            **acc_t,
            "touch": touch,
            "free": free,
        }
        by_depth = "/".join(f"{r:.2f}" for r in acc["inner_net_ratio_by_depth"])
        print(
            f"{kind:6s} {model.ngeom:5d} {dev:6.3f} | "
            f"{acc['depth_err_mm_rms']:.3f}/{acc['depth_err_mm_max']:.3f}  "
            f"{acc['normal_err_deg_rms']:.2f}/{acc['normal_err_deg_max']:.2f}  "
            f"{acc['contacts_mean']:.1f}/{acc['contacts_max']}  "
            f"{acc['net_ratio_mean']:.2f}/{acc['net_ratio_max']:.2f}  {by_depth} | "
            f"{acc_t['tube_net_ratio_mean']:.2f} [{acc_t['tube_net_ratio_min']:.2f}, "
            f"{acc_t['tube_net_ratio_max']:.2f}]  "
            + "/".join(f"{r:.2f}" for r in acc_t["tube_net_ratio_by_depth"])
            + f"  {acc_t['tube_net_angle_deg_max']:.1f}  "
            f"{acc_t['tube_contacts_mean']:.1f} | {touch['us_per_step']:.1f}  "
            f"{free['us_per_step']:.1f}  {touch['contacts_per_step']:.1f}  "
            f"{touch['max_penetration_mm']:.2f}"
        )
        if acc["missed"]:
            print(f"       {acc['missed']} of {acc['samples']} penetrating probes got no contact")
        if kind.startswith("sdf"):
            print(f"       SDF depth reported / true depth: {acc['depth_ratio_mean']:.2f} (mean)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
