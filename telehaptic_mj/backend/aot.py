"""The loop's compiled step, built ahead of time, so that a run does not import numba.

* :func:`find` — the ahead-of-time build of a kernel for these arguments' types, or None;
* :func:`build` — compile kernels for example arguments into one extension module
  (``numba.pycc``) with a manifest of the argument types each export takes;
* :func:`ready` — whether a build for this version of the sources is there.

numba compiles the same code just in time too (:mod:`telehaptic_mj.backend.jit`), and does for
anything the build does not cover; both give the same numbers bit for bit (the same LLVM
code, no fast-math). The build goes to ``$TELEHAPTIC_AOT_DIR``, else beside the package
(``telehaptic_mj/_aot``) when that is writable, else ``~/.cache/telehaptic-mj``; its name
holds a hash of the package's sources and of the Python, numpy and numba versions, so a
build is never used for other code.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import platform
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

PACKAGE = Path(__file__).resolve().parent.parent
_loaded: dict[str, Any] = {}


def _folder() -> Path:
    env = os.environ.get("TELEHAPTIC_AOT_DIR")
    if env:
        return Path(env)
    here = PACKAGE / "_aot"
    try:
        here.mkdir(exist_ok=True)
        if os.access(here, os.W_OK):
            return here
    except OSError:
        pass
    return Path.home() / ".cache" / "telehaptic-mj"


def _version() -> str:
    """A hash of every source file of the package and of the versions the build depends
    on (numba's read from its metadata: importing numba is what this module avoids)."""
    from importlib.metadata import version

    h = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        h.update(path.relative_to(PACKAGE).as_posix().encode())
        h.update(path.read_bytes())
    h.update(f"{sys.version} {np.__version__} {version('numba')} {platform.machine()}".encode())
    return h.hexdigest()[:16]


def key(args: Sequence[Any]) -> str:
    """The argument types as numba types them, without numba: per array its dtype, number
    of dimensions, layout (C-contiguous or not) and whether it is writeable; per scalar
    bool, int or float; tuples nested, a NamedTuple with its class's name."""
    out = []
    for x in args:
        if isinstance(x, tuple):
            # A record (a NamedTuple) by its class too: records of the same field types
            # choose different kernels.
            name = f"{type(x).__module__}.{type(x).__qualname__}" if hasattr(x, "_fields") else ""
            out.append(name + "(" + key(x) + ")")
        elif isinstance(x, np.ndarray):
            layout = "C" if x.flags.c_contiguous else ("F" if x.flags.f_contiguous else "A")
            out.append(f"{x.dtype.str}{x.ndim}{layout}{'w' if x.flags.writeable else 'r'}")
        elif isinstance(x, (bool, np.bool_)):
            out.append("b")
        elif isinstance(x, (int, np.integer)):
            out.append("i")
        elif isinstance(x, (float, np.floating)):
            out.append("f")
        else:
            out.append(type(x).__name__)
    return ",".join(out)


def _paths() -> tuple[Path, Path, str]:
    name = f"loop_{_version()}"
    folder = _folder()
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return folder / f"{name}{suffix}", folder / f"{name}.json", name


def _module() -> tuple[ModuleType | None, dict[str, str]]:
    if "module" not in _loaded:
        so, manifest, name = _paths()
        module, table = None, {}
        if so.exists() and manifest.exists():
            try:
                table = json.loads(manifest.read_text())
                spec = importlib.util.spec_from_file_location(name, so)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
            except (OSError, ImportError, ValueError):
                module, table = None, {}
        _loaded["module"], _loaded["table"] = module, table
    return _loaded["module"], _loaded["table"]


def ready() -> bool:
    """Whether a build for these sources is there and loads."""
    return _module()[0] is not None


def find(kernel: str, args: Sequence[Any]) -> Callable | None:
    """The build of ``kernel`` for the types of ``args``, or None (no build, or none for
    these types)."""
    module, table = _module()
    if module is None:
        return None
    export = table.get(f"{kernel}:{key(args)}")
    return None if export is None else getattr(module, export, None)


def build(examples: dict[str, tuple[Any, list[Sequence[Any]]]]) -> Path:
    """Compile each kernel of ``examples`` (its name -> (the jitted kernel, example argument
    tuples)) for each distinct set of argument types, into one extension module and its
    manifest; returns the module's path. The module is written to a temporary name and
    moved into place, so a concurrent run sees the old state or the whole new one."""
    import warnings

    import numba

    with warnings.catch_warnings():
        # numba.pycc is "pending deprecation" (numba 0.57 on) with no replacement yet;
        # the pinned numba has it, and numba's just-in-time kernels stand in without it.
        warnings.simplefilter("ignore", numba.NumbaPendingDeprecationWarning)
        from numba.pycc import CC

    from telehaptic_mj.backend.jit import Lazy, materialize

    materialize()
    so, manifest, name = _paths()
    so.parent.mkdir(parents=True, exist_ok=True)
    cc = CC(name)
    table: dict[str, str] = {}
    for kernel, (function, cases) in examples.items():
        jitted = function.make() if isinstance(function, Lazy) else function
        for args in cases:
            k = f"{kernel}:{key(args)}"
            if k in table:
                continue
            export = f"{kernel}_{len(table)}"
            types = tuple(numba.typeof(a) for a in args)
            jitted.compile(types)  # from numba's cache when it is there
            result = jitted.overloads[types].signature.return_type
            cc.export(export, result(*types))(jitted.py_func)
            table[k] = export
    with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
        cc.output_dir = tmp
        cc.verbose = False
        cc.compile()
        built = next(Path(tmp).glob(f"{name}*"))
        tmp_manifest = Path(tmp) / "manifest.json"
        tmp_manifest.write_text(json.dumps(table, indent=1))
        os.replace(built, so)
        os.replace(tmp_manifest, manifest)
    _loaded.clear()
    return so
