"""The package's folders are its layers: no module imports a module of a higher layer."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "telehaptic_mj"
LAYERS = {"errors": 0, "io": 0, "backend": 0, "__init__": 0, "devices": 1, "world": 2,
          "control": 2, "engine": 3, "experiments": 4, "studies": 4, "sweeps": 5, "net": 5,
          "outputs": 6, "benchmarks": 7, "cli": 8, "__main__": 9}
"""Each top-level module or folder of the package, by layer (docs/design.md)."""


def _imports(path: Path) -> list[str]:
    """The package's modules that ``path`` imports (``telehaptic_mj.<part>``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "telehaptic_mj":
                out += [a.name for a in node.names]
            elif node.module.startswith("telehaptic_mj."):
                out.append(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out += [a.name.split(".")[1] for a in node.names
                    if a.name.startswith("telehaptic_mj.")]
    return out


def test_no_module_imports_a_higher_layer() -> None:
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        part = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        for name in _imports(path):
            if LAYERS.get(name, 0) > LAYERS[part]:
                upward.append(f"{path.relative_to(PACKAGE)} imports telehaptic_mj.{name}")
    assert not upward, "\n".join(upward)


def test_world_and_control_do_not_import_each_other() -> None:
    for a, b in (("world", "control"), ("control", "world")):
        for path in (PACKAGE / a).rglob("*.py"):
            assert b not in _imports(path), f"{path.relative_to(PACKAGE)} imports {b}"


def test_only_the_recording_package_imports_rerun() -> None:
    users = [
        p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
        if any(isinstance(n, (ast.Import, ast.ImportFrom))
               and any((getattr(n, "module", None) or "").startswith("rerun")
                       or a.name.startswith("rerun") for a in n.names)
               for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))))
    ]
    assert users and all(u.startswith("outputs/recording/") for u in users), users


def test_nothing_at_run_time_imports_filterpy() -> None:
    for path in PACKAGE.rglob("*.py"):
        assert "filterpy" not in path.read_text(encoding="utf-8"), path
