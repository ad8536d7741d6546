"""Components' state as typed records, and the calls that reach their kernels.

A component of the compiled loop (a sensor chain, a hand, the coupling, a compensator,
the field, the watchdog, the log) keeps its state in a :class:`typing.NamedTuple`, a
*record*:

* its fields are immutable and hold arrays (which its kernel updates in place) and
  scalars, so a record is never rebound by mistake and its rows for a group of
  simulations are a new record of views, cheap to make;
* it pickles (a sweep's worker process gets one);
* numba types it field by field, and a compiled caller is specialised for each record
  class: the caller calls that class's kernel directly, chosen when it is compiled (no
  mode number, no branch, no lookup in the step); numba.pycc exports take records too, so
  the ahead-of-time build does.

Each record class says, beside its fields:

* ``axes`` — the axis of simulations of each field: :data:`ROW` (axis 0), :data:`COLUMN`
  (axis 1), :data:`SHARED` (the same for every row), :data:`COPY` (scratch each group
  needs its own copy of) or :data:`NESTED` (a record, taken by its own ``axes``);
* ``kernel`` — its compiled step, ``kernel(record, ...)``, which :func:`run` calls (a
  component with a second step names it too, reached by its own :func:`hook`).

* :func:`take_rows` — a record's rows for a group of simulations;
* :func:`hook` — a function that calls a record class's kernel by attribute name, from
  Python and from compiled code alike;
* :func:`run` — ``hook("kernel")``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from telehaptic_mj.backend.jit import Lazy, materialize, overload

ROW = 0
"""The field's axis 0 is the axis of simulations."""
COLUMN = 1
"""The field's axis 1 is the axis of simulations (a plan of steps (L, n_sim, 3))."""
SHARED = None
"""Every simulation shares the field (a constant, an index map, a polyline)."""
COPY = "copy"
"""Scratch that each group of rows needs its own copy of (groups step on threads)."""
NESTED = "record"
"""The field is a record, taken by its own ``axes``."""


def take_rows(record: NamedTuple, rows: slice) -> NamedTuple:
    """The rows ``rows`` of a record, by its class's ``axes``: views, so the kernels write
    through to the whole run's arrays (a :data:`COPY` field is copied)."""
    axes = type(record).axes
    out = {}
    for name in record._fields:
        x = getattr(record, name)
        ax = axes[name]
        if ax == NESTED:
            out[name] = take_rows(x, rows)
        elif ax is SHARED:
            out[name] = x
        elif ax == COPY:
            out[name] = x.copy()
        elif ax == ROW:
            out[name] = x[rows]
        else:
            out[name] = x[:, rows]
    return type(record)(**out)


def missing_axes(record_class: type) -> list[str]:
    """The fields of ``record_class`` whose axis it does not say, or says wrong (none for a
    sound one)."""
    axes = getattr(record_class, "axes", {})
    known = (ROW, COLUMN, SHARED, COPY, NESTED)
    return [f for f in record_class._fields if f not in axes or axes[f] not in known]


MAX_ARGS = 8
"""The most arguments besides the record a kernel reached through :func:`hook` takes from
compiled code."""


def _given(value: Any) -> bool:
    """Whether a compiled caller passed an argument (numba types one it left out as
    ``Omitted`` of its default, None)."""
    from numba.core import types

    return not (value is None or isinstance(value, (types.Omitted, types.NoneType)))


def _impl(kernel: Any, n: int) -> Callable[..., Any]:
    """The compiled body of a hook's call with ``n`` arguments: ``kernel(record, a0, ...,
    a<n-1>)``. The arguments are spelled out, as numba's inliner takes no ``*args``."""

    def impl(record: Any, a0: Any = None, a1: Any = None, a2: Any = None, a3: Any = None,
             a4: Any = None, a5: Any = None, a6: Any = None, a7: Any = None) -> Any:
        if n == 0:
            return kernel(record)
        if n == 1:
            return kernel(record, a0)
        if n == 2:
            return kernel(record, a0, a1)
        if n == 3:
            return kernel(record, a0, a1, a2)
        if n == 4:
            return kernel(record, a0, a1, a2, a3)
        if n == 5:
            return kernel(record, a0, a1, a2, a3, a4)
        if n == 6:
            return kernel(record, a0, a1, a2, a3, a4, a5)
        if n == 7:
            return kernel(record, a0, a1, a2, a3, a4, a5, a6)
        return kernel(record, a0, a1, a2, a3, a4, a5, a6, a7)

    return impl


def hook(name: str) -> Callable[..., Any]:
    """A function ``call(record, *args)`` that returns
    ``type(record).<name>(record, *args)``: from Python by the record's class, from
    compiled code through numba's ``overload``, resolved when the caller is compiled (the
    caller is specialised per record class and calls the kernel directly, with at most
    :data:`MAX_ARGS` arguments)."""

    def call(record: NamedTuple, *args: Any) -> Any:
        return getattr(type(record), name)(record, *args)

    call.__name__ = call.__qualname__ = f"call_{name}"
    # What compiled code runs for a call: a build's key hashes this module's source
    # (backend/aot.py compiled_functions).
    call.overload_body = _impl  # type: ignore[attr-defined]

    # Inlined into the caller (numba's IR): a call frame of its own would take the record
    # and the arguments as new values whose arrays numba's runtime increfs and decrefs
    # (atomically) at every call, only to pass them on to the kernel.
    @overload(call, inline="always")
    def _typer(record: Any, a0: Any = None, a1: Any = None, a2: Any = None, a3: Any = None,
               a4: Any = None, a5: Any = None, a6: Any = None, a7: Any = None
               ) -> Callable | None:
        kernel = getattr(getattr(record, "instance_class", None), name, None)
        if kernel is None:
            return None
        kernel = materialize(kernel) if isinstance(kernel, Lazy) else kernel
        args = (a0, a1, a2, a3, a4, a5, a6, a7)
        n = sum(1 for a in args if _given(a))
        return _impl(kernel, n)

    return call


run = hook("kernel")
"""``run(record, *args)``: the record's component's step, ``type(record).kernel``."""

