"""Rerun recordings of runs: the 3D scene at display rate, the time series at 1 kHz.

* :func:`record_run`, :func:`record_cases` — one ``.rrd`` with every case beside the
  others (each under ``/case<K>``, on the timelines ``sim_time`` and ``step``), and a
  blueprint: a compare tab, then one tab per case;
* :func:`read_series`, :func:`check_recording` — reading one back;
* :mod:`.frames` (no Rerun), :mod:`.geometry`, :mod:`.series`, :mod:`.blueprint` — what a
  recording shows, its geoms, one case's logging, the blueprint.

The only package that imports Rerun (``rerun-sdk`` 0.41). docs/outputs.md ("The
recording") gives the entity layout. Files are written to a temporary file beside the target
and renamed over it: an interrupted write never leaves a truncated ``.rrd``.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from telehaptic_mj.engine.trace import RunResult
from telehaptic_mj.errors import InputError, OptionError
from telehaptic_mj.experiments.experiment import CaseOutcome
from telehaptic_mj.outputs.recording.blueprint import blueprint, case_eye
from telehaptic_mj.outputs.recording.frames import APPLICATION_ID
from telehaptic_mj.outputs.recording.series import log_case


def _write(
    path: str | os.PathLike[str],
    runs: Sequence[tuple[str, RunResult, dict[str, Any] | None]],
    application_id: str,
    recording_id: str | None,
    strict: bool,
    sim: int,
) -> Path:
    path = Path(path)
    if path.suffix != ".rrd":
        raise OptionError(f"{path}: a recording's name must end in .rrd")
    keys = [k for k, _, _ in runs]
    if len(set(keys)) != len(keys):
        raise OptionError(f"each case may appear once in a recording, got {keys}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    previous_strict = rr.strict_mode()
    rec: rr.RecordingStream | None = None
    try:
        # mkstemp creates the file 0600; give the recording the permissions of a new file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        if strict:
            rr.set_strict_mode(True)
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        if not rec.is_enabled():
            raise OptionError("Rerun logging is disabled (RERUN=off?); cannot write a recording")
        layout = blueprint(
            [(k, r.trace.rls_coefficients is not None) for k, r, _ in runs],
            {k: case_eye(r, sim) for k, r, _ in runs if 0 <= sim < r.trace.qpos.shape[1]},
        )
        rec.save(tmp, default_blueprint=layout)
        for i, (key, result, summary) in enumerate(runs):
            log_case(rec, key, result, sim, summary, i)
        rec.flush()
        rec.disconnect()  # closes the file sink: writes the footer (chunk manifest)
        rec = None
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # Ctrl-C, a logging mistake in strict mode, a full disk: keep whatever was at the
        # target, remove the partial file.
        if rec is not None:
            try:
                rec.disconnect()
            except Exception:  # noqa: BLE001 - the original error matters, not this one
                pass
        tmp.unlink(missing_ok=True)
        raise
    finally:
        rr.set_strict_mode(previous_strict)
    return path


def record_run(
    result: RunResult,
    path: str | os.PathLike[str],
    case_key: str,
    *,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    strict: bool = False,
    sim: int = 0,
    summary: dict[str, Any] | None = None,
) -> Path:
    """Write one run (:class:`telehaptic_mj.engine.trace.RunResult`) as a recording at ``path``.

    The case's entities sit under ``/case<case_key>`` (module docstring). ``strict`` turns
    Rerun's logging warnings into exceptions. ``sim`` picks the simulation of a batch;
    ``summary`` (the run's metrics, :func:`telehaptic_mj.engine.metrics.summarize`) goes into the
    case's info text. Returns ``path``.
    """
    return _write(path, [(case_key, result, summary)], application_id, recording_id, strict, sim)


def record_cases(
    outcomes: Sequence[CaseOutcome],
    path: str | os.PathLike[str],
    *,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    strict: bool = False,
    sim: int = 0,
) -> list[Path]:
    """Write the cases (:class:`telehaptic_mj.experiments.experiment.CaseOutcome`) as one
    recording at
    ``path``, each under its own prefix, with a compare tab (module docstring).

    Returns the files written (one).
    """
    if not outcomes:
        raise OptionError("no cases to record")
    runs = [(o.key, o.result, o.summary) for o in outcomes]
    return [_write(path, runs, application_id, recording_id, strict, sim)]


# --- reading -----------------------------------------------------------------------


def read_series(path: str | os.PathLike[str], entity: str) -> np.ndarray:
    """The scalars logged on ``entity`` in a recording, in step order, shape (rows, k)."""
    rows: list[tuple[np.ndarray, np.ndarray]] = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        step = batch.column("step").to_numpy()
        values = np.array(batch.column("Scalars:scalars").to_pylist(), dtype=float)
        rows.append((step, values.reshape(len(step), -1)))
    if not rows:
        raise InputError(f"{path}: no scalars on {entity}")
    step = np.concatenate([s for s, _ in rows])
    values = np.concatenate([v for _, v in rows])
    return values[np.argsort(step, kind="stable")]


def check_recording(path: str | os.PathLike[str]) -> None:
    """Raise :class:`InputError` unless ``path`` is a readable Rerun recording."""
    try:
        # Rerun warns about a file without its footer ("legacy format") before failing to
        # read it: the one line this raises says what is wrong instead.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = RrdReader(path).recordings()
        if not found:
            raise InputError(f"{path}: no recording in this file")
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - Rerun's reader raises various types
        raise InputError(f"{path}: not a readable Rerun recording ({exc})") from None
