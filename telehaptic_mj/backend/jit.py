"""numba, imported only when something is compiled.

* :func:`njit`, :func:`intrinsic` — numba's decorators, deferred: a decorated function is a
  :class:`Lazy` until its first call (or :func:`materialize`) imports numba;
* :func:`overload` — ``numba.extending.overload``, deferred: registered when numba is
  imported, before anything is compiled;
* :func:`materialize` — import numba and teach it to type a :class:`Lazy` as what it
  stands for, so that a compiled function calls a deferred one as numba's own;
* :func:`python_function` — the Python function a kernel is made from, for callers that
  evaluate its equations with numpy or call it once outside a loop (no numba import).

Importing numba (and, through it, scipy's BLAS) is most of a run's start-up. A run whose
loop is compiled ahead of time (:mod:`telehaptic_mj.backend.aot`) never calls a deferred
function before its first step, so it never imports numba there.

The modules keep their :class:`Lazy` objects: when numba compiles a caller, it types each
global it calls through ``typeof``, and :func:`materialize` registers ``typeof`` of a
:class:`Lazy` as the type of the dispatcher (or intrinsic) it makes, so nothing in the
package's namespaces is rewritten.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

_DONE = False


class Lazy:
    """A function for numba's ``njit`` (or ``intrinsic``) with its options, made on first
    use; attributes and calls go to what numba makes."""

    def __init__(self, kind: str, func: Callable, options: dict[str, Any]) -> None:
        self.kind, self.func, self.options = kind, func, options
        self.real: Any = None
        self.__name__ = func.__name__
        self.__qualname__ = func.__qualname__
        self.__module__ = func.__module__
        self.__doc__ = func.__doc__
        self.__wrapped__ = func

    def make(self) -> Any:
        """What numba's decorator makes of the function (made once)."""
        if self.real is None:
            if not _DONE:
                materialize()  # numba must type the Lazy objects its callers reach
            import numba
            import numba.extending

            if self.kind == "njit":
                self.real = numba.njit(**self.options)(self.func)
                if self.options.get("cache"):
                    drop_unreadable_cache_index(self.real)
            elif self.kind == "overload":
                options = {k: v for k, v in self.options.items() if k != "target"}
                numba.extending.overload(self.options["target"], **options)(self.func)
                self.real = self.func
            else:
                self.real = numba.extending.intrinsic(self.func)
        return self.real

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        real = self.real
        if real is None:
            real = materialize(self)
        return real(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name in ("kind", "func", "options", "real"):
            raise AttributeError(name)
        return getattr(materialize(self), name)


def drop_unreadable_cache_index(dispatcher: Any) -> bool:
    """Remove ``dispatcher``'s numba cache index if it cannot be read; whether it did.

    numba unpickles a function's whole cache index (the argument types of every cached
    compilation) before it checks that the index is fresh, and raises if that fails, instead
    of compiling afresh. An index written by an earlier version of the package whose record
    classes have since been renamed or removed cannot be unpickled (its types name them): a
    stale ``__pycache__`` after an upgrade would stop every run. Removed, the index is
    rebuilt on the next compilation. numba has no public way to make this check: it reads the
    dispatcher's ``_cache._cache_file`` (tests/test_jit.py checks the assumption)."""
    index = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if index is None or not hasattr(index, "_load_index"):
        return False
    try:
        index._load_index()
    except Exception:  # noqa: BLE001 - any failure to unpickle means unreadable
        Path(index._index_path).unlink(missing_ok=True)
        return True
    return False


def _deferred(kind: str, func: Callable | None, options: dict[str, Any]) -> Any:
    def wrap(f: Callable) -> Any:
        lazy = Lazy(kind, f, options)
        return lazy.make() if _DONE else lazy  # numba there already: no reason to wait

    return wrap if func is None else wrap(func)


def njit(func: Callable | None = None, **options: Any) -> Any:
    """``numba.njit(**options)``, deferred (as ``@njit`` or ``@njit(cache=True, ...)``)."""
    return _deferred("njit", func, options)


def intrinsic(func: Callable) -> Any:
    """``numba.extending.intrinsic``, deferred."""
    return _deferred("intrinsic", func, {})


_OVERLOADS: list[Lazy] = []
"""Deferred overloads, registered by :func:`materialize` (a compiled caller reaches an
overload through its target, never through a :class:`Lazy` value numba could type)."""


def overload(target: Callable, **options: Any) -> Callable[[Callable], Any]:
    """``numba.extending.overload(target, **options)``, deferred: the typing function it
    decorates is registered with numba when numba is imported, before anything is
    compiled."""

    def wrap(typer: Callable) -> Any:
        lazy = Lazy("overload", typer, {"target": target, **options})
        if _DONE:
            return lazy.make()
        _OVERLOADS.append(lazy)
        return lazy

    return wrap


def materialize(lazy: Lazy | None = None) -> Any:
    """Import numba and register how it types a :class:`Lazy` (as the dispatcher or
    intrinsic it makes, made then); returns what ``lazy`` became (None: nothing asked)."""
    global _DONE
    if not _DONE:
        from numba.core.registry import cpu_target
        from numba.extending import typeof_impl

        @typeof_impl.register(Lazy)
        def _typeof_lazy(value: Lazy, context: Any) -> Any:
            real = value.make()
            typing = cpu_target.typing_context
            typing.refresh()  # an intrinsic registers its type on creation
            return typing.resolve_value_type(real)

        _DONE = True
        for deferred in _OVERLOADS:
            deferred.make()
        _OVERLOADS.clear()
    return None if lazy is None else lazy.make()


def python_function(kernel: Any) -> Callable[..., Any]:
    """The Python function ``kernel`` (a :class:`Lazy`, or numba's dispatcher when numba was
    imported before the kernel's module) is made from: the same source, run by Python."""
    if isinstance(kernel, Lazy):
        return kernel.func
    return kernel.py_func


def materialized() -> bool:
    """Whether numba has been imported for the package's kernels."""
    return _DONE
