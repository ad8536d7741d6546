"""The stiffness probe's results kept in the user's cache folder, so that a run that probes
its controller again (``telehaptic run``'s default) reads the numbers instead of simulating.

* :func:`cached_probe` — :func:`telehaptic_mj.experiments.probe.probe_stiffness`'s result
  for these inputs from the cache, or computed and stored;
* :func:`cached_released` — :func:`telehaptic_mj.experiments.released.released_check`'s
  result, kept the same way;
* :func:`cached_torque_step` — a reference run's RMS torque step (the chatter verdict's
  case 2, :func:`telehaptic_mj.experiments.experiment.run_cases`), kept the same way;
* :func:`probe_key`, :func:`released_key` — the keys results are stored under;
* :func:`cache_folder` — where.

A result is stored under a hash of everything it depends on: the probe's own configuration
(:func:`telehaptic_mj.experiments.probe.probe_config` of the run's: every field, nested
records and arrays included, bit for bit), the probe's parameters, the source of every
module the probe can run (the package's layers up to the experiments', which is all that
``experiments/probe.py`` may import: tests/test_layers.py) and the scene's asset files, and
the Python, numpy, scipy, numba and MuJoCo versions, the machine and its host name. Stored as
JSON (floats as their shortest round-trip repr), a cached result equals a fresh one bit for
bit. A configuration holding anything :func:`fingerprint` cannot write down is not cached.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import os
import platform
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from telehaptic_mj.backend.aot import installed_version
from telehaptic_mj.engine.config import RunConfig
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.engine.metrics import case_metrics, summarize
from telehaptic_mj.errors import TelehapticError
from telehaptic_mj.experiments import probe, released
from telehaptic_mj.io import cache_folder

PACKAGE = Path(__file__).resolve().parent.parent
PROBE_FOLDERS = ("backend", "devices", "world", "control", "engine", "experiments",
                 "studies")
"""The package's folders whose modules the probe can run (layers 0-4), beside the
top-level modules (errors, io)."""
VERSIONS = ("numpy", "scipy", "numba", "mujoco")


class Unkeyable(TelehapticError):
    """A value :func:`fingerprint` cannot write down (the probe is then not cached)."""


def fingerprint(value: Any) -> Any:
    """``value`` as JSON-ready data that tells apart any two values a run tells apart: a
    record by its type and every field, an array by dtype, shape and bytes, a float by its
    hex form; raises :class:`Unkeyable` for anything else."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, enum.Enum):
        return [type(value).__qualname__, value.name]
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value).hex()
    if isinstance(value, np.ndarray):
        data = np.ascontiguousarray(value)
        return [value.dtype.str, list(value.shape), hashlib.sha256(data.tobytes()).hexdigest()]
    if isinstance(value, (tuple, list)):
        return [type(value).__name__, [fingerprint(v) for v in value]]
    if isinstance(value, dict):
        return ["dict", [[fingerprint(k), fingerprint(v)] for k, v in value.items()]]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [f"{type(value).__module__}.{type(value).__qualname__}",
                [[f.name, fingerprint(getattr(value, f.name))]
                 for f in dataclasses.fields(value)]]
    raise Unkeyable(f"cannot key a {type(value).__name__}")


def _read(path: str) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def _walk(folder: str, suffixes: tuple[str, ...]) -> list[str]:
    """The files under ``folder`` with these suffixes, sorted (os.walk: pathlib's globbing
    costs more than the hashing here)."""
    out = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        out.extend(os.path.join(root, f) for f in files if f.endswith(suffixes))
    return sorted(out)


def source_files() -> list[str]:
    """The files whose content the probe's numbers follow: the modules of
    :data:`PROBE_FOLDERS` and the package's top level, and the scene's assets."""
    from telehaptic_mj.devices.params import PHANTOM_15

    top = str(PACKAGE)
    files = sorted(os.path.join(top, f) for f in os.listdir(top) if f.endswith(".py"))
    for folder in PROBE_FOLDERS:
        files += _walk(os.path.join(top, folder), (".py",))
    return files + _walk(str(PHANTOM_15.mjcf_path().parent), (".xml", ".json"))


def probe_key(config: RunConfig, params: dict[str, Any],
              read: Callable[[str], bytes] = _read) -> str:
    """The key of the probe of ``config`` with ``params`` (probe_stiffness's keyword
    arguments): a hash of the probe's configuration, ``params``, the sources (``read``),
    the versions and the machine (the module's docstring)."""
    directions = params.get("directions") or probe.DIRECTIONS
    config = probe.probe_config(config, len(directions), 1.0)
    return _key([fingerprint(config), fingerprint(params)], read)


