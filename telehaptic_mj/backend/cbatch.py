"""MuJoCo's batch through its C API, so that compiled code can step it.

* :class:`CBatch` — ``nsim`` simulations of one model on a thread pool (``mjb_makeBatch``),
  its state and outputs as live numpy arrays, and the addresses a compiled loop needs;
* :func:`mjb_step_call`, :func:`mj_step_call` — call ``mjb_step`` / ``mj_step`` through
  their addresses from numba-compiled code;
* :data:`PROTOTYPES`, :data:`STRUCTS` — the ``mjbatch.h`` declarations, by hand (ctypes
  cannot read a header; tests/test_cbatch_header.py checks them against the installed one);
* :func:`library_path` — the ``mujoco`` package's ``libmujoco`` (Linux or macOS);
* :func:`address_of` — the C pointer behind a binding's ``MjModel`` / ``MjData``.

``mujoco.batch.Batch`` is a Python wrapper of the same C batch (``mjbatch.h``), but it does
not expose the batch's address, so a compiled loop could not step it without coming back to
Python every step. :class:`CBatch` makes the batch through ``libmujoco``'s exported
``mjb_*`` functions instead (ctypes), with the same semantics: state fields bound as views
of the state rows, derived fields copied out after every call, a failed simulation's status
and message. The function addresses are passed to the compiled code as arguments, never
baked into it, so numba can cache the code across processes.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from telehaptic_mj.backend.jit import intrinsic, njit
from telehaptic_mj.errors import TelehapticError

LIBRARY_PATTERNS = ("libmujoco.so*", "libmujoco*.dylib")
"""The file names ``libmujoco`` has in the ``mujoco`` package's folder: Linux's
``libmujoco.so.<version>``, macOS's ``libmujoco.<version>.dylib``."""


class LibraryNotFound(TelehapticError):
    """The ``mujoco`` package's folder holds no ``libmujoco`` (the message names the
    patterns looked for and the folder)."""


def library_path(folder: str | os.PathLike | None = None) -> Path:
    """The ``libmujoco`` in ``folder`` (None: the installed ``mujoco`` package's, whose
    copy the Python bindings themselves load, so the process holds one MuJoCo), by
    :data:`LIBRARY_PATTERNS`; of several, the one named with ``mujoco.__version__``."""
    where = Path(os.path.dirname(mujoco.__file__) if folder is None else folder)
    found = sorted({f for pattern in LIBRARY_PATTERNS for f in where.glob(pattern)})
    if not found:
        raise LibraryNotFound(f"no MuJoCo library ({' or '.join(LIBRARY_PATTERNS)}) in "
                              f"{where}: the mujoco package's install is incomplete")
    versioned = [f for f in found if mujoco.__version__ in f.name]
    return (versioned or found)[0]


class MjBatchConfig(ctypes.Structure):
    """``mjBatchConfig`` (``mjbatch.h``): threads including the caller's (<= 0: one per
    logical CPU), and one ``mjData`` per simulation (``persistent``) instead of one per
    thread."""

    _fields_ = [("nthread", ctypes.c_int), ("persistent", ctypes.c_bool)]


class MjWarningStat(ctypes.Structure):
    """``mjWarningStat`` (``mjdata.h``): a warning's last info and how many times it was
    raised; :attr:`CBatch.warnings` views an array of them as int32 pairs."""

    _fields_ = [("lastinfo", ctypes.c_int), ("number", ctypes.c_int)]


STRUCTS: dict[str, type[ctypes.Structure]] = {
    "mjBatchConfig": MjBatchConfig,
    "mjWarningStat": MjWarningStat,
}
"""The C structs this module declares, by their names in MuJoCo's headers
(tests/test_cbatch_header.py checks them against the installed headers)."""

_p = ctypes.c_void_p
_i = ctypes.c_int
_ip = ctypes.POINTER(ctypes.c_int)
PROTOTYPES: dict[str, tuple[Any, list[Any]]] = {
    "mjb_makeBatch": (_p, [_p, _i, ctypes.POINTER(MjBatchConfig), ctypes.c_char_p, _i]),
    "mjb_deleteBatch": (None, [_p]),
    "mjb_nstate": (_i, [_p]),
    "mjb_state": (_p, [_p]),
    "mjb_stateComponent": (_p, [_p, _i, _ip]),
    "mjb_output": (_p, [_p, ctypes.c_char_p, _ip, _ip]),
    "mjb_step": (_i, [_p, _p, _i, _i, _i]),
    "mjb_forward": (_i, [_p, _p, _i, _i]),
    "mjb_status": (_p, [_p]),
    "mjb_warning": (ctypes.POINTER(MjWarningStat), [_p]),
    "mjb_error": (ctypes.c_char_p, [_p, _i]),
}
"""The ``mjbatch.h`` functions this module calls: name -> (return type, argument types),
as ctypes declares them (``c_void_p`` for an opaque or untyped pointer; checked against the
installed header by tests/test_cbatch_header.py)."""


