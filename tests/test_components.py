"""The loop's components as records with one kernel each: a Python method and the compiled
path compute the same bits, every record says its rows' axes, and a compensator, a coupling
and a trainee's hand law defined here, outside the package, plug into a compiled batch
through a registry entry alone."""

from __future__ import annotations

import copy
import dataclasses
import importlib
import pkgutil
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
import pytest

import telehaptic_mj
from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import ROW, SHARED, missing_axes, run, take_rows
from telehaptic_mj.control.compensators import (
    COMPENSATORS,
    Compensator,
    nothing_applied_kernel,
    register,
    run_applied,
)
from telehaptic_mj.control.coupling import (
    COUPLINGS,
    CouplingState,
    SlaveController,
    register_coupling,
    run_finish,
    run_servo,
)
from telehaptic_mj.control.sensing import Sensing, torque_quantum
from telehaptic_mj.devices import closedform
from telehaptic_mj.engine import drive as drive_module
from telehaptic_mj.engine.actors import Actors, build_actors
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.experiments.probe import ProbeHand
from telehaptic_mj.world.field import FieldParams, FieldRenderer
from telehaptic_mj.world.trainee import (
    TRAINEE_HANDS,
    TraineeHand,
    TraineeHandState,
    register_trainee_hand,
)

STEPS = 6
SEEDS = (0, 1)


# A compensator of the test's own: a gain-scheduled PD on the tracking error,
# tau_c = (K0 + K1 |e|) e + KD (e - e_prev) / h per joint, the stiffness rising with the
# error. Its record, its kernel and a registry entry are all it takes.
K0, K1, KD = 20.0, 1e4, 0.2  # [N m/rad], [N m/rad^2], [N m s/rad]


@njit
def gain_pd_kernel(comp: GainScheduledPDState, error: np.ndarray, tau_env: np.ndarray,
                   tau_servo: np.ndarray) -> np.ndarray:
    for a in range(error.shape[0]):
        for j in range(3):
            e = error[a, j]
            comp.tau[a, j] = ((comp.k0 + comp.k1 * abs(e)) * e
                              + comp.kd * ((e - comp.e_prev[a, j]) / comp.h))
            comp.e_prev[a, j] = e
    return comp.tau


class GainScheduledPDState(NamedTuple):
    tau: np.ndarray
    e_prev: np.ndarray
    k0: float
    k1: float
    kd: float
    h: float

    axes = {"tau": ROW, "e_prev": ROW, "k0": SHARED, "k1": SHARED, "kd": SHARED, "h": SHARED}
    kernel = gain_pd_kernel
    applied = nothing_applied_kernel


class GainScheduledPD(Compensator):
    name = "gain_pd"

    def __init__(self, n_sim: int) -> None:
        super().__init__(n_sim)
        self.state = GainScheduledPDState(self.tau, np.zeros((n_sim, 3)), K0, K1, KD, 0.001)


def _law(e: np.ndarray, e_prev: np.ndarray) -> np.ndarray:
    return (K0 + K1 * np.abs(e)) * e + KD * ((e - e_prev) / 0.001)


@pytest.fixture
def gain_pd() -> Iterator[type[Compensator]]:
    assert register(GainScheduledPD) is GainScheduledPD
    try:
        yield GainScheduledPD
    finally:
        del COMPENSATORS[GainScheduledPD.name]


@pytest.fixture(scope="module")
def actors() -> Actors:
    """A batch of two of case 3field's simulations (the scene, hands, chains)."""
    return build_actors(case_config("3field", duration=0.02, seeds=SEEDS))


# The compiled path: the components' kernels called as the compiled step calls them.
@njit
def _compiled_sensors(chain: NamedTuple, step: int, theta: np.ndarray, dtheta: np.ndarray,
                      tau_env: np.ndarray) -> None:
    run(chain, step, theta, dtheta, tau_env)


@njit
def _compiled_coupling(coupling: NamedTuple, comp: NamedTuple, theta_ref: np.ndarray,
                       dtheta_ref: np.ndarray, theta: np.ndarray, dtheta: np.ndarray,
                       tau_env: np.ndarray) -> np.ndarray:
    run_servo(coupling, theta_ref, dtheta_ref, theta, dtheta)
    run(comp, coupling.error, tau_env, coupling.tau_servo)
    run_finish(coupling, theta, comp.tau)
    run_applied(comp, coupling.tau_c, coupling.tau_servo)
    return coupling.tau


@njit
def _compiled_master_hand(hand: NamedTuple, step: int, x: np.ndarray, v: np.ndarray,
                          out: np.ndarray) -> None:
    run(hand, step, x, v, out)


