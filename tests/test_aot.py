"""The loop compiled ahead of time (``telehaptic_mj/aot.py``): the same numbers as numba's
just-in-time kernels, and a run that starts without importing numba."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.backend import aot
from telehaptic_mj.engine import drive as drive_module
from telehaptic_mj.engine import loop
from telehaptic_mj.experiments import ahead as build
from telehaptic_mj.experiments.cases import case_config


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A build in a folder of its own (the tests' processes and children use it)."""
    folder = tmp_path_factory.mktemp("aot")
    old = os.environ.get("TELEHAPTIC_AOT_DIR")
    os.environ["TELEHAPTIC_AOT_DIR"] = str(folder)
    aot._loaded.clear()
    assert build.kernels_to_compile()  # nothing there yet
    build.compile_ahead()
    yield folder
    if old is None:
        del os.environ["TELEHAPTIC_AOT_DIR"]
    else:
        os.environ["TELEHAPTIC_AOT_DIR"] = old
    aot._loaded.clear()


def _run(case: str, ahead: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[object, set]:
    """A 3 s run of ``case``; the step functions its groups used."""
    used: set = set()
    drive = loop.Group.drive

    def spy(group: loop.Group, stop: int, c0: int) -> tuple[int, int]:
        if not ahead:
            group.step_fn = drive_module.drive_steps
        out = drive(group, stop, c0)
        used.add(group.step_fn)
        return out

    monkeypatch.setattr(loop.Group, "drive", spy)
    result = loop.simulate(case_config(case, duration=3.0))
    monkeypatch.setattr(loop.Group, "drive", drive)
    return result, used


@pytest.mark.parametrize("case", ["3", "3field"])
def test_a_run_through_the_ahead_of_time_build_equals_numbas_bit_for_bit(
    built: Path, case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    ahead, used_ahead = _run(case, True, monkeypatch)
    jit, used_jit = _run(case, False, monkeypatch)
    assert build.kernels_to_compile() == []
    assert used_jit == {drive_module.drive_steps}
    assert drive_module.drive_steps not in used_ahead and len(used_ahead) == 1  # the build's export
    for name in ("qpos", "tau_slave", "tau_master", "theta_ref", "tip_slave", "tau_comp",
                 "rls_coefficients"):
        a, b = getattr(ahead.trace, name), getattr(jit.trace, name)
        assert (a is None and b is None) or np.array_equal(a, b), name


def test_a_run_reaches_its_first_step_without_importing_numba(built: Path) -> None:
    code = (
        "import os, sys\n"
        "import telehaptic_mj.cli.progress as progress\n"
        "def first(self, *a):\n"
        "    print('numba' in sys.modules, flush=True)\n"
        "    os._exit(0)\n"
        "progress.Progress.update = first\n"
        "from telehaptic_mj.cli import main\n"
        "main(['run', '--case', '3', '--quiet', '--no-probe'])\n"
    )
    env = {**os.environ, "TELEHAPTIC_AOT_DIR": str(built)}
    # From the build's folder, so that the child imports the package this process does
    # (from a clone's root, ``python -c`` would import the sources beside the installed copy).
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300, cwd=built)
    assert out.stdout.strip() == "False", out.stderr
    assert "compiling" not in out.stderr  # built already


def test_a_build_for_other_sources_is_not_used(built: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    # The build's name holds a hash of the sources: a changed source finds nothing.
    monkeypatch.setattr(aot, "_version", lambda: "0000000000000000")
    aot._loaded.clear()
    try:
        assert not aot.ready()
        assert aot.find("drive", (1, 2)) is None
    finally:
        aot._loaded.clear()


def test_a_read_only_install_builds_in_the_users_cache(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    package = tmp_path / "site-packages" / "telehaptic_mj"
    package.mkdir(parents=True)
    package.chmod(0o555)
    monkeypatch.delenv("TELEHAPTIC_AOT_DIR", raising=False)
    monkeypatch.setattr(aot, "PACKAGE", package)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    try:
        if os.access(package, os.W_OK):  # root writes anywhere: make the check see it
            monkeypatch.setattr(aot.os, "access", lambda p, mode: Path(p) != package / "_aot")
        assert aot._folder() == tmp_path / "home" / ".cache" / "telehaptic-mj"
    finally:
        package.chmod(0o755)