def _library() -> ctypes.CDLL:
    """``libmujoco`` (:func:`library_path`) with :data:`PROTOTYPES` declared."""
    lib = ctypes.CDLL(str(library_path()))
    for name, (res, args) in PROTOTYPES.items():
        f = getattr(lib, name)
        f.restype, f.argtypes = res, args
    return lib


_lib = _library()


def address_of(struct: mujoco.MjModel | mujoco.MjData) -> int:
    """The ``mjModel*`` or ``mjData*`` behind a binding's object, as an integer, for
    MuJoCo's C functions.

    The bindings expose it only as the private ``_address`` (no public attribute or
    function gives it: ``mujoco.batch.Batch`` keeps its own batch's address private too),
    so this is the one place that reads it. The assumption that it is the pointer MuJoCo's
    own functions take is tested (tests/test_cbatch_header.py: a field read through
    ctypes at the address, and a C function called with it, agree with the binding)."""
    return int(struct._address)


WARNINGS = {
    "mjWARN_INERTIA": "(near) singular inertia matrix",
    "mjWARN_CONTACTFULL": "too many contacts in the contact list",
    "mjWARN_CNSTRFULL": "too many constraints",
    "mjWARN_BADQPOS": "bad number in qpos",
    "mjWARN_BADQVEL": "bad number in qvel",
    "mjWARN_BADQACC": "bad number in qacc",
    "mjWARN_BADCTRL": "bad number in ctrl",
}
"""MuJoCo's warnings (``mjtWarning``), as ``mjtype.h`` describes them."""


def warning_totals(stats: np.ndarray) -> np.ndarray:
    """How many warnings each simulation has raised, (nsim,), from MuJoCo's warning
    statistics ``stats`` (nsim, mjNWARNING, 2): :attr:`CBatch.warnings`, or
    ``mujoco.batch.Batch.warning``."""
    return stats[:, :, 1].sum(axis=1)


@njit(cache=True)
def warnings_changed(stats: np.ndarray, seen: np.ndarray) -> bool:
    """Whether any simulation's warning total differs from ``seen`` (nsim,): the per-step
    check, allocation-free (a warning is no error to the batch: MuJoCo resets the
    simulation to its model's pose and steps on)."""
    for a in range(stats.shape[0]):
        total = 0
        for k in range(stats.shape[1]):
            total += stats[a, k, 1]
        if total != seen[a]:
            return True
    return False


def new_warnings(stats: np.ndarray, seen: np.ndarray) -> list[tuple[int, str]]:
    """The simulations whose warning totals differ from ``seen`` (nsim,) (updated in
    place), each with the warnings it has raised, e.g. "mjWARN_BADQACC (bad number in qacc,
    info 3)"; ``stats`` as for :func:`warning_totals`."""
    out = []
    totals = warning_totals(stats)
    for a in np.flatnonzero(totals != seen):
        names = []
        for k in range(stats.shape[1]):
            if stats[a, k, 1] > 0:
                name = mujoco.mjtWarning(k).name
                names.append(f"{name} ({WARNINGS.get(name, 'a warning')}, "
                             f"info {int(stats[a, k, 0])})")
        out.append((int(a), ", ".join(names)))
        seen[a] = totals[a]
    return out


MJB_STEP = ctypes.cast(_lib.mjb_step, ctypes.c_void_p).value
"""Address of ``int mjb_step(mjBatch*, const int* ids, int nid, int nstep, int stage)``."""
MJ_STEP = ctypes.cast(_lib.mj_step, ctypes.c_void_p).value
"""Address of ``void mj_step(const mjModel*, mjData*)``."""

