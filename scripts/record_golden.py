"""Record the golden results: what ``tests/test_results_unchanged.py`` holds the code to.

Runs every case of :data:`CASES` on the pairs of the three built-in sphere curves, seeds
(0, 1), for 2 s, and writes per (curve, case) a sha256 of the trace's arrays and the RMS tip
error per seed (as float hex), plus case 3's rendered stiffness and the Chapter 3 analysis,
to ``tests/data/golden_results.json``. Re-record only when a change is meant to change
results::

    python scripts/record_golden.py
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from telehaptic_mj.devices.analysis import chapter3_json
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.metrics import case_metrics
from telehaptic_mj.experiments.cases import CASES, case_config, curve_pair
from telehaptic_mj.experiments.probe import probe_stiffness
from telehaptic_mj.world.curve_files import builtin_curve

CURVES = ("cubic_spheres", "sine_spheres", "arc_spheres")
SEEDS = (0, 1)
DURATION = 2.0
ARRAYS = ("theta_slave", "theta_ref", "tau_slave", "tip_slave", "tip_master", "rls_coefficients")
GOLDEN = Path(__file__).resolve().parent.parent / "tests" / "data" / "golden_results.json"


def _hash(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def run_case(curve: str, key: str) -> dict[str, Any]:
    """The hashes and metrics of one (curve, case) run over :data:`SEEDS`."""
    config = case_config(key, curve_pair(builtin_curve(curve)), seeds=SEEDS, duration=DURATION)
    result = simulate(config)
    tr = result.trace
    hashes = {
        name: _hash(getattr(tr, name))
        for name in ARRAYS
        if getattr(tr, name) is not None
    }
    total = hashlib.sha256("".join(hashes[k] for k in sorted(hashes)).encode()).hexdigest()
    rms = case_metrics(result)["rms_tip_error_mm"]
    return {
        "sha256": total,
        "arrays": hashes,
        "steps_done": int(tr.steps_done),
        "rms_tip_error_mm": [float(x).hex() for x in rms],
        "rms_tip_error_mm_repr": [repr(float(x)) for x in rms],
    }


def probe_case3() -> dict[str, str]:
    """Case 3's rendered stiffness [N/mm] per direction, as float hex."""
    pr = probe_stiffness(case_config("3"), stiff_hand=False)
    return {k: float(v).hex() for k, v in pr.rendered_stiffness_n_per_mm.items()}


def chapter3() -> str:
    """The Chapter 3 analysis JSON of the default device, serialised."""
    return json.dumps(chapter3_json(), sort_keys=True, allow_nan=True)


def compute() -> dict[str, Any]:
    """Everything the golden file holds, except where and when it was recorded."""
    runs = {f"{curve}/{key}": run_case(curve, key) for curve in CURVES for key in CASES}
    return {"runs": runs, "probe_case3": probe_case3(), "chapter3_json": chapter3()}


def machine() -> dict[str, Any]:
    """Where the file is recorded: the CPU, numpy's SIMD extensions and the versions of what
    computes the results. The simulation arrays are held bit for bit, so a failure names the
    recording machine beside this one (numpy dispatches some functions per SIMD extension)."""
    import platform
    from importlib.metadata import version

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    simd = np.__config__.CONFIG["SIMD Extensions"]

    return {
        "cpu": cpu,
        "numpy_simd": {"baseline": simd["baseline"], "found": simd["found"]},
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE", ""),
        "versions": {k: version(k) for k in ("numpy", "scipy", "numba", "mujoco")},
    }


def main() -> None:
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
        cwd=GOLDEN.parent,
    ).stdout.strip()
    data = {
        "commit": commit,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "curves": list(CURVES),
        "seeds": list(SEEDS),
        "duration": DURATION,
        "machine": machine(),
        **compute(),
    }
    GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {GOLDEN} ({len(data['runs'])} runs, commit {commit[:10]})")


if __name__ == "__main__":
    main()
