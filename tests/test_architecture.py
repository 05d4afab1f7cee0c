"""The packages' imports run one way: the command line above the packages, the engine below them.

    gfvla_cli  ->  gfvla_reproduce  ->  gfvla_conversion, lerobot_env_gfvla, lerobot_policy_gfvla, gfvla_viewer
               ->  gfvla_dataset  ->  gfvla_data

`gfvla_reproduce` (the paper's experiments) composes the packages below it; those packages know only themselves
and the engine, and the read-only dataset accessor `gfvla_dataset` (which knows only the engine).

Inside `gfvla_conversion` the same holds for its rooms, one subpackage per job (`ROOMS`, highest first): a module
imports its own room and the rooms below it, never one above; no module's imports lead back to itself.

Every import statement is read, including those inside functions (lazy imports are still dependencies).
"""

from __future__ import annotations

import ast
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> folder holding its sources
PACKAGES = {
    "gfvla_data": ROOT / "gfvla_data",
    "gfvla_dataset": ROOT / "gfvla_dataset",
    "gfvla_conversion": ROOT / "conversion" / "gfvla_conversion",
    "lerobot_env_gfvla": ROOT / "envs" / "lerobot_env_gfvla",
    "lerobot_policy_gfvla": ROOT / "policies" / "lerobot_policy_gfvla",
    "gfvla_viewer": ROOT / "gfvla_viewer",
    "gfvla_reproduce": ROOT / "gfvla_reproduce",
    "gfvla_cli": ROOT / "gfvla_cli",
}
ENGINE = "gfvla_data"
ACCESSOR = "gfvla_dataset"
CLI = "gfvla_cli"
EXPERIMENTS = "gfvla_reproduce"


def allowed(importer: str) -> set[str]:
    if importer == ENGINE:
        return {ENGINE}
    if importer == ACCESSOR:
        return {ACCESSOR, ENGINE}
    if importer == CLI:
        return set(PACKAGES)
    if importer == EXPERIMENTS:
        return set(PACKAGES) - {CLI}
    return {importer, ACCESSOR, ENGINE}