_STATE_BITS = {
    "qpos": mujoco.mjtState.mjSTATE_QPOS,
    "qvel": mujoco.mjtState.mjSTATE_QVEL,
    "ctrl": mujoco.mjtState.mjSTATE_CTRL,
    "qfrc_applied": mujoco.mjtState.mjSTATE_QFRC_APPLIED,
    "xfrc_applied": mujoco.mjtState.mjSTATE_XFRC_APPLIED,
}


class _Handle:
    """Owns an ``mjBatch*``: frees it when the last holder (the batch, its arrays) is gone."""

    def __init__(self, address: int) -> None:
        self.address = address

    def __del__(self) -> None:
        if self.address:
            _lib.mjb_deleteBatch(self.address)
            self.address = 0


class _Block:
    """A block of the batch's float64 memory for numpy (``np.asarray`` of it views the
    memory); it holds the batch's handle, so no array outlives the memory it views."""

    def __init__(self, owner: _Handle, address: int, shape: tuple[int, ...]) -> None:
        self.owner = owner
        self.__array_interface__ = {"data": (address, False), "shape": shape,
                                    "typestr": "<f8", "version": 3}


class BatchError(TelehapticError):
    """MuJoCo could not make the batch (its message says why)."""


class CBatch:
    """``nsim`` simulations of a copy of ``model`` on ``nthread`` threads (0: one per CPU),
    one ``mjData`` per simulation (persistent), as ``mujoco.batch.Batch(model, nsim,
    nthread, persistent=True)`` makes them.

    :meth:`bind` gives live (nsim, ...) arrays; :attr:`address` and :data:`MJB_STEP` are
    what compiled code passes to :func:`mjb_step_call`.
    """

    def __init__(self, model: mujoco.MjModel, nsim: int, nthread: int = 0) -> None:
        cfg = MjBatchConfig(int(nthread), True)
        err = ctypes.create_string_buffer(512)
        ptr = _lib.mjb_makeBatch(address_of(model), int(nsim), ctypes.byref(cfg), err, 512)
        if not ptr:
            raise BatchError(f"MuJoCo could not make a batch of {nsim}: "
                             f"{err.value.decode(errors='replace')}")
        self._handle = _Handle(ptr)
        self.address: int = ptr
        """The ``mjBatch*``, as an integer."""
        self.nsim = int(nsim)
        self.model = model
        self._data = mujoco.MjData(model)  # for the fields' shapes
        nstate = _lib.mjb_nstate(ptr)
        self._state_ptr = _lib.mjb_state(ptr)
        self.state = np.asarray(_Block(self._handle, self._state_ptr, (self.nsim, nstate)))
        """The state rows (nsim, nstate), in ``mj_getState`` order."""
        self._status = np.ctypeslib.as_array(
            ctypes.cast(_lib.mjb_status(ptr), ctypes.POINTER(ctypes.c_int)), (self.nsim,))
        nwarn = mujoco.mjtWarning.mjNWARNING.value
        pair = ctypes.sizeof(MjWarningStat) // ctypes.sizeof(ctypes.c_int)
        self.warnings = np.ctypeslib.as_array(
            ctypes.cast(_lib.mjb_warning(ptr), ctypes.POINTER(ctypes.c_int)),
            (self.nsim, nwarn, pair))
        """MuJoCo's warning statistics per simulation, (nsim, mjNWARNING, 2) int32: each
        warning's last info and how many times it was raised (``mjWarningStat``). A
        warning is no error to the batch: a bad qacc resets the simulation and it steps
        on, so the loop watches these counts."""
        self._bound: dict[str, np.ndarray] = {}

    def bind(self, name: str) -> np.ndarray:
        """A live (nsim, ...) array of the mjData field ``name``: a view of the state rows
        for a state field (written: the simulation's state at its next call), else the
        field copied out after every call (read only)."""
        if name in self._bound:
            return self._bound[name]
        shape = getattr(self._data, name).shape
        if name in _STATE_BITS:
            size = ctypes.c_int(0)
            comp = _lib.mjb_stateComponent(self.address, int(_STATE_BITS[name]),
                                           ctypes.byref(size))
            offset = (comp - self._state_ptr) // 8
            out = self.state[:, offset : offset + size.value].reshape(self.nsim, *shape)
        else:
            size, elem = ctypes.c_int(0), ctypes.c_int(0)
            raw = _lib.mjb_output(self.address, name.encode(), ctypes.byref(size),
                                  ctypes.byref(elem))
            if not raw or elem.value != 8:
                raise BatchError(f"mjData field {name!r} cannot be bound as float64 outputs")
            block = _Block(self._handle, raw, (self.nsim, size.value))
            out = np.asarray(block).reshape(self.nsim, *shape)
            out.flags.writeable = False
        self._bound[name] = out
        return out

    def forward(self, stage: int) -> int:
        """Compute the stages up to ``stage`` (mjtStage) on every simulation; the number
        that failed."""
        return int(_lib.mjb_forward(self.address, None, self.nsim, int(stage)))

    def step(self, stage: int, ids: np.ndarray | None = None) -> int:
        """One ``mj_step`` of the simulations ``ids`` (int32; None: all), then the stages up
        to ``stage``; the number that failed."""
        if ids is None:
            return int(_lib.mjb_step(self.address, None, self.nsim, 1, int(stage)))
        ids = np.ascontiguousarray(ids, dtype=np.int32)
        return int(_lib.mjb_step(self.address, ids.ctypes.data, len(ids), 1, int(stage)))

    def failed(self, ids: np.ndarray | None = None) -> np.ndarray:
        """The simulations (of ``ids``; None: all) whose last call failed."""
        sel = np.arange(self.nsim) if ids is None else np.asarray(ids)
        return sel[self._status[sel] != 0]

    def error(self, sim: int) -> str:
        """The message of simulation ``sim``'s last failed call, or ''."""
        msg = _lib.mjb_error(self.address, int(sim))
        return msg.decode(errors="replace") if msg else ""


