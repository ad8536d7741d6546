"""The code computes the results it computed when ``tests/data/golden_results.json`` was
recorded (``scripts/record_golden.py`` records them).

The simulations' arrays are held bit for bit: MuJoCo's and the compiled loop's arithmetic is the
same on every machine of one kind, and a refactoring keeps the order of floating-point
operations. Values that pass through BLAS/LAPACK (the Chapter 3 analysis: eigenvalues, solves;
the probe's least-squares fit of the rendered stiffness) are compared at a relative tolerance of
:data:`LAPACK_RTOL`: OpenBLAS picks its kernels by CPU (``OPENBLAS_CORETYPE`` overrides it), and
its kernels sum in different orders, so those values move in their last bits between machines.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAPACK_RTOL = 1e-12
"""Relative tolerance of values computed through BLAS/LAPACK: a backward-stable solve or
eigendecomposition in double precision is accurate to a few ulps times the problem's condition
number; the analysis's matrices are 6 x 6 and well scaled, so reorderings move results by about
1e-15 relative, and 1e-12 leaves room for their conditioning while catching any change of
method, model or data (those move results by far more)."""
RERECORD = (
    "Re-record (python scripts/record_golden.py) only when a change is meant to change "
    "results; a refactoring must keep them bit for bit."
)


def _recorder() -> ModuleType:
    path = ROOT / "scripts" / "record_golden.py"
    spec = importlib.util.spec_from_file_location("record_golden", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    return json.loads((ROOT / "tests" / "data" / "golden_results.json").read_text())


@pytest.fixture(scope="module")
def recorder() -> ModuleType:
    return _recorder()


def test_every_case_on_every_sphere_curve_traces_the_recorded_arrays(
    golden: dict[str, Any], recorder: ModuleType
) -> None:
    changed = []
    for name, want in golden["runs"].items():
        curve, key = name.split("/")
        got = recorder.run_case(curve, key)
        if got != want:
            arrays = [k for k in want["arrays"] if got["arrays"].get(k) != want["arrays"][k]]
            changed.append(f"{name}: arrays {arrays}, rms {got['rms_tip_error_mm_repr']} "
                           f"(recorded {want['rms_tip_error_mm_repr']})")
    assert not changed, (
        f"results differ from those recorded at {golden['commit'][:10]}"
        f" on {_machine(golden)} (this machine: {_machine({'machine': recorder.machine()})}):\n  "
        + "\n  ".join(changed) + f"\n{RERECORD}"
    )


def _machine(golden: dict[str, Any]) -> str:
    """The recording machine, in a few words (files recorded before it was kept say so)."""
    m = golden.get("machine")
    if m is None:
        return "a machine the file does not name"
    return (f"{m['cpu']}, numpy SIMD {'+'.join(m['numpy_simd']['found']) or 'baseline'}, "
            f"OPENBLAS_CORETYPE={m['openblas_coretype'] or 'unset'}")


def _differences(got: Any, want: Any, path: str, scale: float | None = None) -> list[str]:
    """Where ``got`` departs from ``want`` (nested JSON values): structure and strings
    exactly, numbers at :data:`LAPACK_RTOL` relative to ``scale``, the largest magnitude in
    the same top-level entry (a LAPACK result is accurate relative to the problem's norm, so a
    near-zero entry of a matrix is held to the matrix's scale, not its own)."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or got.keys() != want.keys():
            return [f"{path}: keys {sorted(got) if isinstance(got, dict) else got!r} "
                    f"!= {sorted(want)}"]
        out = []
        for k in want:
            s = scale if scale is not None else _largest(want[k])
            out += _differences(got[k], want[k], f"{path}/{k}", s)
        return out
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: {got!r} != {want!r}"]
        s = scale if scale is not None else _largest(want)
        return [d for i, (g, w) in enumerate(zip(got, want, strict=True))
                for d in _differences(g, w, f"{path}[{i}]", s)]
    if isinstance(want, float) or (isinstance(want, int) and not isinstance(want, bool)):
        if not isinstance(got, (int, float)) or isinstance(got, bool):
            return [f"{path}: {got!r} != {want!r}"]
        if math.isnan(want) or math.isinf(want):
            same = (math.isnan(got) and math.isnan(want)) or got == want
            return [] if same else [f"{path}: {got!r} != {want!r}"]
        bound = LAPACK_RTOL * max(abs(want), scale or 0.0)
        return [] if abs(got - want) <= bound else [
            f"{path}: {got!r} != {want!r} (differs by {abs(got - want):.3g}, bound {bound:.3g})"]
    return [] if got == want else [f"{path}: {got!r} != {want!r}"]


def _largest(value: Any) -> float:
    """The largest finite magnitude among the numbers in ``value`` (0 when none)."""
    if isinstance(value, dict):
        return max((_largest(v) for v in value.values()), default=0.0)
    if isinstance(value, list):
        return max((_largest(v) for v in value), default=0.0)
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return abs(float(value))
    return 0.0


def test_case_3_renders_the_recorded_stiffness(
    golden: dict[str, Any], recorder: ModuleType
) -> None:
    # The rendered stiffness is a least-squares fit (numpy's lstsq: LAPACK): each direction's
    # value at LAPACK_RTOL of its own size (the six are all of order 1 N/mm).
    got = {k: float.fromhex(v) for k, v in recorder.probe_case3().items()}
    want = {k: float.fromhex(v) for k, v in golden["probe_case3"].items()}
    assert got.keys() == want.keys()
    off = [f"{k}: {got[k]!r} != {want[k]!r}" for k in want
           if abs(got[k] - want[k]) > LAPACK_RTOL * abs(want[k])]
    assert not off, "\n".join(off) + f"\n{RERECORD}"


def test_the_chapter_3_analysis_gives_the_recorded_numbers(
    golden: dict[str, Any], recorder: ModuleType
) -> None:
    got, want = json.loads(recorder.chapter3()), json.loads(golden["chapter3_json"])
    off = _differences(got, want, "chapter3")
    assert not off, "\n".join(off[:20]) + f"\n{RERECORD}"


def test_the_lapack_comparison_catches_a_change_beyond_rounding() -> None:
    # The tolerance is meant to pass the last bits and nothing more.
    want = {"A": [[1.0, 0.0], [0.0, 2.0]], "name": "x"}
    assert not _differences({"A": [[1.0 + 1e-15, 1e-16], [0.0, 2.0]], "name": "x"}, want, "")
    assert _differences({"A": [[1.0 + 1e-9, 0.0], [0.0, 2.0]], "name": "x"}, want, "")
    assert _differences({"A": [[1.0, 1e-10], [0.0, 2.0]], "name": "x"}, want, "")
    assert _differences({"A": [[1.0, 0.0], [0.0, 2.0]], "name": "y"}, want, "")