def imported_packages(path: Path) -> list[tuple[int, str]]:
    """(line, top-level gfvla package) for every import of one of our packages in a source file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found += [(node.lineno, n.split(".")[0]) for n in names if n.split(".")[0] in PACKAGES]
    return found


def upward_imports() -> list[str]:
    bad = []
    for package, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")) if folder.exists() else []:
            for line, target in imported_packages(path):
                if target not in allowed(package):
                    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                    bad.append(f"{shown}:{line} ({package}) imports {target}")
    return bad


def test_no_package_imports_upward_or_sideways():
    assert upward_imports() == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    fake = tmp_path / "gfvla_data"
    fake.mkdir()
    (fake / "leak.py").write_text("def f():\n    from gfvla_conversion.write.writer import something\n")
    monkeypatch.setitem(PACKAGES, "gfvla_data", fake)
    assert upward_imports() == [f"{fake}/leak.py:2 (gfvla_data) imports gfvla_conversion"]


# gfvla_conversion's rooms, highest first: a room imports only itself and the rooms after it. The modules
# directly in the package (the `gfvla` subcommands) are the door above them all.
CONVERSION = PACKAGES["gfvla_conversion"]
DOOR = ("__init__", "cli", "commands", "push_command")
ROOMS = ("hub", "run", "check", "write", "readers", "perception", "lerobot_changes", "common")


def module_name(path: Path, folder: Path, package: str) -> str:
    parts = list(path.relative_to(folder).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([package, *parts])


def imported_modules(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, module) for every import of a module of `package` in a source file; `from package.room import x`
    counts as `package.room.x` when x is a module, else `package.room`."""
    folder = PACKAGES[package]
    tree = ast.parse(path.read_text(), filename=str(path))
    typing_only = {
        id(n)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and _is_type_checking(block.test)
        for stmt in block.body
        for n in ast.walk(stmt)
    }  # names for annotations: no import at run time
    found = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == package]
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and node.module.split(".")[0] == package
        ):
            base = folder.joinpath(*node.module.split(".")[1:])
            for a in node.names:
                sub = base / a.name
                is_module = sub.with_suffix(".py").exists() or (sub / "__init__.py").exists()
                found.append((node.lineno, f"{node.module}.{a.name}" if is_module else node.module))
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def room_of(module: str) -> str:
    """The room of a gfvla_conversion module ("" for the door)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ROOMS else ""


def conversion_graph() -> dict[str, set[tuple[int, str]]]:
    graph: dict[str, set[tuple[int, str]]] = defaultdict(set)
    for path in sorted(CONVERSION.rglob("*.py")):
        graph[module_name(path, CONVERSION, "gfvla_conversion")] |= set(
            imported_modules(path, "gfvla_conversion")
        )
    return graph


def test_conversion_is_in_rooms_named_by_job():
    rooms = sorted(p.name for p in CONVERSION.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(ROOMS)
    assert sorted(p.stem for p in CONVERSION.glob("*.py")) == sorted(DOOR)
    for room in ROOMS:  # each room says what its job is
        assert ast.get_docstring(ast.parse((CONVERSION / room / "__init__.py").read_text())), room


def room_imports_upward(graph: dict[str, set[tuple[int, str]]]) -> list[str]:
    rank = {room: i for i, room in enumerate(ROOMS)}
    bad = []
    for module, targets in sorted(graph.items()):
        here = room_of(module)
        for line, target in sorted(targets):
            there = room_of(target)
            if there == here or not there and target == "gfvla_conversion" and module.count(".") == 1:
                continue
            if not there or (here and rank[there] < rank[here]):
                bad.append(f"{module}:{line} ({here or 'the door'}) imports {target}")
    return bad


def test_no_room_of_the_converters_imports_a_room_above_it():
    assert room_imports_upward(conversion_graph()) == []


def test_the_room_check_sees_an_import_back_up():
    graph = {
        "gfvla_conversion.common.schema": {(3, "gfvla_conversion.write.writer")},
        "gfvla_conversion.readers.demos": {(5, "gfvla_conversion.cli")},
        "gfvla_conversion.run.convert": {(7, "gfvla_conversion.readers.demos")},
    }
    assert room_imports_upward(graph) == [
        "gfvla_conversion.common.schema:3 (common) imports gfvla_conversion.write.writer",
        "gfvla_conversion.readers.demos:5 (readers) imports gfvla_conversion.cli",
    ]


def import_loops(graph: dict[str, set[tuple[int, str]]]) -> list[list[str]]:
    """Every loop of modules importing each other (one per strongly connected set of more than one module)."""
    edges = {m: sorted({t for _, t in ts if t in graph and t != m}) for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    loops = []

    def visit(m: str) -> None:  # Tarjan's strongly connected components
        index[m] = low[m] = len(index)
        stack.append(m)
        for t in edges[m]:
            if t not in index:
                visit(t)
                low[m] = min(low[m], low[t])
            elif t in stack:
                low[m] = min(low[m], index[t])
        if low[m] == index[m]:
            group = []
            while True:
                t = stack.pop()
                group.append(t)
                if t == m:
                    break
            if len(group) > 1:
                loops.append(sorted(group))

    for m in sorted(edges):
        if m not in index:
            visit(m)
    return loops


def package_graph(package: str) -> dict[str, set[tuple[int, str]]]:
    folder = PACKAGES[package]
    return {
        module_name(p, folder, package): set(imported_modules(p, package))
        for p in sorted(folder.rglob("*.py"))
    }


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_import_loop_inside_a_package(package):
    if not PACKAGES[package].exists():
        pytest.skip(f"{package} is not in this checkout")
    graph = package_graph(package)
    # a package's __init__ re-exporting its modules is no loop of theirs
    graph = {m: {(ln, t) for ln, t in ts if t != package} for m, ts in graph.items()}
    assert import_loops(graph) == []


def private_imports(folder: Path) -> list[str]:
    """`from <our package>.<module> import _name`: a module leaning on another's private helper."""
    bad = []
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if (
                isinstance(node, ast.ImportFrom)
                and node.level == 0
                and node.module
                and node.module.split(".")[0] in PACKAGES
            ):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(
                            f"{path.relative_to(folder.parent)}:{node.lineno} imports {node.module}.{a.name}"
                        )
    return bad


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_private_name_is_imported_across_modules(package):
    if not PACKAGES[package].exists():
        pytest.skip(f"{package} is not in this checkout")
    assert private_imports(PACKAGES[package]) == []


ENGINE_MODULES_NOT_ENGINE = ("synthetic", "plotting", "ablation")  # example data, figures, an experiment


def test_the_engine_package_holds_only_the_engine():
    assert [m for m in ENGINE_MODULES_NOT_ENGINE if (PACKAGES[ENGINE] / f"{m}.py").exists()] == []


def test_the_loop_check_sees_a_loop():
    graph = {"p.a": {(1, "p.b")}, "p.b": {(2, "p.c")}, "p.c": {(3, "p.a")}, "p.d": {(4, "p.a")}}
    assert import_loops(graph) == [["p.a", "p.b", "p.c"]]


@pytest.mark.parametrize("pyproject", ["envs/pyproject.toml", "policies/pyproject.toml"])
def test_plugins_declare_the_gfvla_distribution_they_import(pyproject):
    path = ROOT / pyproject
    if not path.exists():
        pytest.skip(f"{pyproject} is not in this checkout")
    deps = tomllib.loads(path.read_text())["project"]["dependencies"]
    assert any(d.split("[")[0].split("=")[0].split(">")[0].strip() == "gfvla" for d in deps), deps
