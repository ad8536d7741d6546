"""numba, imported only when something is compiled.

* :func:`njit`, :func:`intrinsic`, :func:`overload` — numba's decorators, deferred: a
  decorated function is a :class:`Lazy` until the first call of any of them (or
  :func:`materialize`) imports numba;
* :func:`materialize` — import numba, make every deferred function what numba's decorator
  makes, and put those in place of the :class:`Lazy` objects in the package's modules, so
  that numba finds compiled functions when it compiles their callers.

Importing numba (and, through it, scipy's BLAS) is most of a run's start-up. A run whose
loop is compiled ahead of time (:mod:`telehaptic_mj.backend.aot`) never calls a deferred
function before its first step, so it never imports numba there.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

_PENDING: list[Lazy] = []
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
        if self.real is None:
            import numba
            import numba.extending

            if self.kind == "njit":
                self.real = numba.njit(**self.options)(self.func)
            elif self.kind == "overload":
                numba.extending.overload(self.options["target"])(self.func)
                self.real = self.func
            else:
                self.real = numba.extending.intrinsic(self.func)
        return self.real

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return materialize(self)(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name in ("kind", "func", "options", "real"):
            raise AttributeError(name)
        return getattr(materialize(self), name)


def _deferred(kind: str, func: Callable | None, options: dict[str, Any]) -> Any:
    def wrap(f: Callable) -> Any:
        lazy = Lazy(kind, f, options)
        if _DONE:  # numba is there already: no reason to wait
            return lazy.make()
        _PENDING.append(lazy)
        return lazy

    return wrap if func is None else wrap(func)


def njit(func: Callable | None = None, **options: Any) -> Any:
    """``numba.njit(**options)``, deferred (as ``@njit`` or ``@njit(cache=True, ...)``)."""
    return _deferred("njit", func, options)


def intrinsic(func: Callable) -> Any:
    """``numba.extending.intrinsic``, deferred."""
    return _deferred("intrinsic", func, {})


def overload(target: Callable) -> Callable[[Callable], Any]:
    """``numba.extending.overload(target)``, deferred: the typing function it decorates is
    registered with numba when numba is imported, before anything is compiled."""
    return lambda typer: _deferred("overload", typer, {"target": target})


def materialize(lazy: Lazy | None = None) -> Any:
    """Import numba, make every deferred function and put it in place of its :class:`Lazy`
    in every loaded module of the package (callers compiled later then see numba's objects);
    returns what ``lazy`` became (None: nothing asked)."""
    global _DONE
    if not _DONE:
        made = {id(x): x.make() for x in _PENDING}
        for name, module in list(sys.modules.items()):
            if module is None or not (name == "telehaptic_mj" or name.startswith("telehaptic_mj.")):
                continue
            space = vars(module)
            for key, value in list(space.items()):
                if isinstance(value, Lazy) and id(value) in made:
                    space[key] = made[id(value)]
        _PENDING.clear()
        _DONE = True
    return None if lazy is None else lazy.make()


def materialized() -> bool:
    """Whether numba has been imported for the package's kernels."""
    return _DONE