def released_key(config: RunConfig, friction: bool, params: dict[str, Any],
                 read: Callable[[str], bytes] = _read) -> str:
    """The key of the released-stylus check of ``config`` (``friction`` and
    released_check's other keyword arguments ``params``), as :func:`probe_key`'s: the
    configuration the check runs (the probe's, with no hand), the arguments, the sources,
    the versions and the machine."""
    directions = params.get("directions") or probe.DIRECTIONS
    free = dataclasses.replace(config.trainee, mass=0.0, stiffness=0.0, damping=0.0)
    config = probe.probe_config(dataclasses.replace(config, trainee=free), len(directions), 1.0)
    return _key(["released", bool(friction), fingerprint(config), fingerprint(params)], read)


def _key(parts: list[Any], read: Callable[[str], bytes]) -> str:
    """A hash of ``parts`` (JSON-ready), the sources (``read``), the versions and the
    machine."""
    h = hashlib.sha256()
    h.update(json.dumps(parts).encode())
    for path in source_files():
        h.update(os.path.basename(path).encode())
        h.update(read(path))
    stack = " ".join(f"{m} {installed_version(m)}" for m in VERSIONS)
    h.update(f"{sys.version} {stack} {platform.machine()} {platform.node()}".encode())
    return h.hexdigest()[:32]


def _encode(result: probe.ProbeResult) -> str:
    return json.dumps(dataclasses.asdict(result), indent=0)


def _decode(text: str) -> probe.ProbeResult:
    data = json.loads(text)
    data["directions"] = {k: tuple(v) for k, v in data["directions"].items()}
    if data["stiff_hand"] is not None:
        data["stiff_hand"] = probe.StiffHandResult(**data["stiff_hand"])
    return probe.ProbeResult(**data)


def cached_probe(config: RunConfig, **params: Any) -> probe.ProbeResult:
    """:func:`telehaptic_mj.experiments.probe.probe_stiffness` of ``config`` with
    ``params``: read from the cache when it holds the result for these inputs, else
    computed and stored (a folder that cannot be written, or inputs that cannot be keyed,
    leave the result computed and unstored)."""
    return _cached("probe", lambda: probe_key(config, params),
                   lambda: probe.probe_stiffness(config, **params), _encode, _decode)


def cached_released(config: RunConfig, friction: bool = True,
                    **params: Any) -> released.ReleasedResult:
    """:func:`telehaptic_mj.experiments.released.released_check` of ``config``, as
    :func:`cached_probe` keeps the probe's (in the cache's ``released`` folder)."""
    return _cached("released", lambda: released_key(config, friction, params),
                   lambda: released.released_check(config, friction, **params),
                   lambda r: json.dumps(dataclasses.asdict(r), indent=0),
                   lambda text: released.ReleasedResult(**json.loads(text)))


def cached_torque_step(config: RunConfig, bounded: bool) -> float | None:
    """The RMS step-to-step torque change [N m] of a run of ``config`` (averaged over its
    seeds, as :func:`summarize` gives it; ``bounded`` as :func:`simulate`'s), as
    :func:`cached_probe` keeps the probe's (in the cache's ``torque_step`` folder): keyed
    on the whole configuration, the sources, the versions and the machine."""
    def run() -> float | None:
        return summarize(case_metrics(simulate(config, None, bounded=bounded)))[
            "rms_torque_step_n_m"]

    return _cached("torque_step", lambda: _key(["torque_step", bool(bounded),
                                                fingerprint(config)], _read),
                   run, json.dumps, json.loads)


def _cached(folder: str, key: Callable[[], str], compute: Callable[[], Any],
            encode: Callable[[Any], str], decode: Callable[[str], Any]) -> Any:
    """``compute()``'s result, read from ``folder`` of the cache under ``key()`` when there,
    else computed and stored (whole or not at all, for a concurrent reader)."""
    try:
        path = cache_folder() / folder / f"{key()}.json"
    except Unkeyable:
        return compute()
    try:
        return decode(path.read_text())
    except (OSError, ValueError, KeyError, TypeError):
        pass  # not there, or unreadable: computed afresh
    result = compute()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".tmp",
                                         delete=False) as tmp:
            tmp.write(encode(result))
        os.replace(tmp.name, path)
    except OSError:
        pass  # a read-only cache: the result is still right
    return result
