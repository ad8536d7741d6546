"""Shared fixtures: the two device models, compiled from the committed MJCF.

Each fixture compiles a fresh ``MjModel`` (about a millisecond), so a test may change
options such as gravity without leaking into other tests.

The loop is built ahead of time once per session, before any test runs (in the controlling
process when pytest-xdist spreads the tests over workers): the first ``telehaptic run`` of
a fresh install builds it otherwise, inside whichever test comes first, and says so on
stderr, which a test of the command's output does not expect. Child processes import the
installed package too (``PYTHONSAFEPATH``), so they find that build.
"""

from __future__ import annotations

import os

import mujoco
import pytest

from telehaptic_mj.devices.params import DEVICES, PHANTOM_15, PHANTOM_DESKTOP, DeviceParams


def pytest_configure(config: pytest.Config) -> None:
    # Child processes (``python -m telehaptic_mj``, ``python -c``) import the package the
    # tests import: from a clone's root Python would otherwise put the working directory
    # first on sys.path and import the sources beside the installed copy, whose loop is not
    # built (each such child compiled it, minutes) and whose numba cache is empty.
    os.environ.setdefault("PYTHONSAFEPATH", "1")
    # One thread per run's batch unless a test asks for more (nthread): each xdist worker
    # has a core, and a batch of one group steps through the ahead-of-time build, where one
    # of several groups needs numba's kernels compiled for it (a minute each on a fresh
    # install). The rows' numbers do not depend on the grouping (tests/test_cases.py).
    os.environ.setdefault("TELEHAPTIC_THREADS", "1")
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has built it
        return
    from telehaptic_mj.experiments.ahead import compile_ahead, kernels_to_compile

    if kernels_to_compile():
        compile_ahead()


LONGEST_FIRST = (
    "test_report.py", "test_docs_commands.py", "test_browser.py", "test_cases.py",
    "test_cluster.py", "test_misuse.py", "test_study.py", "test_recording.py",
    "test_components.py", "test_bench_sweep.py", "test_fuzz.py", "test_plausibility.py",
    "test_trainee_family.py", "test_trainer_speed.py", "test_link_rejoin.py",
    "test_cli_errors.py", "test_estimator.py", "test_results_unchanged.py", "test_link_cli.py",
    "test_sweep_batch.py",
)
"""The test files that take longest, longest first (seconds of test time in a whole run on
an idle two-core machine; ``--durations=0`` shows them)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # pytest-xdist (--dist loadfile --no-loadscope-reorder, pyproject.toml) hands out whole
    # files in the order they were collected, each to the worker that is free: with the long
    # ones first, the last files handed out are short, and neither worker waits long for the
    # other at the end. The order within a file, and of the files not named, stays as
    # collected.
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def _compile(params: DeviceParams) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(params.mjcf_path()))


@pytest.fixture
def phantom15_model() -> tuple[DeviceParams, mujoco.MjModel]:
    """(params, model) of the PHANToM 1.5."""
    return PHANTOM_15, _compile(PHANTOM_15)


@pytest.fixture
def desktop_model() -> tuple[DeviceParams, mujoco.MjModel]:
    """(params, model) of the PHANToM Desktop."""
    return PHANTOM_DESKTOP, _compile(PHANTOM_DESKTOP)


@pytest.fixture(params=sorted(DEVICES), ids=sorted(DEVICES))
def device_model(request: pytest.FixtureRequest) -> tuple[DeviceParams, mujoco.MjModel]:
    """(params, model) of each device in ``DEVICES`` in turn."""
    params = DEVICES[request.param]
    return params, _compile(params)


@pytest.fixture(params=sorted(DEVICES), ids=sorted(DEVICES))
def device_params(request: pytest.FixtureRequest) -> DeviceParams:
    """The parameters of each device in ``DEVICES`` in turn (no MuJoCo)."""
    return DEVICES[request.param]
