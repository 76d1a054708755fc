"""The architecture as the docs' architecture page draws it: the core's layers use only the layers below
them, the Python package has no module-level import circle, no source file outgrows 800 lines,
and the scripts in baselines/ import the package, never each other."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "rust_core" / "src"
#: The core's layers, bottom first (a module may use only those before it).
LAYERS = ["error", "rng", "model", "road", "leader", "sensing", "control", "sim", "task", "batch", "paper", "fuzzing",
          "python"]  # fmt: skip


def _code(path: Path) -> str:
    """A Rust file without its comments and its test module."""
    text = path.read_text()
    cut = text.find("#[cfg(test)]")
    text = text if cut < 0 else text[:cut]
    return "\n".join(line.split("//")[0] for line in text.splitlines())


def test_every_core_module_is_a_layer() -> None:
    tops = {p.stem if p.is_file() else p.name for p in SRC.iterdir()} - {"lib"}
    assert tops == set(LAYERS), tops ^ set(LAYERS)


def test_the_core_uses_only_the_layers_below() -> None:
    up = []
    for path in SRC.rglob("*.rs"):
        rel = path.relative_to(SRC)
        layer = rel.parts[0].removesuffix(".rs")
        if layer == "lib":
            continue
        for used in set(re.findall(r"crate::(\w+)", _code(path))):
            if used in LAYERS and used != layer and LAYERS.index(used) > LAYERS.index(layer):
                up.append(f"{rel} uses {used}")
    assert not up, up


def test_no_source_file_outgrows_800_lines() -> None:
    files = [*SRC.rglob("*.rs"), *(ROOT / "envs").rglob("*.py"), *(ROOT / "baselines").glob("*.py")]
    long = {str(p.relative_to(ROOT)): n for p in files if (n := len(p.read_text().splitlines())) > 800}
    assert not long, long


def _module_imports(path: Path, package: str) -> set[str]:
    """The package modules that ``path`` imports at module level (not in functions, not only for
    type checking)."""
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for sub in ast.walk(node) if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) else []:
            if isinstance(sub, ast.ImportFrom) and sub.module and sub.level == 0:
                if sub.module == package:
                    out |= {f"{package}.{a.name}" for a in sub.names}
                elif sub.module.startswith(package + "."):
                    out.add(sub.module)
            elif isinstance(sub, ast.Import):
                out |= {a.name for a in sub.names if a.name.startswith(package + ".")}
    return out


def test_the_python_package_has_no_import_circle() -> None:
    pkg = ROOT / "envs" / "carfollow"
    modules = {}
    for path in pkg.rglob("*.py"):
        rel = path.relative_to(pkg.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        modules[name] = path
    graph = {m: {d for d in _module_imports(p, "carfollow") if d in modules and d != m} for m, p in modules.items()}
    # Depth-first search for a back edge.
    state: dict[str, int] = {}

    def visit(m: str, trail: list[str]) -> list[str] | None:
        state[m] = 1
        for d in graph[m]:
            if state.get(d) == 1:
                return [*trail, m, d]
            if d not in state and (found := visit(d, [*trail, m])):
                return found
        state[m] = 2
        return None

    for m in graph:
        if m not in state:
            assert (circle := visit(m, [])) is None, " -> ".join(circle or [])


def test_scripts_import_the_package_not_each_other() -> None:
    scripts = {p.stem for p in (ROOT / "baselines").glob("*.py")}
    for path in (ROOT / "baselines").glob("*.py"):
        tree = ast.parse(path.read_text())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not imported & scripts, f"{path.name} imports {imported & scripts}"
