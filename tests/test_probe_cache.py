"""The stiffness probe's cache (``experiments/probe_cache.py``): a cached result equals a
fresh one bit for bit, and any changed input misses."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.control.coupling import CouplingGains
from telehaptic_mj.experiments import probe, probe_cache
from telehaptic_mj.experiments.cases import case_config

SHORT = {"directions": {"+x": (1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0)}, "hold": 0.1,
         "rest": 0.05, "settle": 0.1, "stiff_hand": False}
"""A probe of two directions, 0.4 s long."""


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("TELEHAPTIC_CACHE_DIR", str(tmp_path))
    return tmp_path / "probe"


def _spy(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """Count the probes computed (the cache's misses)."""
    calls: list[object] = []
    real = probe.probe_stiffness

    def counted(config: object, **params: object) -> probe.ProbeResult:
        calls.append(config)
        return real(config, **params)

    monkeypatch.setattr(probe, "probe_stiffness", counted)
    return calls


def test_a_cached_probe_equals_a_fresh_one_bit_for_bit(cache: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    config = case_config("3", duration=0.05)
    fresh = probe.probe_stiffness(config, **SHORT)
    calls = _spy(monkeypatch)
    stored = probe_cache.cached_probe(config, **SHORT)
    assert len(calls) == 1 and len(list(cache.glob("*.json"))) == 1
    read = probe_cache.cached_probe(config, **SHORT)
    assert len(calls) == 1  # read, not computed
    # repr tells floats apart by their last bit (shortest round trip) and tuples from lists.
    assert repr(dataclasses.asdict(read)) == repr(dataclasses.asdict(fresh))
    assert repr(dataclasses.asdict(stored)) == repr(dataclasses.asdict(fresh))
    assert read.directions == fresh.directions and read.within_budget == fresh.within_budget


def test_a_changed_configuration_misses_the_cache(cache: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    config = case_config("3", duration=0.05)
    calls = _spy(monkeypatch)
    probe_cache.cached_probe(config, **SHORT)
    stiffer = dataclasses.replace(config, gains=CouplingGains(kp=(3.0, 3.0, 3.0)))
    probe_cache.cached_probe(stiffer, **SHORT)
    assert len(calls) == 2 and len(list(cache.glob("*.json"))) == 2
    probe_cache.cached_probe(config, **SHORT)
    assert len(calls) == 2


def test_every_input_of_the_probe_is_in_its_key(monkeypatch: pytest.MonkeyPatch) -> None:
    config = case_config("3", duration=0.05)
    key = probe_cache.probe_key(config, SHORT)
    curve = config.curve
    points = curve.control_points.copy()
    points[0, 0] = np.nextafter(points[0, 0], np.inf)  # one bit
    moved = dataclasses.replace(curve, control_points=points)
    changed = {
        "a field": dataclasses.replace(config, compensation="none"),
        "a nested field": dataclasses.replace(config, gains=CouplingGains(kp=(3.0, 3.0, 3.0))),
        "an array's last bit": dataclasses.replace(config, curve=moved),
    }
    for what, other in changed.items():
        assert probe_cache.probe_key(other, SHORT) != key, what
    assert probe_cache.probe_key(config, {**SHORT, "force": 0.5}) != key
    files = probe_cache.source_files()
    for name in ("probe.py", "drive.py", "sensing.py", "phantom15.xml"):
        path = next(f for f in files if f.endswith(name))
        edited = probe_cache.probe_key(
            config, SHORT, read=lambda p, e=path: probe_cache._read(p) + (b"#" if p == e else b""))
        assert edited != key, name
    monkeypatch.setattr(probe_cache, "installed_version", lambda name: "0.0")
    assert probe_cache.probe_key(config, SHORT) != key


def test_what_the_probe_replaces_and_the_command_line_are_not_in_its_key() -> None:
    # The probe runs its own duration and seeds; the command line is not what it runs.
    config = case_config("3", duration=0.05)
    key = probe_cache.probe_key(config, SHORT)
    assert probe_cache.probe_key(dataclasses.replace(config, duration=12.0), SHORT) == key
    assert probe_cache.probe_key(dataclasses.replace(config, seeds=(3, 4)), SHORT) == key
    files = probe_cache.source_files()
    assert not any("/cli/" in f or "/outputs/" in f for f in files)
    assert any(f.endswith("/cli/run.py") for f in
               probe_cache._walk(str(probe_cache.PACKAGE), (".py",)))


RELEASED = {"directions": {"+x": (1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0)}, "hold": 0.05,
            "settle": 0.05, "rest": 1.2}
"""A released-stylus check of two directions, about 1.4 s long."""


def test_a_cached_released_check_equals_a_fresh_one_and_friction_keys_it(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from telehaptic_mj.experiments import released

    config = case_config("3", duration=0.05)
    fresh = released.released_check(config, True, **RELEASED)
    calls: list[bool] = []
    real = released.released_check

    def counted(config: object, friction: bool = True, **params: object) -> object:
        calls.append(friction)
        return real(config, friction, **params)

    monkeypatch.setattr(released, "released_check", counted)
    stored = probe_cache.cached_released(config, True, **RELEASED)
    read = probe_cache.cached_released(config, True, **RELEASED)
    assert calls == [True]  # computed once, then read
    assert repr(dataclasses.asdict(read)) == repr(dataclasses.asdict(fresh))
    assert repr(dataclasses.asdict(stored)) == repr(dataclasses.asdict(fresh))
    assert read.limit_cycle_free == fresh.limit_cycle_free
    probe_cache.cached_released(config, False, **RELEASED)
    assert calls == [True, False]  # friction off is another check
    assert len(list((cache.parent / "released").glob("*.json"))) == 2


def test_a_cached_torque_step_equals_a_fresh_runs_and_the_seeds_key_it(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The chatter verdict's reference (case 2's RMS torque step), kept as the probe is.
    from telehaptic_mj.engine.loop import simulate
    from telehaptic_mj.engine.metrics import case_metrics, summarize

    config = case_config("2", duration=0.3)
    fresh = summarize(case_metrics(simulate(config, None, bounded=False)))["rms_torque_step_n_m"]
    calls: list[object] = []
    real = probe_cache.simulate

    def counted(config: object, *args: object, **kwargs: object) -> object:
        calls.append(config)
        return real(config, *args, **kwargs)

    monkeypatch.setattr(probe_cache, "simulate", counted)
    stored = probe_cache.cached_torque_step(config, False)
    read = probe_cache.cached_torque_step(config, False)
    assert len(calls) == 1  # computed once, then read
    assert repr(read) == repr(stored) == repr(fresh)
    probe_cache.cached_torque_step(dataclasses.replace(config, seeds=(1,)), False)
    assert len(calls) == 2  # other seeds are another run
    assert len(list((cache.parent / "torque_step").glob("*.json"))) == 2