@intrinsic
def mjb_step_call(typingctx, fn, batch, ids, nid, nstep, stage):  # noqa: ANN001, ANN201
    """``mjb_step(batch, ids, nid, nstep, stage)`` through its address ``fn`` (all
    integers; ``ids`` 0 for every simulation): the number of simulations that failed."""
    from llvmlite import ir
    from numba import types

    sig = types.int32(types.intp, types.intp, types.intp, types.int32, types.int32,
                      types.int32)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        ptr = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(i32, [ptr, ptr, i32, i32, i32])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr),
                                args[3], args[4], args[5]])

    return sig, codegen


@intrinsic
def mj_step_call(typingctx, fn, model, data):  # noqa: ANN001, ANN201
    """``mj_step(model, data)`` through its address ``fn`` (integers)."""
    from llvmlite import ir
    from numba import types

    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def batch_replay_kernel(fn: int, batch: int, stage: int, ctrl_in: np.ndarray,
                        hand_in: np.ndarray, ctrl: np.ndarray, xfrc: np.ndarray,
                        hands: np.ndarray) -> int:
    """Bare stepping of a batch, compiled as the loop is: per step ``i`` every simulation's
    ``ctrl`` = ``ctrl_in[i]`` (n_steps, nsim, nu) [N m] and the force on hand body
    ``hands[k]`` = ``hand_in[i, :, k]`` (n_steps, nsim, 2, 3) [N], then ``mjb_step``.
    Returns the steps taken (fewer: a simulation failed)."""
    for i in range(ctrl_in.shape[0]):
        for a in range(ctrl.shape[0]):
            for k in range(ctrl.shape[1]):
                ctrl[a, k] = ctrl_in[i, a, k]
            for d in range(hands.shape[0]):
                for c in range(3):
                    xfrc[a, hands[d], c] = hand_in[i, a, d, c]
        if mjb_step_call(fn, batch, 0, ctrl.shape[0], 1, stage) != 0:
            return i
    return ctrl_in.shape[0]


@njit(cache=True)
def data_replay_kernel(fn: int, model: int, data: int, ctrl_in: np.ndarray,
                       hand_in: np.ndarray, ctrl: np.ndarray, xfrc: np.ndarray,
                       hands: np.ndarray) -> None:
    """Bare ``mj_step`` of one ``mjData`` (its address ``data``, ``ctrl`` and ``xfrc`` its
    arrays), compiled: per step ``ctrl`` = ``ctrl_in[i]`` (n_steps, nu) and the hand
    forces ``hand_in[i]`` (n_steps, 2, 3) [N] on the bodies ``hands``, then ``mj_step``."""
    for i in range(ctrl_in.shape[0]):
        for k in range(ctrl.shape[0]):
            ctrl[k] = ctrl_in[i, k]
        for d in range(hands.shape[0]):
            for c in range(3):
                xfrc[hands[d], c] = hand_in[i, d, c]
        mj_step_call(fn, model, data)
