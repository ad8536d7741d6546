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


def hook(name: str) -> Callable[..., Any]:
    """A function ``call(record, *args)`` that returns
    ``type(record).<name>(record, *args)``: from Python by the record's class, from
    compiled code through numba's ``overload``, resolved when the caller is compiled (the
    caller is specialised per record class and calls the kernel directly)."""

    def call(record: NamedTuple, *args: Any) -> Any:
        return getattr(type(record), name)(record, *args)

    call.__name__ = call.__qualname__ = f"call_{name}"

    @overload(call)
    def _typer(record: Any, *args: Any) -> Callable | None:
        kernel = getattr(getattr(record, "instance_class", None), name, None)
        if kernel is None:
            return None
        kernel = materialize(kernel) if isinstance(kernel, Lazy) else kernel

        def impl(record: Any, *args: Any) -> Any:
            return kernel(record, *args)

        return impl

    return call


run = hook("kernel")
"""``run(record, *args)``: the record's component's step, ``type(record).kernel``."""

