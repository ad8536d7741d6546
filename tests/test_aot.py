"""The loop compiled ahead of time (``backend/aot.py``): the same numbers as numba's
just-in-time kernels, a run that starts without importing numba, a key that follows the
compiled sources alone, and examples that the engine gives."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.backend import aot
from telehaptic_mj.devices import closedform
from telehaptic_mj.engine import groups, loop
from telehaptic_mj.engine.drive import drive_steps
from telehaptic_mj.experiments import ahead
from telehaptic_mj.experiments.cases import case_config


@pytest.fixture(scope="module")
def built() -> Path:
    """The session's build (tests/conftest.py builds it before any test, as the first run
    of a fresh install would), in the folder the tests' processes and children use: one
    build per session, not one per test file."""
    aot._loaded.clear()
    assert ahead.kernels_to_compile() == []
    return aot._folder()


def _run(case: str, ahead: bool, monkeypatch: pytest.MonkeyPatch,
         **overrides: object) -> tuple[object, set]:
    """A 3 s run of ``case`` (RunConfig ``overrides``); the step functions its groups
    used."""
    used: set = set()
    drive = groups.Group.drive

    def spy(group: groups.Group, stop: int, c0: int) -> tuple[int, int]:
        if not ahead:
            group.step_fn = drive_steps
        out = drive(group, stop, c0)
        used.add(group.step_fn)
        return out

    monkeypatch.setattr(groups.Group, "drive", spy)
    result = loop.simulate(case_config(case, duration=3.0, **overrides))
    monkeypatch.setattr(groups.Group, "drive", drive)
    assert used  # the spy saw the run
    return result, used


@pytest.mark.parametrize("case", ["3", "3field"])
def test_a_run_through_the_ahead_of_time_build_equals_numbas_bit_for_bit(
    built: Path, case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    ahead_run, used_ahead = _run(case, True, monkeypatch)
    jit, used_jit = _run(case, False, monkeypatch)
    assert ahead.kernels_to_compile() == []
    assert used_jit == {drive_steps}
    assert drive_steps not in used_ahead and len(used_ahead) == 1  # the build's export
    for name in ("qpos", "tau_slave", "tau_master", "theta_ref", "tip_slave", "tau_comp",
                 "rls_coefficients"):
        a, b = getattr(ahead_run.trace, name), getattr(jit.trace, name)
        assert (a is None and b is None) or np.array_equal(a, b), name


def test_a_lesson_runs_through_the_ahead_of_time_build_bit_for_bit(
    built: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run with a felt curve (a lesson's axis: the watchdog's Objects record) uses the
    build's export, whatever the felt curve's size, and equals numba's run."""
    spheres = case_config("3").curve
    axis = dataclasses.replace(spheres, control_points=spheres.control_points - [0, 0, 0.03],
                               radius=0.0015, count=7, source="axis")
    ahead_run, used_ahead = _run("3", True, monkeypatch, felt=(axis,))
    jit, used_jit = _run("3", False, monkeypatch, felt=(axis,))
    assert used_jit == {drive_steps}
    assert drive_steps not in used_ahead and len(used_ahead) == 1
    for name in ("qpos", "tau_slave", "tip_slave"):
        assert np.array_equal(getattr(ahead_run.trace, name), getattr(jit.trace, name)), name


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


def test_a_whole_default_run_never_imports_numba(built: Path, tmp_path: Path) -> None:
    # The default run (probe, released-stylus check and chatter reference included, cached
    # after the first run) and its report: numba is a second of start-up and more.
    code = (
        "import sys\n"
        "from telehaptic_mj.cli import main\n"
        "code = main(['run', '--case', '3', '--duration', '0.05', '--quiet'])\n"
        "print(code, 'numba' in sys.modules, flush=True)\n"
    )
    runs = [_in_child(code, built, tmp_path / "cache") for _ in range(2)]
    last = runs[1].stdout.strip().splitlines()[-1]  # after the table
    assert last == "0 False", runs[1].stderr  # the caches filled by run 1