@njit
def _compiled_slave_hand(hand: NamedTuple, step: int, x: np.ndarray, v: np.ndarray,
                         f_env: np.ndarray, out: np.ndarray) -> None:
    run(hand, step, x, v, f_env, out)


@njit
def _compiled_field(field: NamedTuple, theta: np.ndarray, dtheta: np.ndarray,
                    tau: np.ndarray) -> None:
    run(field, theta, dtheta, tau)


def _same(a: NamedTuple, b: NamedTuple) -> list[str]:
    """The fields of two records of one class that differ in any bit."""
    out = []
    for name in a._fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            if x.shape != y.shape or x.tobytes() != y.tobytes():
                out.append(name)
        elif x != y:
            out.append(name)
    return out


def _inputs(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    return rng.normal(0.0, scale, (len(SEEDS), 3))


def test_a_sensor_chains_read_and_its_compiled_step_agree_bit_for_bit(actors: Actors) -> None:
    rng = np.random.default_rng(1)
    for chain in actors.sensor_chains():
        twin = copy.deepcopy(chain.state)
        for step in range(STEPS):
            theta, dtheta, tau_env = _inputs(rng), _inputs(rng), _inputs(rng, 0.05)
            chain.read(step, theta, dtheta, tau_env)
            _compiled_sensors(twin, step, theta, dtheta, tau_env)
        assert chain.theta.any()  # it read something
        assert _same(chain.state, twin) == []


@pytest.mark.parametrize("compensation", ["none", "feedforward", "rls", "gain_pd"])
def test_the_controllers_command_and_its_compiled_steps_agree_bit_for_bit(
    actors: Actors, compensation: str, gain_pd: type[Compensator]
) -> None:
    ctl = actors.make_controller()
    if compensation != "rls":
        comp = COMPENSATORS[compensation](len(SEEDS))
        ctl = type(ctl)(actors.scene.slave.params, actors.config.gains, comp, len(SEEDS),
                        torque_quantum(actors.scene.slave.params, actors.profiles[1]))
    coupling, comp = copy.deepcopy(ctl.state), copy.deepcopy(ctl.compensator.state)
    rng = np.random.default_rng(2)
    for _ in range(STEPS):
        args = (_inputs(rng, 1e-3), _inputs(rng, 1e-2), _inputs(rng, 1e-3), _inputs(rng, 1e-2),
                _inputs(rng, 0.05))
        tau = ctl.command(*args).copy()
        assert np.array_equal(_compiled_coupling(coupling, comp, *args), tau)
    assert _same(ctl.state, coupling) == []
    assert _same(ctl.compensator.state, comp) == []
    if compensation != "none":
        assert ctl.tau_c.any()  # the correction acted


def test_the_rls_records_largest_trace_of_p_is_the_largest_its_filters_had(
    actors: Actors
) -> None:
    ctl = actors.make_controller()
    comp = ctl.compensator
    rng = np.random.default_rng(3)
    seen = np.zeros((len(SEEDS), 3))
    for _ in range(40):
        ctl.command(_inputs(rng, 1e-3), _inputs(rng, 1e-2), _inputs(rng, 1e-3),
                    _inputs(rng, 1e-2), _inputs(rng, 0.05))
        seen = np.maximum(seen, comp.covariance_trace())
    np.testing.assert_allclose(comp.covariance_trace_max(), seen, rtol=1e-12)
    assert seen.min() > 0.0


def test_the_hands_force_and_their_compiled_steps_agree_bit_for_bit(actors: Actors) -> None:
    rng = np.random.default_rng(4)
    probe = ProbeHand(rng.normal(0.0, 0.5, (STEPS, len(SEEDS), 3)), np.array([0.0, 0.1, 0.0]),
                      stiffness=300.0, damping=2.0)
    for hand in (actors.trainer, actors.trainee, probe):
        twin = copy.deepcopy(hand.record(0)[0])
        for step in range(STEPS):
            x, v, f_env = _inputs(rng, 0.05), _inputs(rng, 0.1), _inputs(rng, 0.5)
            out, out_compiled = np.zeros((len(SEEDS), 3)), np.zeros((len(SEEDS), 3))
            if hand is actors.trainer:
                hand.force(step, x, v, out)
                _compiled_master_hand(twin, step, x, v, out_compiled)
            else:
                hand.force(step, x, v, f_env, out)
                _compiled_slave_hand(twin, step, x, v, f_env, out_compiled)
            assert out.any() and np.array_equal(out, out_compiled)
        assert _same(hand.record(0)[0], twin) == []


def test_the_fields_add_torque_and_its_compiled_step_agree_bit_for_bit(actors: Actors) -> None:
    slave = actors.scene.slave.params
    field = FieldRenderer(FieldParams(), actors.config.curve, slave, len(SEEDS),
                          torque_quantum(slave, actors.profiles[1]))
    twin = copy.deepcopy(field.state)
    theta0 = np.array([0.0, 0.3, 0.4])
    rng = np.random.default_rng(5)
    for _ in range(STEPS):
        theta, dtheta = theta0 + _inputs(rng, 0.02), _inputs(rng, 0.1)
        tau = _inputs(rng, 0.01)
        tau_compiled = tau.copy()
        field.add_torque(theta, dtheta, tau)
        _compiled_field(twin, theta, dtheta, tau_compiled)
        assert np.array_equal(tau, tau_compiled)
    assert _same(field.state, twin) == []


def _record_classes() -> list[type]:
    """Every record class the engine's, the controllers' and the world's modules define."""
    found = []
    for part in ("engine", "control", "world"):
        package = importlib.import_module(f"telehaptic_mj.{part}")
        for info in pkgutil.iter_modules(package.__path__):
            module = importlib.import_module(f"telehaptic_mj.{part}.{info.name}")
            for value in vars(module).values():
                if (isinstance(value, type) and issubclass(value, tuple)
                        and hasattr(value, "_fields") and value.__module__ == module.__name__):
                    found.append(value)
    return found


def test_every_record_says_the_axis_of_each_of_its_fields() -> None:
    classes = _record_classes()
    assert len(classes) >= 15, [c.__name__ for c in classes]
    assert {c.__name__: missing_axes(c) for c in classes if missing_axes(c)} == {}
    assert telehaptic_mj.engine.drive.Components in classes


def test_a_groups_rows_of_a_record_are_views_of_the_runs_arrays(actors: Actors) -> None:
    hand = actors.trainee.record(0)[0]
    mine = take_rows(hand, slice(1, 2))
    assert mine.press.base is hand.press and mine.wander.shape[1] == 1
    mine.press[0] = 7.0
    assert (hand.press[1] == 7.0).all()
    hand.press[:] = 0.0


def test_a_compensator_defined_outside_the_package_runs_compiled_in_a_batch(
    gain_pd: type[Compensator]
) -> None:
    # Exact sensing and torques, so what the coupling lets through of the correction is
    # the correction wherever no torque is saturated.
    config = case_config("2", duration=0.3, seeds=SEEDS, sensing=Sensing(profile="ideal"),
                         compensation=gain_pd.name, nthread=1)
    result = simulate(config)
    assert result.failure is None
    # It ran in the compiled step (numba's uncached twin: the class is not the package's).
    compiled = drive_module._drive_uncached.signatures
    assert any(GainScheduledPDState.__name__ in str(sig) for sig in compiled)
    assert not any(GainScheduledPDState.__name__ in str(sig)
                   for sig in drive_module.drive_steps.signatures)
    tr = result.trace
    e = tr.theta_ref - tr.theta_slave_sensed  # the coupling's error, as it computed it
    e_prev = np.concatenate([np.zeros_like(e[:1]), e[:-1]])
    free = (np.abs(tr.tau_slave_cmd)
            < 0.999 * np.asarray(result.scene.slave.params.torque_limit_array)).all(axis=2)
    assert free.mean() > 0.9 and tr.tau_comp.shape[1] == len(SEEDS)
    np.testing.assert_allclose(tr.tau_comp[free], _law(e, e_prev)[free], rtol=1e-9, atol=1e-12)
    # Stiffer where the error is larger: the slave tracks the master better than without.
    plain = simulate(case_config("2", duration=0.3, seeds=SEEDS, sensing=Sensing(profile="ideal"),
                                 nthread=1))
    err = np.sqrt(np.mean(e**2))
    err_plain = np.sqrt(np.mean((plain.trace.theta_ref - plain.trace.theta_slave_sensed) ** 2))
    assert err < err_plain
    assert not np.array_equal(tr.tau_slave, plain.trace.tau_slave)


# A coupling and a trainee's hand law of the test's own, each a subclass whose record class
# names its kernel, and a registry entry: a P coupling (no damping, tau_servo = Kp e) and a
# purely viscous hand (F = -B v: no wander, pushes or press).
@njit
def p_only_servo(ctl: POnlyState, theta_ref: np.ndarray, dtheta_ref: np.ndarray,
                 theta: np.ndarray, dtheta: np.ndarray) -> None:
    for a in range(theta.shape[0]):
        for j in range(3):
            e = theta_ref[a, j] - theta[a, j]
            ctl.error[a, j] = e
            ctl.tau_servo[a, j] = ctl.kp[a, j] * e


class POnlyState(CouplingState):
    servo = p_only_servo


class POnly(SlaveController):
    state_class = POnlyState


@njit
def viscous_hand_kernel(hand: ViscousHandState, step: int, x: np.ndarray, v: np.ndarray,
                        f_env: np.ndarray, out: np.ndarray) -> None:
    for a in range(v.shape[0]):
        for c in range(3):
            out[a, c] = -hand.b[a] * v[a, c]


class ViscousHandState(TraineeHandState):
    kernel = viscous_hand_kernel


class ViscousHand(TraineeHand):
    state_class = ViscousHandState


@pytest.fixture
def own_laws() -> Iterator[None]:
    assert register_coupling("p_only", POnly) is POnly
    assert register_trainee_hand("viscous", ViscousHand) is ViscousHand
    try:
        yield
    finally:
        del COUPLINGS["p_only"], TRAINEE_HANDS["viscous"]


def test_a_coupling_and_a_hand_law_defined_outside_the_package_run_compiled_in_a_batch(
    own_laws: None,
) -> None:
    config = case_config("2", duration=0.3, seeds=SEEDS, sensing=Sensing(profile="ideal"),
                         coupling="p_only", trainee_hand="viscous", nthread=1)
    result = simulate(config)
    assert result.failure is None
    compiled = [str(sig) for sig in drive_module._drive_uncached.signatures]
    assert any("POnlyState" in s and "ViscousHandState" in s for s in compiled)
    tr, slave = result.trace, result.scene.slave.params
    # The coupling's law: the command before saturation is Kp e plus the gravity torque at
    # the sensed angles (no correction: compensation none). numpy's cos and sin against
    # the kernel's, hence a relative tolerance of rounding's order.
    th = tr.theta_slave_sensed
    c2, c3 = closedform.gravity_coefficients(slave)
    gravity = np.stack([np.zeros_like(th[..., 0]), c2 * np.cos(th[..., 1]),
                        c3 * np.sin(th[..., 2])], axis=-1)
    kp = np.asarray(config.gains.kp)
    np.testing.assert_allclose(tr.tau_slave_cmd, kp * (tr.theta_ref - th) + gravity,
                               rtol=1e-12, atol=1e-12)
    # The hand's law: F = -B v with v the backward difference of the slave's tip (0 at
    # step 0), the loop's own arithmetic.
    tip = tr.tip_slave
    v = np.concatenate([np.zeros_like(tip[:1]), (tip[1:] - tip[:-1]) / 0.001])
    np.testing.assert_array_equal(tr.force_trainee, -config.trainee.damping * v)
    plain = simulate(dataclasses.replace(config, coupling="pd", trainee_hand="impedance"))
    assert not np.array_equal(tr.tau_slave, plain.trace.tau_slave)


def test_the_packages_compiled_step_counts_no_references() -> None:
    # drive_steps is compiled with numba's private _nrt=False option: the assumption that
    # its own body then holds almost no reference count (an atomic pair per array and call)
    # is checked in the compiled code itself, function by function, against the twin's for
    # records defined elsewhere (numba's runtime kept). The kernels
    # the step calls are compiled on their own and keep theirs.
    examples: list[tuple] = []
    simulate(case_config("3", duration=0.005), drive_examples=examples)
    import re

    import numba
    from numba import typeof

    from telehaptic_mj.backend.jit import materialize

    materialize()

    def body_increfs(kernel: object) -> int:
        # A fresh compilation with the kernel's own options but numba's disk cache: the
        # code of a cached one cannot be inspected (numba returns an invalid result).
        options = {k: v for k, v in kernel.options.items() if k != "cache"}
        dispatcher = numba.njit(**options)(kernel.func)
        types = tuple(typeof(a) for a in examples[0])
        dispatcher.compile(types)
        functions = re.split(r"\n(?=define )", dispatcher.inspect_llvm(types))
        step = [f for f in functions if re.match(r'define[^\n]*@"?_ZN13telehaptic_mj6engine'
                                                 r'5drive6_drive', f)]
        assert len(step) == 1  # the step's own body, inspected
        return step[0].count("@NRT_incref(")

    # A few arguments' arrays are still counted at entry (3 at the last look): the claim is
    # that the option removes the counting of the step's work, a tenth of the twin's at most.
    without, with_runtime = (body_increfs(drive_module.drive_steps),
                             body_increfs(drive_module._drive_uncached))
    assert with_runtime > 100 and without <= with_runtime // 10, (without, with_runtime)
