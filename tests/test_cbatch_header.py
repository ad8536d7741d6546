"""``backend/cbatch.py``'s hand-written C declarations against the headers the installed
``mujoco`` wheel ships (``mujoco/include/mujoco``), its library's location, and the
model address it reads from the bindings."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import mujoco
import pytest

from telehaptic_mj.backend import cbatch
from telehaptic_mj.errors import TelehapticError

INCLUDE = Path(mujoco.__file__).parent / "include"
HEADERS = INCLUDE / "mujoco"

SCALARS: dict[str, type] = {
    "int": ctypes.c_int,
    "char": ctypes.c_char,
    "mjtNum": ctypes.c_double,
    "mjtBool": ctypes.c_bool,
    "mjtSize": ctypes.c_int64,
}
"""The C scalar types of the declarations, as ctypes names them (``mjtype.h``: mjtNum is
double, mjtBool C's _Bool, mjtSize int64_t)."""


def _code(path: Path) -> str:
    """A header without its comments."""
    text = path.read_text()
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", " ", text)


def _ctype(decl: str) -> tuple[str, int]:
    """A C type (with or without a parameter's name after it) as (base type, pointer
    depth): "const mjModel* const* models" is ("mjModel", 2)."""
    words = decl.replace("const", " ").replace("*", " * ").split()
    return next(w for w in words if w != "*"), words.count("*")


def header_functions(path: Path) -> dict[str, tuple[tuple[str, int], list[tuple[str, int]]]]:
    """Every ``MJAPI`` function of a header: name -> (return type, argument types)."""
    out = {}
    for ret, name, args in re.findall(r"MJAPI\s+([\w\s\*]+?)\s*\b(\w+)\s*\(([^)]*)\)\s*;",
                                      _code(path)):
        params = [a.strip() for a in args.split(",") if a.strip() and a.strip() != "void"]
        out[name] = (_ctype(ret), [_ctype(a) for a in params])
    return out


def header_structs(folder: Path) -> dict[str, list[tuple[str, str]]]:
    """Every ``typedef struct x_ { ... } x;`` of the headers in ``folder``: name -> its
    fields as (C type, name), in order (the structs cbatch declares have no arrays)."""
    out = {}
    for path in sorted(folder.glob("*.h")):
        for body, name in re.findall(r"typedef\s+struct\s+\w+\s*\{([^{}]*)\}\s*(\w+)\s*;",
                                     _code(path)):
            fields = []
            for line in body.split(";"):
                words = line.replace("*", " * ").split()
                if words:
                    fields.append((" ".join(words[:-1]), words[-1]))
            out[name] = fields
    return out


def _same(declared: object, c_type: tuple[str, int]) -> bool:
    """Whether a ctypes declaration passes a C type as the ABI does."""
    base, stars = c_type
    if stars == 0:
        return declared is None if base == "void" else declared is SCALARS.get(base, object())
    if declared is ctypes.c_void_p:  # any data pointer, untyped
        return True
    if stars == 1 and base == "char" and declared is ctypes.c_char_p:
        return True
    target = getattr(declared, "_type_", None)
    if stars != 1 or not isinstance(target, type):
        return False
    return target is SCALARS.get(base) or target is cbatch.STRUCTS.get(base)


def prototype_mismatches(prototypes: dict, functions: dict) -> list[str]:
    """What in ``prototypes`` (cbatch.PROTOTYPES' form) disagrees with the header's
    ``functions``: one line per wrong function."""
    wrong = []
    for name, (res, args) in prototypes.items():
        if name not in functions:
            wrong.append(f"{name}: not in the header")
            continue
        c_res, c_args = functions[name]
        if not _same(res, c_res):
            wrong.append(f"{name}: returns {c_res}, declared {res}")
        if len(args) != len(c_args):
            wrong.append(f"{name}: takes {len(c_args)} arguments, declared {len(args)}")
        for k, (a, c) in enumerate(zip(args, c_args, strict=False)):
            if not _same(a, c):
                wrong.append(f"{name}: argument {k} is {c}, declared {a}")
    return wrong


def struct_mismatches(struct: type[ctypes.Structure], fields: list[tuple[str, str]]) -> list[str]:
    """What in a ctypes struct disagrees with the header's fields (names, types, order)."""
    declared = [(n, t) for n, t in struct._fields_]
    wrong = []
    if [n for n, _ in declared] != [n for _, n in fields]:
        wrong.append(f"{struct.__name__}: fields {[n for n, _ in declared]}, "
                     f"header {[n for _, n in fields]}")
    for (name, t), (c_type, _) in zip(declared, fields, strict=False):
        if not _same(t, _ctype(c_type)):
            wrong.append(f"{struct.__name__}.{name}: header {c_type}, declared {t}")
    return wrong


def c_layout(struct: str, fields: list[str], tmp: Path) -> list[int]:
    """``sizeof(struct)`` and each field's ``offsetof``, as the C compiler lays it out from
    MuJoCo's headers."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler to lay out MuJoCo's structs")
    src = tmp / "layout.c"
    terms = [f"(long)sizeof({struct})"] + [f"(long)offsetof({struct}, {f})" for f in fields]
    src.write_text("#include <stdio.h>\n#include <stddef.h>\n#include <mujoco/mujoco.h>\n"
                   "#include <mujoco/mjbatch.h>\n"
                   "int main(void) {\n" + "".join(f'  printf("%ld\\n", {t});\n' for t in terms)
                   + "  return 0;\n}\n")
    exe = tmp / "layout"
    built = subprocess.run([cc, f"-I{INCLUDE}", str(src), "-o", str(exe)],
                           capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def test_every_ctypes_prototype_matches_mjbatch_h() -> None:
    functions = header_functions(HEADERS / "mjbatch.h")
    assert len(functions) > len(cbatch.PROTOTYPES)  # the parser read the header
    assert functions["mjb_makeBatch"] == (("mjBatch", 1), [("mjModel", 1), ("int", 0),
                                                           ("mjBatchConfig", 1), ("char", 1),
                                                           ("int", 0)])
    assert prototype_mismatches(cbatch.PROTOTYPES, functions) == []


@pytest.mark.parametrize("wrong", ["an int as a pointer", "a pointer as an int", "no result",
                                   "an argument short", "a typed pointer to the wrong type",
                                   "a misspelt name"])
def test_a_wrong_prototype_is_caught(wrong: str) -> None:
    functions = header_functions(HEADERS / "mjbatch.h")
    protos = dict(cbatch.PROTOTYPES)
    res, args = protos["mjb_step"]
    if wrong == "an int as a pointer":
        protos["mjb_step"] = (res, [*args[:2], ctypes.c_void_p, *args[3:]])
    elif wrong == "a pointer as an int":
        protos["mjb_step"] = (res, [ctypes.c_int, *args[1:]])
    elif wrong == "no result":
        protos["mjb_step"] = (None, args)
    elif wrong == "an argument short":
        protos["mjb_step"] = (res, args[:-1])
    elif wrong == "a typed pointer to the wrong type":
        protos["mjb_stateComponent"] = (ctypes.c_void_p, [ctypes.c_void_p, ctypes.c_int,
                                                          ctypes.POINTER(ctypes.c_double)])
    else:
        protos["mjb_stepp"] = protos.pop("mjb_step")
    assert len(prototype_mismatches(protos, functions)) == 1


def test_the_structs_match_the_headers_in_names_types_order_and_layout(tmp_path: Path) -> None:
    structs = header_structs(HEADERS)
    for name, struct in cbatch.STRUCTS.items():
        fields = structs[name]
        assert struct_mismatches(struct, fields) == [], name
        names = [n for n, _ in struct._fields_]
        size, *offsets = c_layout(name, names, tmp_path)
        assert ctypes.sizeof(struct) == size, name
        assert [getattr(struct, n).offset for n in names] == offsets, name


def test_a_wrong_struct_is_caught() -> None:
    fields = header_structs(HEADERS)["mjBatchConfig"]

    class Swapped(ctypes.Structure):
        _fields_ = [("persistent", ctypes.c_bool), ("nthread", ctypes.c_int)]

    class Widened(ctypes.Structure):
        _fields_ = [("nthread", ctypes.c_int), ("persistent", ctypes.c_int)]

    class Padded(ctypes.Structure):
        _fields_ = [("nthread", ctypes.c_int), ("persistent", ctypes.c_bool),
                    ("spare", ctypes.c_bool)]

    assert struct_mismatches(Swapped, fields)
    assert struct_mismatches(Widened, fields)
    assert struct_mismatches(Padded, fields)


def test_the_library_is_found_by_pattern_on_linux_and_macos(tmp_path: Path) -> None:
    assert cbatch.library_path().parent == Path(mujoco.__file__).parent
    for name in (f"libmujoco.so.{mujoco.__version__}", f"libmujoco.{mujoco.__version__}.dylib",
                 "libmujoco.dylib"):
        folder = tmp_path / name
        folder.mkdir()
        (folder / name).touch()
        (folder / "libother.so").touch()
        assert cbatch.library_path(folder) == folder / name


def test_a_missing_library_names_the_files_and_the_folder(tmp_path: Path) -> None:
    with pytest.raises(cbatch.LibraryNotFound) as caught:
        cbatch.library_path(tmp_path)
    assert isinstance(caught.value, TelehapticError)
    message = str(caught.value)
    assert str(tmp_path) in message
    assert "libmujoco.so*" in message and "libmujoco*.dylib" in message


def test_the_bindings_address_is_the_pointer_mujocos_functions_take() -> None:
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body>"
        "<body pos='1 0 0'><joint type='hinge'/><geom size='0.1'/></body>"
        "</worldbody></mujoco>")
    data = mujoco.MjData(model)
    address = cbatch.address_of(model)
    # mjModel starts with its sizes, nq then nv (mjtSize each; mjmodel.h).
    first = header_structs(HEADERS)["mjModel"][:2]
    assert first == [("mjtSize", "nq"), ("mjtSize", "nv")]
    sizes = (ctypes.c_int64 * 2).from_address(address)
    assert (sizes[0], sizes[1]) == (model.nq, model.nv) == (8, 7)
    lib = ctypes.CDLL(str(cbatch.library_path()))
    lib.mj_stateSize.restype = ctypes.c_int
    lib.mj_stateSize.argtypes = [ctypes.c_void_p, ctypes.c_int]
    spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
    assert lib.mj_stateSize(address, spec) == mujoco.mj_stateSize(model, spec)
    # mj_step through the addresses steps the binding's own mjData.
    step = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(cbatch.MJ_STEP)
    step(address, cbatch.address_of(data))
    assert data.time == model.opt.timestep
    assert data.qpos[2] < 0.0  # the free body fell