def test_servo_rendered_identified_and_batched_runs_never_import_numba(
        built: Path, tmp_path: Path) -> None:
    # The build holds the servo-rendered cases (their chatter reference, case 2, servo
    # too), 3id's identified feedforward and batches of several seeds on one thread
    # (conftest's TELEHAPTIC_THREADS=1; strided rows, another type than one row's), so
    # those runs start as fast as case 3's.
    assert os.environ.get("TELEHAPTIC_THREADS") == "1"
    code = (
        "import sys\n"
        "from telehaptic_mj.cli import main\n"
        "for argv in (['--case', '4', '--render', 'servo'], ['--case', '3', '--render', "
        "'servo'], ['--case', '3id'], ['--case', '4', '--seed', '0', '--seed', '1']):\n"
        "    assert main(['run', *argv, '--no-probe', '--duration', '0.05', '--quiet']) == 0\n"
        "print('numba' in sys.modules, flush=True)\n"
    )
    out = _in_child(code, built, tmp_path / "cache")
    assert out.stdout.strip().splitlines()[-1] == "False", out.stderr


def _in_child(code: str, built: Path, cache: Path) -> subprocess.CompletedProcess:
    """``code`` run by a fresh Python with the session's build and its own user cache."""
    env = {**os.environ, "TELEHAPTIC_AOT_DIR": str(built), "TELEHAPTIC_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=600, cwd=built)


def test_a_build_for_other_sources_is_not_used(built: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    # The build's name holds its sources' key: a changed source finds nothing.
    assert aot.ready(drive_steps)
    asked: list = []

    def other_sources(root: object) -> str:
        asked.append(root)
        return "0000000000000000"

    monkeypatch.setattr(aot, "source_key", other_sources)
    aot._loaded.clear()
    try:
        assert not aot.ready(drive_steps)
        assert aot.find(drive_steps, (1, 2)) is None
        assert drive_steps in asked  # the build was looked up under the patched key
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


COMPILED = {"telehaptic_mj.engine.drive", "telehaptic_mj.engine.components",
            "telehaptic_mj.backend.cbatch", "telehaptic_mj.devices.closedform",
            "telehaptic_mj.control.coupling", "telehaptic_mj.engine.watchdog",
            "telehaptic_mj.backend.records"}
"""Modules the loop's step calls kernels of by name, as drive.py's code reads, and the
records' dispatch inlined into it (the records' own kernels are in :func:`aot.records_key`)."""


def test_the_build_compiles_the_modules_the_steps_kernels_come_from() -> None:
    functions = aot.compiled_functions(drive_steps)
    modules = {f.__module__ for f in functions.values()}
    assert COMPILED <= modules
    assert "telehaptic_mj.engine.components:read_kernel" in functions  # a global it calls
    assert "telehaptic_mj.devices.closedform:tip_torque_kernel" in functions  # a module's
    assert "telehaptic_mj.backend.cbatch:mjb_step_call" in functions  # an intrinsic
    assert not {"telehaptic_mj.engine.loop", "telehaptic_mj.engine.groups",
                "telehaptic_mj.cli.run", "telehaptic_mj.backend.aot"} & modules
    assert {f.__module__ for f in aot.compiled_functions(closedform._ik_kernel).values()} == {
        "telehaptic_mj.devices.closedform"}


def _edited(module: str, edit: bytes):  # noqa: ANN202
    """A source reader for :func:`aot.source_key` that sees ``module`` edited."""

    def read(name: str) -> bytes:
        text = aot._read_source(name)
        return text + edit if name == module else text

    return read


def test_editing_a_module_the_build_does_not_compile_keeps_its_key() -> None:
    import telehaptic_mj.cli.run  # noqa: F401 - loaded, as in a run

    key = aot.source_key(drive_steps)
    help_edit = b'\nHELP = "run the cases, headless"\n'
    for module in ("telehaptic_mj.cli.run", "telehaptic_mj.engine.loop",
                   "telehaptic_mj.engine.groups"):
        assert aot.source_key(drive_steps, _edited(module, help_edit)) == key, module


def test_editing_a_compiled_module_changes_its_key() -> None:
    key = aot.source_key(drive_steps)
    for module in COMPILED:
        assert aot.source_key(drive_steps, _edited(module, b"\n# edited\n")) != key, module
    # The tori's depth (the torus distance of world/curves.py) is reached through the
    # watchdog's record of them: an edit there changes the key of a build that takes one.
    from telehaptic_mj.engine.watchdog import Tori

    tori = (Tori(np.zeros((1, 3)), np.zeros((1, 3)), 0.01, 0.003, 0.001),)
    assert (aot.records_key(tori, _edited("telehaptic_mj.world.curves", b"\n# edited\n"))
            != aot.records_key(tori))
    ik_key = aot.source_key(closedform._ik_kernel)
    assert aot.source_key(closedform._ik_kernel,
                          _edited("telehaptic_mj.engine.drive", b"\n# edited\n")) == ik_key


def test_an_edit_of_a_records_kernel_leaves_the_loop_to_compile(
        built: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The build's own key does not follow a compensator's module (the drive reaches it
    # through the record's class): its exports' records keys do, and a build with a stale
    # export is not ready, so the command line says so and builds it again instead of
    # running numba's kernels unannounced.
    assert ahead.kernels_to_compile() == []
    original = aot._read_source

    def edited(module: str) -> bytes:
        text = original(module)
        return text + b"\n# edited\n" if module == "telehaptic_mj.control.compensators" else text

    monkeypatch.setattr(aot, "_read_source", edited)
    monkeypatch.setattr(aot, "_DIGESTS", {})
    assert "telehaptic_mj.engine.drive._drive" in ahead.kernels_to_compile()
    assert not aot.ready(drive_steps) and aot.ready(closedform._ik_kernel)


def test_a_constant_a_kernel_reads_is_in_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    # numba freezes a module global into the compiled code: its value is part of the build,
    # and it may have been imported from a module the build does not compile.
    from telehaptic_mj.engine import watchdog

    key = aot.source_key(drive_steps)
    assert "MAX_JOINT_SPEED" in aot._kernel(watchdog.watch_kernel).__code__.co_names
    monkeypatch.setattr(watchdog, "MAX_JOINT_SPEED", 2.0 * watchdog.MAX_JOINT_SPEED)
    assert aot.source_key(drive_steps) != key


def test_a_run_gives_each_groups_first_drive_arguments() -> None:
    examples: list[tuple] = []
    loop.simulate(case_config("3", duration=0.01), drive_examples=examples)
    assert len(examples) == 1
    args = examples[0]
    assert args[0] == 0 and args[1] == 1  # the first call: step 0 to 1
    two: list[tuple] = []
    loop.simulate(case_config("3", duration=0.01, seeds=(0, 1), nthread=2), drive_examples=two)
    assert len(two) == 2 and {a[5] for a in two} == {1}  # one per group, one simulation each


def test_the_ik_examples_cover_the_loops_call(built: Path) -> None:
    # The loop calls the IK once before its first step, on a view of its tips.
    n = 1
    tip_prev, out = np.empty((n, 2, 3)), np.empty((n, 3))
    assert aot.key((0.1, 0.2, tip_prev[:, 0], out)) in {aot.key(a) for a in ahead.ik_examples()}
    assert aot.find(closedform._ik_kernel, (0.1, 0.2, tip_prev[:, 0], out)) is not None


def test_the_installed_versions_are_those_of_the_packages_metadata(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from importlib.metadata import version

    for name in ("numba", "numpy", "scipy", "mujoco"):
        monkeypatch.delitem(sys.modules, name, raising=False)  # from the dist-info folder
        assert aot.installed_version(name) == version(name), name


def test_editing_a_module_a_records_kernel_comes_from_changes_the_records_key() -> None:
    # The drive reaches a record's kernels through the record's class (compiled dispatch),
    # never by a name in its code: each export holds the key of its records' kernels'
    # sources, so a build made before an edit of a compensator is not used after it.
    examples: list[tuple] = []
    loop.simulate(case_config("3", duration=0.01), drive_examples=examples)
    args = examples[0]
    key = aot.records_key(args)
    for module in ("telehaptic_mj.control.compensators", "telehaptic_mj.control.sensing",
                   "telehaptic_mj.control.coupling", "telehaptic_mj.world.hands",
                   "telehaptic_mj.world.trainee", "telehaptic_mj.control.rls"):
        assert aot.records_key(args, _edited(module, b"\n# edited\n")) != key, module
    assert aot.records_key(args, _edited("telehaptic_mj.cli.run", b"\n# edited\n")) == key
