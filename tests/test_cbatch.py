"""The batch the compiled loop steps (``backend/cbatch.py``) against MuJoCo's own Python batch,
and the loop's compiled checks against the Python watchdog they stand in for."""

from __future__ import annotations

import dataclasses
import gc
import weakref

import mujoco
import mujoco.batch
import numpy as np
import pytest

from telehaptic_mj.backend import cbatch
from telehaptic_mj.backend.cbatch import MJB_STEP, CBatch
from telehaptic_mj.backend.jit import njit
from telehaptic_mj.devices.mjcf import TIP_RADIUS
from telehaptic_mj.engine.actors import build_actors
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.watchdog import (
    MAX_JOINT_SPEED,
    MAX_PENETRATION,
    Watchdog,
    watch_geometry,
    watch_kernel,
)
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.world.hands import HandImpedance

STAGE = mujoco.mjtStage.mjSTAGE_VEL.value
FIELDS = ("qpos", "qvel", "site_xpos", "sensordata")


@pytest.fixture(scope="module")
def scene_model() -> tuple[mujoco.MjModel, np.ndarray]:
    act = build_actors(case_config("3", duration=0.1))
    return act.scene.model, act.initial_qpos()


@njit
def _step_compiled(fn: int, batch: int, ids: int, nid: int) -> int:
    return cbatch.mjb_step_call(fn, batch, ids, nid, 1, 2)


def test_the_c_batch_steps_bit_for_bit_as_mujocos_python_batch(scene_model) -> None:
    model, qpos0 = scene_model
    ours, theirs = CBatch(model, 3, 2), mujoco.batch.Batch(model, 3, 2, persistent=True)
    for b in (ours, theirs):
        b.bind("qpos")[:] = qpos0
        b.bind("qvel")[:] = 0.0
    ours.forward(STAGE)
    theirs.forward(stage=STAGE)
    hands = [model.body("master/hand").id, model.body("slave/hand").id]
    rng = np.random.default_rng(7)
    subset = np.array([0, 2], dtype=np.int32)
    for i in range(400):
        u = rng.normal(scale=0.05, size=(3, model.nu))
        f = rng.normal(scale=0.5, size=(3, 2, 3))
        for b in (ours, theirs):
            b.bind("ctrl")[:] = u
            b.bind("xfrc_applied")[:, hands, :3] = f
        ids = subset if i % 3 == 0 else None
        theirs.step(ids, 1, STAGE)
        if i % 2:
            assert ours.step(STAGE, ids) == 0
        else:  # through the compiled call, as the loop steps it
            ptr, nid = (0, 3) if ids is None else (ids.ctypes.data, len(ids))
            assert _step_compiled(MJB_STEP, ours.address, ptr, nid) == 0
    for name in FIELDS:
        assert np.array_equal(ours.bind(name), theirs.bind(name)), name
    assert np.abs(ours.bind("qpos") - qpos0).max() > 1e-3  # it moved


def test_the_batch_lives_as_long_as_an_array_bound_to_it(scene_model) -> None:
    model, _ = scene_model
    batch = CBatch(model, 2, 1)
    qpos = batch.bind("qpos")
    handle = weakref.ref(batch._handle)
    del batch
    gc.collect()
    assert handle() is not None  # qpos still views the batch's memory: it is kept
    qpos[:] = 0.25
    assert np.all(qpos == 0.25)
    del qpos
    gc.collect()
    assert handle() is None  # freed with the last array


def test_a_warning_that_makes_mujoco_reset_a_simulation_fails_the_run() -> None:
    # A 1e12 N/m trainer makes qacc overflow at the first step. MuJoCo warns and resets
    # that simulation to the model's qpos0, and the batch reports no error: without the
    # warning counts the run would go on from the reset state as if nothing happened.
    result = simulate(case_config("2", duration=0.5, trainer=HandImpedance(stiffness=1e12)))
    assert result.failure is not None
    assert result.failure.quantity == "MuJoCo state"
    assert "mjWARN_BADQACC" in str(result.failure)
    assert result.failure.exit_code == 3
    assert result.trace.steps_done == result.failure.step


@pytest.mark.parametrize("case", ["3", "4"])
def test_the_compiled_precheck_flags_every_state_the_watchdog_fails(case: str) -> None:
    """Random states around the curve's primitives, speeds and depths near their bounds:
    wherever :meth:`Watchdog.check_rows` fails a simulation, the compiled pre-check (which
    decides whether the watchdog looks) flags it; and it passes states well inside."""
    curve = case_config(case, duration=0.1).curve
    # The thesis's primitives are too small for a tip to sit 10 mm deep in them (a sphere's
    # radius plus the tip's is 8 mm); larger ones of the same curve can.
    if curve.primitive == "sphere":
        curve = dataclasses.replace(curve, radius=0.012)
    else:
        curve = dataclasses.replace(curve, minor_radius=0.012, major_radius=0.02)
    geometry = watch_geometry(curve)
    watchdog = Watchdog(curve)
    rng = np.random.default_rng(3)
    centres = curve.centres
    n, nv = 32, 12
    flagged = 0
    for trial in range(200):
        qvel = rng.uniform(-1.0, 1.0, size=(n, nv))
        qvel[rng.random(n) < 0.1, 0] = MAX_JOINT_SPEED * rng.uniform(0.999, 1.001)
        pick = centres[rng.integers(len(centres), size=(n, 2))]
        direction = rng.normal(size=(n, 2, 3))
        direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
        if curve.primitive == "sphere":
            depth = MAX_PENETRATION + rng.uniform(-2e-5, 2e-5, size=(n, 2, 1))
            dist = curve.radius + TIP_RADIUS - depth
        else:
            dist = rng.uniform(0.0, 2.0 * curve.major_radius, size=(n, 2, 1))
        tips = pick + dist * direction
        if trial % 20 == 0:
            tips[0, 1, 0] = np.nan
        skip = rng.random(n) < 0.1
        failed = {a for a, _ in watchdog.check_rows(1, qvel, tips, skip)}
        for a in failed:
            one = np.ones(n, dtype=bool)
            one[a] = False  # judge simulation a alone
            assert watch_kernel(qvel, tips, np.array([0, 1]), one, geometry), (trial, a)
        flagged += len(failed)
    assert flagged > 0  # the states did reach the bounds
    calm = np.zeros((n, nv))
    tips = np.full((n, 2, 3), 1.0)  # a metre from the curve
    assert not watchdog.check_rows(1, calm, tips)
    assert not watch_kernel(calm, tips, np.array([0, 1]), np.zeros(n, dtype=bool), geometry)


def test_a_warning_that_makes_mujoco_reset_a_link_side_fails_the_link() -> None:
    # The networked link's sides step mujoco.batch.Batch, which reports no error either.
    from telehaptic_mj.net.channel import ChannelModel
    from telehaptic_mj.net.couplings import LinkSettings
    from telehaptic_mj.net.lockstep import run_lockstep

    config = case_config("3", duration=0.3, trainer=HandImpedance(stiffness=1e12))
    result = run_lockstep(config, LinkSettings(), ChannelModel(), ChannelModel())
    assert result.failed_side == "master"
    assert "mjWARN_BADQACC" in str(result.failure)
