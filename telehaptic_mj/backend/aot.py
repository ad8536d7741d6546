"""The loop's compiled step, built ahead of time, so that a run does not import numba.

* :func:`find` — the ahead-of-time build of a kernel for these arguments' types, or None;
* :func:`build` — compile kernels for example arguments, each into an extension module of
  its own (``numba.pycc``) with a manifest of the argument types each export takes;
* :func:`ready` — whether a build of these kernels for these sources is there, every export
  built from today's sources of the records' kernels it takes;
* :func:`compiled_functions`, :func:`source_key` — what a kernel's build compiles and the
  key its build is filed under.

numba compiles the same code just in time too (:mod:`telehaptic_mj.backend.jit`), and does for
anything the build does not cover; both give the same numbers bit for bit (the same LLVM
code, no fast-math). The build goes to ``$TELEHAPTIC_AOT_DIR``, else beside the package
(``telehaptic_mj/_aot``) when that is writable, else ``~/.cache/telehaptic-mj``. Its name
holds the kernel's :func:`source_key`: a hash of the source files of the modules whose
functions the build compiles (the kernel and every kernel it calls, transitively, found in
the functions' code), of the constants they read from their modules, and of the Python,
numpy and numba versions and the machine; so a build is never used for other code, and an
edit elsewhere (a help string) leaves it in use.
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
from types import CodeType, FunctionType, ModuleType
from typing import Any

import numpy as np

PACKAGE = Path(__file__).resolve().parent.parent
_loaded: dict[int, tuple[ModuleType | None, dict[str, str]]] = {}
"""The loaded builds, by the id of their kernel."""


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


def _kernel(value: Any) -> FunctionType | None:
    """The Python function behind a kernel: a deferred one (:class:`jit.Lazy`), a numba
    dispatcher or intrinsic, or the compiled body of a function numba overloads (its
    ``overload_body``, :func:`telehaptic_mj.backend.records.hook`'s); None for anything
    else."""
    space = None if isinstance(value, ModuleType) else getattr(value, "__dict__", None)
    if not isinstance(space, dict):
        return None
    for attr in ("func", "py_func", "_defn", "overload_body"):
        f = space.get(attr)
        if isinstance(f, FunctionType):
            return f
    return None


def _codes(code: CodeType) -> list[CodeType]:
    """A code object and those nested in it (an intrinsic's codegen, a closure)."""
    out = [code]
    for c in code.co_consts:
        if isinstance(c, CodeType):
            out.extend(_codes(c))
    return out


def compiled_functions(root: Any) -> dict[str, FunctionType]:
    """The package's functions a build of the kernel ``root`` compiles, by qualified name
    ("module:name"): ``root`` and, transitively, every kernel whose name its code reads,
    as a global or as an attribute of a module it imports."""
    found: dict[str, FunctionType] = {}
    todo = [root]
    while todo:
        f = _kernel(todo.pop())
        if f is None or not f.__module__.startswith("telehaptic_mj"):
            continue
        name = f"{f.__module__}:{f.__qualname__}"
        if name in found:
            continue
        found[name] = f
        space = f.__globals__
        for code in _codes(f.__code__):
            for n in code.co_names:
                value = space.get(n)
                if isinstance(value, ModuleType):
                    todo.extend(vars(value)[a] for a in code.co_names if a in vars(value))
                elif value is not None:
                    todo.append(value)
    return found


def _constant(value: Any) -> str | None:
    """A global's value as numba freezes it into compiled code (a number, a string, a tuple
    of them, an array's bytes), written down; None for anything else."""
    if isinstance(value, (bool, int, float, str, tuple)):
        return repr(value)
    if isinstance(value, np.ndarray):
        digest = hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest()
        return f"{value.dtype.str}{value.shape}{digest}"
    return None


def _constants(f: FunctionType) -> list[str]:
    """The constants ``f``'s code reads from its module's globals or from a module it
    imports (numba freezes them into the compiled code), as "name=value"."""
    out = []
    for code in _codes(f.__code__):
        for n in code.co_names:
            value = f.__globals__.get(n)
            spaces = [vars(value)] if isinstance(value, ModuleType) else []
            written = _constant(value)
            if written is not None:
                out.append(f"{n}={written}")
            for space in spaces:
                out.extend(f"{n}.{a}={_constant(space[a])}" for a in code.co_names
                           if a in space and _constant(space[a]) is not None)
    return sorted(set(out))


def _read_source(module: str) -> bytes:
    """A module's source file."""
    return Path(sys.modules[module].__file__).read_bytes()


def installed_version(name: str) -> str:
    """The installed version of the distribution of top-level package ``name``, without
    importing it: its ``__version__`` when it is imported, else its ``.dist-info`` folder's
    name beside it (reading its metadata costs tens of milliseconds)."""
    module = sys.modules.get(name)
    if isinstance(getattr(module, "__version__", None), str):
        return module.__version__
    head, tail = f"{name}-", ".dist-info"
    for entry in sys.path:  # in import order: the first that holds it is what imports
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        if name in names:
            found = [n for n in names if n.startswith(head) and n.endswith(tail)]
            if len(found) == 1:
                return found[0][len(head) : -len(tail)]
            break
    from importlib.metadata import version

    return version(name)


def _sources_hash(functions: dict[str, FunctionType], read: Callable[[str], bytes]) -> Any:
    """A sha256 of the sources (``read``) of the modules of ``functions`` and of the
    constants each function reads (:func:`_constants`)."""
    h = hashlib.sha256()
    for module in sorted({f.__module__ for f in functions.values()}):
        h.update(module.encode())
        h.update(read(module))
    for name, f in sorted(functions.items()):
        h.update(f"{name}:{_constants(f)}".encode())
    return h


def source_key(root: Any, read: Callable[[str], bytes] = _read_source) -> str:
    """The key a build of kernel ``root`` is filed under: a hash of the source (``read``)
    of every module :func:`compiled_functions` finds, of the constants those functions read
    (:func:`_constants`), and of the Python, numpy and numba versions and the machine
    (numba's without importing it: :func:`installed_version`)."""
    h = _sources_hash(compiled_functions(root), read)
    numba = installed_version("numba")
    h.update(f"{sys.version} {np.__version__} {numba} {platform.machine()}".encode())
    return h.hexdigest()[:16]


def _record_classes(args: Sequence[Any]) -> set[type]:
    """The record classes (NamedTuples) among ``args``, nested records included."""
    out: set[type] = set()
    for x in args:
        if isinstance(x, tuple):
            if hasattr(x, "_fields"):
                out.add(type(x))
            out |= _record_classes(x)
    return out


def _class_names(args: Sequence[Any]) -> list[str]:
    """``module:qualname`` of each record class among ``args``, sorted."""
    return sorted(f"{c.__module__}:{c.__qualname__}" for c in _record_classes(args))


def _class_digest(name: str, read: Callable[[str], bytes]) -> str:
    """A hash of the sources (``read``) of what the kernels of the record class named
    ``module:qualname`` compile, and of the constants they read."""
    module, qualname = name.split(":")
    cls: Any = importlib.import_module(module)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    functions: dict[str, FunctionType] = {}
    for value in vars(cls).values():
        if _kernel(value) is not None:
            functions.update(compiled_functions(value))
    return _sources_hash(functions, read).hexdigest()


_DIGESTS: dict[str, str] = {}
"""Each record class's :func:`_class_digest` from the sources on disk, once per process."""


def _classes_key(names: Sequence[str], read: Callable[[str], bytes] | None = None) -> str:
    """:func:`records_key` of the record classes named ``module:qualname`` (``read``: a
    source reader; None: the files on disk, each class's digest kept for the process)."""
    h = hashlib.sha256()
    for name in sorted(names):
        if read is None:
            if name not in _DIGESTS:
                _DIGESTS[name] = _class_digest(name, _read_source)
            digest = _DIGESTS[name]
        else:
            digest = _class_digest(name, read)
        h.update(f"{name}={digest}\n".encode())
    return h.hexdigest()[:16]


def records_key(args: Sequence[Any], read: Callable[[str], bytes] | None = None) -> str:
    """A hash of the sources of the modules whose functions the records among ``args`` bring
    into a build, class by class: a record's class names its kernels
    (:mod:`telehaptic_mj.backend.records`), which a compiled caller reaches through the
    record's type, never by a name in its code, so :func:`source_key` cannot see them; each
    export of a build is kept with this key and used only while it holds (``read``: as
    :func:`_classes_key`'s)."""
    return _classes_key(_class_names(args), read)


def _current(entry: Any) -> bool:
    """Whether a manifest's entry was built from today's sources of its records' kernels."""
    if not isinstance(entry, dict) or "classes" not in entry:
        return False
    try:
        return entry.get("records") == _classes_key(entry["classes"])
    except (ImportError, AttributeError, ValueError):
        return False  # a class that is gone or renamed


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


def _paths(root: Any) -> tuple[Path, Path, str]:
    """The build of ``root``: its extension module, its manifest and its module name."""
    name = f"{_kernel(root).__name__}_{source_key(root)}"
    folder = _folder()
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return folder / f"{name}{suffix}", folder / f"{name}.json", name


def _module(root: Any) -> tuple[ModuleType | None, dict[str, dict[str, str]]]:
    """The loaded build of ``root`` and its manifest (None, {}: no build loads)."""
    if id(root) not in _loaded:
        so, manifest, name = _paths(root)
        module, table = None, {}
        if so.exists() and manifest.exists():
            try:
                table = json.loads(manifest.read_text())
                spec = importlib.util.spec_from_file_location(name, so)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
            except (OSError, ImportError, ValueError):
                module, table = None, {}
        _loaded[id(root)] = (module, table)
    return _loaded[id(root)]


def ready(*roots: Any) -> bool:
    """Whether a build of each kernel of ``roots`` for their sources is there and loads, and
    each of its exports for the records it takes was built from today's sources of those
    records' kernels (an edit of a compensator leaves the build's key as it was, not its
    exports: :func:`records_key`)."""
    for r in roots:
        module, table = _module(r)
        if module is None or not all(_current(e) for e in table.values()):
            return False
    return True


def find(root: Any, args: Sequence[Any]) -> Callable | None:
    """The build of kernel ``root`` for the types of ``args``, or None (no build, or none
    for these types)."""
    module, table = _module(root)
    if module is None:
        return None
    entry = table.get(key(args))
    if not isinstance(entry, dict) or entry.get("records") != records_key(args):
        return None
    return getattr(module, entry["export"], None)


def build(examples: dict[Any, list[Sequence[Any]]]) -> list[Path]:
    """Compile each kernel of ``examples`` (the kernel -> example argument tuples) for each
    distinct set of its argument types into an extension module of its own, with its
    manifest; returns the modules' paths. A module is written to a temporary name and moved
    into place, so a concurrent run sees the old state or the whole new one; the kernel's
    builds for other sources are removed."""
    import warnings

    import numba

    with warnings.catch_warnings():
        # numba.pycc is "pending deprecation" (numba 0.57 on) with no replacement yet;
        # the pinned numba has it, and numba's just-in-time kernels stand in without it.
        warnings.simplefilter("ignore", numba.NumbaPendingDeprecationWarning)
        from numba.pycc import CC

    from telehaptic_mj.backend.jit import Lazy, materialize

    materialize()
    out = []
    for root, cases in examples.items():
        so, manifest, name = _paths(root)
        so.parent.mkdir(parents=True, exist_ok=True)
        jitted = root.make() if isinstance(root, Lazy) else root
        cc = CC(name)
        table: dict[str, dict[str, str]] = {}
        for args in cases:
            k = key(args)
            if k in table:
                continue
            export = f"{jitted.__name__}_{len(table)}"
            types = tuple(numba.typeof(a) for a in args)
            jitted.compile(types)  # from numba's cache when it is there
            result = jitted.overloads[types].signature.return_type
            cc.export(export, result(*types))(jitted.py_func)
            table[k] = {"export": export, "records": records_key(args),
                        "classes": _class_names(args)}
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
            cc.output_dir = tmp
            cc.verbose = False
            cc.compile()
            built = next(Path(tmp).glob(f"{name}*"))
            tmp_manifest = Path(tmp) / "manifest.json"
            tmp_manifest.write_text(json.dumps(table, indent=1))
            stem = name.rsplit("_", 1)[0]
            for old in so.parent.glob(f"{stem}_*"):
                if old.name.split(".")[0].rsplit("_", 1)[0] == stem:
                    old.unlink(missing_ok=True)
            os.replace(built, so)
            os.replace(tmp_manifest, manifest)
        _loaded.pop(id(root), None)
        out.append(so)
    return out
