"""What each part of the compiled 1 kHz step costs, one simulation of case 3.

Runs a short case 3 run to get the loop's arguments as the loop builds them, then times
each kernel the step (``telehaptic_mj.engine.drive.drive_steps``) calls, 20,000 times in a compiled
loop on those arrays, and prints the shortest of 5 repetitions in ns per call. MuJoCo's step
is not among them (``telehaptic bench`` times it).

Usage: ``python scripts/measure_loop_kernels.py``.
"""

from __future__ import annotations

import time

from numba import njit

import telehaptic_mj.engine.loop as loop
from telehaptic_mj.backend.jit import materialize
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.experiments.cases import case_config

materialize()  # the package's kernels as numba's dispatchers, for the loops below

N = 20_000


@njit
def _read(n, io, cm, cs):  # noqa: ANN001, ANN202
    (qpos, qvel, site_xpos, sensordata, theta_q, theta_v, tips, force_adr, lengths, h, th,
     dth, tip, tip_prev, vtip, f_env, tau_env) = io
    for _ in range(n):
        loop._read_sense_kernel(5, qpos, qvel, site_xpos, sensordata, theta_q, theta_v, tips,
                                force_adr, lengths, h, th, dth, tip, tip_prev, vtip, f_env,
                                tau_env, *cm, *cs)


@njit
def _trainee(n, io, trainee, f_s):  # noqa: ANN001, ANN202
    for _ in range(n):
        loop.slave_hand_kernel(trainee[5], trainee, io[12][:, 1], io[14][:, 1], io[15][:, 1], f_s)


@njit
def _reference(n, ref, mth, h):  # noqa: ANN001, ANN202
    (ml1, ml2, sl1, sl2, tip_ref, th_ref, th_ref_prev, alpha, dth_ref) = ref
    for _ in range(n):
        loop._reference_kernel(ml1, ml2, sl1, sl2, mth, tip_ref, th_ref, th_ref_prev, h, True,
                          alpha, dth_ref)


@njit
def _controller(n, ctl, ref, cs):  # noqa: ANN001, ANN202
    for _ in range(n):
        loop.controller_kernel(ctl, ref[5], ref[8], cs[6], cs[7], cs[8])


@njit
def _apply(n, ap, mth, qpos, log):  # noqa: ANN001, ANN202
    (c2m, c3m, lim_m, dac_m, f_m, f_s, act_m, act_s, hand_m, hand_s, ctrl, xfrc, tau_m, row,
     tau_c, coef, tau_cmd, cols) = ap
    for _ in range(n):
        loop._apply_log_kernel(c2m, c3m, lim_m, dac_m, mth, tau_c, f_m, f_s, act_m, act_s, hand_m,
                          hand_s, ctrl, xfrc, tau_m, row, log[5], tau_c, qpos, coef, tau_cmd,
                          cols)


@njit
def _watch(n, qvel, site_xpos, tips, skip, geometry):  # noqa: ANN001, ANN202
    k = 0
    for _ in range(n):
        k += loop.watch_kernel(qvel, site_xpos, tips, skip, geometry)
    return k


def main() -> None:
    seen: dict[str, object] = {}
    drive = loop.Group.drive

    def keep(group: loop.Group, stop: int, c0: int) -> tuple[int, int]:
        seen["group"] = group
        return drive(group, stop, c0)

    loop.Group.drive = keep
    actors = build_actors(case_config("3", duration=2.0))
    result = loop.TelehapticLoop(actors).run()  # the group (and its batch) stays alive
    loop.Group.drive = drive
    g = seen["group"]
    io, cm, cs, ref, ap = g.io, g.chain_m, g.chain_s, g.ref, g.apply
    parts = {
        "read and both sensor chains": lambda: _read(N, io, cm, cs),
        "trainee's hand": lambda: _trainee(N, io, g.trainee, ap[5]),
        "reference (FK, IK, rate)": lambda: _reference(N, ref, cm[6], io[9]),
        "controller (servo, RLS, DAC)": lambda: _controller(N, g.ctl, ref, cs),
        "apply and log": lambda: _apply(N, ap, cm[6], io[0], g.log),
        "watchdog pre-check (every 10 steps)": lambda: _watch(N, io[1], io[2], io[6],
                                                             g.watch[1], g.watch[2]),
    }
    print(f"case 3, one simulation, {result.trace.steps_done} steps run first; ns per call:")
    for name, f in parts.items():
        f()  # compile
        best = min(_timed(f) for _ in range(5))
        print(f"  {name:<38}{1e9 * best / N:8.0f}")


def _timed(f) -> float:  # noqa: ANN001
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
