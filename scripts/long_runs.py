"""Where a long run's largest tip error comes from: ``python scripts/long_runs.py [options]``.

    python scripts/long_runs.py --case 3 --duration 600 --speed 1 --seeds 0,1,2
    python scripts/long_runs.py --case 3 --duration 600 --speed 0.018364 --seeds 0    # one pass
    python scripts/long_runs.py --case 3 --duration 120 --speed 0.1 --no-push

Runs one case for the given seeds (one batch) and prints, per seed:

* the RMS and largest tip error, when the largest happens and what is going on then: the
  trainer's leg and intent speed, the trainee's push (the summed pulses) and wander, whether
  the master and the slave touch the curve, which slave joints are at their torque limit,
  the RLS coefficients of each joint;
* the pushes, by kind: "overlapping" where two pulses overlap and their sum exceeds
  ``push_force``, "single" otherwise; how many hold a slave joint at its torque limit for
  20 ms or more and the largest tip error within a second of each;
* the largest tip error outside every push (and the second after it);
* the wander's std in the first and the last tenth of the run and its largest norm, the
  master's contact fraction, the largest trace(P) of each joint's filter over the run (as
  the compiled step keeps it, ``RunResult.covariance_trace_max``) and the coefficients'
  range, and the smallest margin of the slave's joints to their limits.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.loop import TelehapticLoop
from telehaptic_mj.engine.metrics import tip_error, touching
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.world.trainee import TraineeBehaviour

AFTER = 1000
"""Steps after a push in which its tip error is counted (the slave settles in ~0.2 s)."""


SUSTAINED = 20
"""Steps a joint must stay at its torque limit to count as saturated: the correction's
one-step kicks reach the limit in every run, a trainee overpowering the slave holds it."""


def _sustained(mask: np.ndarray, k: int) -> np.ndarray:
    """``mask`` (n_steps, n_sim) where it holds for at least ``k`` steps in a row."""
    out = np.zeros_like(mask)
    for a in range(mask.shape[1]):
        edges = np.flatnonzero(np.diff(np.r_[0, mask[:, a].astype(int), 0]))
        for lo, hi in zip(edges[::2], edges[1::2], strict=True):
            if hi - lo >= k:
                out[lo:hi, a] = True
    return out


def _pushes(push: np.ndarray, width: int, peak: float) -> list[tuple[int, int, bool]]:
    """(start, stop, overlapping) of each stretch where the trainee pushes, (n_steps, 3) [N]."""
    on = np.linalg.norm(push, axis=1) > 0
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        strongest = np.linalg.norm(push[a:b], axis=1).max()
        out.append((int(a), int(b), bool(b - a > width or strongest > peak * (1 + 1e-9))))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="3")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--no-push", action="store_true", help="a trainee who never pushes")
    args = ap.parse_args(argv)
    seeds = tuple(int(s) for s in args.seeds.split(","))
    extra = {"behaviour": TraineeBehaviour(push_rate=0.0)} if args.no_push else {}
    config = case_config(args.case, duration=args.duration, speed=args.speed, seeds=seeds,
                         **extra)
    actors = build_actors(config)
    result = TelehapticLoop(actors).run()
    tr, h, b = result.trace, actors.h, config.behaviour
    n = tr.steps_done
    err = tip_error(tr.tip_master, tr.tip_slave)
    lim = actors.scene.slave.params.torque_limit_array
    saturated = _sustained((np.abs(tr.tau_slave) >= 0.999 * lim).any(axis=2), SUSTAINED)
    touch_m, touch_s = touching(tr.tau_env_master), touching(tr.tau_env_slave)
    intent_speed = np.linalg.norm(actors.trainer.target_vel, axis=1)
    width = int(round(b.push_time / h))
    p = actors.scene.slave.params
    lo = np.array([p.theta1_range[0], p.theta2_range[0], p.theta3_range[0]])
    hi = np.array([p.theta1_range[1], p.theta2_range[1], p.theta3_range[1]])
    print(f"case {args.case}, {args.duration:g} s at speed {args.speed:g}, "
          f"{'no pushes' if args.no_push else f'{b.push_rate:g} pushes/s'}"
          + (f"; FAILED: {result.failure}" if result.failure else ""))
    for a, seed in enumerate(seeds):
        e = err[:n, a]
        i = int(e.argmax())
        push, wander = actors.trainee.push[:n, a], actors.trainee.wander[:n, a]
        print(f"\nseed {seed}: RMS tip error {1e3 * np.sqrt(np.mean(e**2)):.4f} mm, "
              f"largest {1e3 * e[i]:.4f} mm at t = {i * h:.3f} s")
        print(f"  then: trainer leg {actors.trainer.leg[i]}, intent speed "
              f"{1e3 * intent_speed[i]:.1f} mm/s; push {np.linalg.norm(push[i]):.3f} N "
              f"(largest in the 0.6 s before: "
              f"{np.linalg.norm(push[max(i - width, 0):i + 1], axis=1).max():.3f} N), wander "
              f"{1e3 * np.linalg.norm(wander[i]):.2f} mm; master touches {bool(touch_m[i, a])}, "
              f"slave touches {bool(touch_s[i, a])}; |tau|/limit "
              f"{np.round(np.abs(tr.tau_slave[i, a]) / lim, 3).tolist()}")
        if tr.rls_coefficients is not None:
            c = tr.rls_coefficients[:n, a]
            print(f"  RLS [a1 a2 b1 b2] per joint then: "
                  f"{np.array2string(c[i], precision=4, max_line_width=200)}")
            trace_p = result.covariance_trace_max[a]
            print(f"  trace(P) largest over the run {np.round(trace_p, 0).tolist()} per joint; "
                  f"over the run a1 in [{c[..., 0].min():.4f}, "
                  f"{c[..., 0].max():.4f}], a2 in [{c[..., 1].min():.4f}, {c[..., 1].max():.4f}]"
                  f", b1 in [{c[..., 2].min():.3g}, {c[..., 2].max():.3g}] rad/(N m)")
        kinds: dict[str, list[float]] = {"single": [], "overlapping": []}
        n_sat = {"single": 0, "overlapping": 0}
        near_push = np.zeros(n, dtype=bool)
        for start, stop, overlap in _pushes(push, width, b.push_force):
            kind = "overlapping" if overlap else "single"
            end = min(stop + AFTER, n)
            near_push[start:end] = True
            kinds[kind].append(float(e[start:end].max()))
            n_sat[kind] += int(saturated[start:end, a].any())
        for kind, errs in kinds.items():
            if errs:
                print(f"  {kind} pushes: {len(errs)}, {n_sat[kind]} hold a joint at its torque "
                      f"limit (>= {SUSTAINED} ms); tip error within 1 s: median "
                      f"{1e3 * np.median(errs):.4f} mm, largest "
                      f"{1e3 * max(errs):.4f} mm")
        quiet = ~near_push
        if quiet.any():
            print(f"  largest tip error away from every push: {1e3 * e[quiet].max():.4f} mm")
        tenth = max(n // 10, 1)
        print(f"  wander std first / last tenth {1e3 * wander[:tenth].std():.3f} / "
              f"{1e3 * wander[-tenth:].std():.3f} mm, mean {1e3 * wander.mean(axis=0)} mm, "
              f"largest |w| {1e3 * np.linalg.norm(wander, axis=1).max():.2f} mm")
        th = tr.theta_slave[:n, a]
        print(f"  master contact {100 * touch_m[:n, a].mean():.4f} % of steps; slave joints' "
              f"smallest margin to a limit {np.min(np.minimum(th - lo, hi - th)):.3f} rad; "
              f"at a torque limit (>= {SUSTAINED} ms) {100 * saturated[:n, a].mean():.3f} % "
              "of steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
