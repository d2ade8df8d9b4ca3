"""The package's shape: subpackages by stage, small modules, no import cycles, no private names across modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ads40tri"
MAX_MODULE_LINES = 600
STAGES = ("geometry", "model", "io", "solve", "quality", "report", "simulation", "studies")
FRONT = "cli"  # the command line: a subpackage above the stages (its commands, its parser)
TOP_LEVEL = {"__init__", "api", "errors", "settings"}  # modules that stay beside the subpackages


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def top_level_imports(tree: ast.Module) -> list[ast.ImportFrom | ast.Import]:
    """Imports run when the module is imported (not those under ``if TYPE_CHECKING`` or inside functions)."""
    out: list[ast.ImportFrom | ast.Import] = []
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        elif isinstance(node, ast.If) and not is_type_checking(node):
            out += [n for n in node.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    return out


def all_imports(tree: ast.Module) -> list[ast.ImportFrom | ast.Import]:
    return [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]


def imported_modules(node: ast.ImportFrom | ast.Import) -> list[str]:
    """The project modules an import statement loads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.startswith("ads40tri")]
    base = node.module or ""
    if not base.startswith("ads40tri"):
        return []
    out = [base]
    out += [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]  # from pkg import module
    return out


def test_the_tree_shows_the_stages():
    present = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert present == set(STAGES) | {FRONT}, f"subpackages: {sorted(present)}"
    flat = {p.stem for p in PACKAGE.glob("*.py")}
    assert flat == TOP_LEVEL, f"modules outside the stages: {sorted(flat - TOP_LEVEL)}"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_is_small(name):
    lines = MODULES[name].read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_MODULE_LINES, f"{name} has {lines} lines (at most {MAX_MODULE_LINES})"


def test_no_import_cycles():
    graph = {}
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        deps = {m for node in top_level_imports(tree) for m in imported_modules(node)}
        graph[name] = {d for d in deps if d in MODULES and d != name and not name.startswith(d + ".")}
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycle = path[path.index(dep):] + [dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, path + [dep])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


# The order of the stages (rank): a module imports, when it is imported, only modules of its own or a
# lower rank. Data flow files -> model -> solve -> quality -> report; io reads files into the model's
# objects, so it stands above the model; the simulator and the studies use everything below them.
STAGE_RANK = {"errors": 0, "settings": 0, "geometry": 1, "model": 2, "io": 3, "solve": 4, "quality": 5,
              "report": 6, "simulation": 7, "studies": 8, "api": 9, "cli": 10, "ads40tri": 11}


def stage_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_stages_import_downwards_only():
    upward = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in top_level_imports(tree):
            for dep in imported_modules(node):
                if dep in MODULES and STAGE_RANK[stage_of(dep)] > STAGE_RANK[stage_of(name)]:
                    upward.append(f"{name} imports {dep}")
    assert not upward, "imports against the flow of the stages: " + "; ".join(sorted(set(upward)))


def subpackage(module: str) -> str:
    return module.rsplit(".", 1)[0]


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_of_another_module(name):
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    bad = []
    module_aliases = {}
    for node in all_imports(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ads40tri"):
            for alias in node.names:
                target = f"{node.module}.{alias.name}"
                if target in MODULES:
                    module_aliases[alias.asname or alias.name] = target
                    private_module = alias.name.startswith("_")
                    if private_module and subpackage(target) != subpackage(name):
                        bad.append(f"imports the private module {target}")
                elif alias.name.startswith("_") and not alias.name.endswith("__"):
                    bad.append(f"imports {alias.name} from {node.module}")
            leaf = (node.module or "").rsplit(".", 1)[-1]
            if leaf.startswith("_") and subpackage(node.module) != subpackage(name):
                bad.append(f"imports from the private module {node.module}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in module_aliases
                and node.attr.startswith("_")):
            bad.append(f"uses {module_aliases[node.value.id]}.{node.attr}")
    assert not bad, f"{name}: " + "; ".join(bad)


def test_no_module_global_caches():
    """Module-level mutable containers (lists, dicts, sets) that code fills at run time."""
    found = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and isinstance(node.value, (ast.List, ast.Dict, ast.Set)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                empty = not (getattr(node.value, "elts", None) or getattr(node.value, "keys", None))
                if empty:
                    found += [f"{name}.{t.id}" for t in targets if isinstance(t, ast.Name)]
    assert not found, f"empty module-level containers (caches?): {found}"


# public modules; a subpackage's __init__ only documents the subpackage
PUBLIC_MODULES = sorted(n for n in MODULES if not n.rsplit(".", 1)[-1].startswith("_")
                        and (MODULES[n].name != "__init__.py" or n == "ads40tri"))


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_public_module_declares_all(name):
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    declared = [n for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                and any(getattr(t, "id", None) == "__all__"
                        for t in (n.targets if isinstance(n, ast.Assign) else [n.target]))]
    assert declared, f"{name} has no __all__"


def test_public_api_resolves_and_is_lazy():
    import subprocess
    import sys

    code = ("import sys, ads40tri\n"
            "heavy = [m for m in ('gtsam', 'scipy', 'matplotlib', 'pyproj') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "missing = [n for n in ads40tri.__all__ if not hasattr(ads40tri, n)]\n"
            "assert not missing, missing\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
