"""The packages' import graph, read from the source (ast; nothing is imported or run).

Every import counts, also those inside functions and under ``TYPE_CHECKING``: they are
dependencies all the same, only deferred.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def modules(package: str) -> dict[str, Path]:
    """Every module of ``package`` by dotted name (a package by its own name, for its __init__)."""
    out = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imported_names(path: Path) -> set[str]:
    """Dotted names ``path`` imports: ``import a.b`` gives a.b, ``from a.b import c`` a.b.c (c may be
    a module or a name in a.b: :func:`import_graph` keeps the longest prefix that is a module).
    The code base has no relative imports."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0 and node.module, f"{path}: relative import"
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return names


def import_graph(package: str) -> dict[str, set[str]]:
    """Module -> the modules of ``package`` it imports (the one each name lives in).

    Importing ``a.b`` also runs ``a/__init__``; that edge is left out, as Python's import system
    handles it (else every package with a re-exporting ``__init__`` would be a circle)."""
    mods = modules(package)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        graph[name] = set()
        for target in imported_names(path):
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name:
                graph[name].add(target)
    return graph


def subpackage(module: str) -> str:
    """``mass_fleet.world.truth`` -> ``world``; top-level modules (``cli``, ``errors``) stand alone."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def subpackage_graph(package: str) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for module, targets in import_graph(package).items():
        out.setdefault(subpackage(module), set()).update(
            subpackage(t) for t in targets if subpackage(t) != subpackage(module))
    return out


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as err:
        return list(err.args[1])
    return None


def test_that_the_reader_sees_the_imports_it_should() -> None:
    # given the real tree; then known edges are found (a reader that finds nothing passes the rest)
    graph = subpackage_graph("mass_fleet")
    assert {"comms", "mavlink", "world"} <= graph["agent"]
    assert "comms" in graph["world"] and "comms" in graph["launch"]


@pytest.mark.parametrize("layer", ["world", "launch"])
def test_that_the_world_and_the_launcher_do_not_import_the_companion(layer: str) -> None:
    # world/ and launch/ read the bus's vocabulary from comms/, never from agent/
    offenders = sorted(m for m, targets in import_graph("mass_fleet").items()
                       if subpackage(m) == layer and any(subpackage(t) == "agent" for t in targets))
    assert offenders == []


def test_that_no_two_subpackages_import_each_other_even_through_others() -> None:
    assert cycle(subpackage_graph("mass_fleet")) is None


@pytest.mark.parametrize("package", ["mass_fleet", "sim_vehicles"])
def test_that_no_module_is_in_an_import_circle(package: str) -> None:
    assert cycle(import_graph(package)) is None


def test_that_the_reader_sees_imports_under_type_checking() -> None:
    # given the control ops, which import Connection only under TYPE_CHECKING
    graph = import_graph("sim_vehicles")
    # then the deferred import is an edge like any other
    assert "sim_vehicles.control" in graph["sim_vehicles.control_ops"]


def test_that_sim_vehicles_never_imports_mass_fleet() -> None:
    # the MAVLink wire is the only contract between the vehicle stub and the companions
    offenders = sorted(str(path.relative_to(ROOT)) for path in modules("sim_vehicles").values()
                       if any(name.split(".")[0] == "mass_fleet" for name in imported_names(path)))
    assert offenders == []


EXTRA_LIBRARIES = {"matplotlib", "PIL", "rich", "mcap", "pyulog"}
"""The report extra's libraries (mass_fleet/extras.py): never imported on the companion's way."""


def _runs_at_import(tree: ast.Module) -> list[ast.stmt]:
    """The statements a module runs when imported: its body and the if/try blocks in it, without
    functions and ``if TYPE_CHECKING:`` blocks."""
    out, todo = [], list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If):
            if not (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"):
                todo += node.body + node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body]
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
    return out


def _names(statements: list[ast.stmt]) -> set[str]:
    names = set()
    for node in statements:
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names |= {node.module, *(f"{node.module}.{alias.name}" for alias in node.names)}
    return names


def import_time_closure(roots: set[str]) -> tuple[set[str], set[str]]:
    """(mass_fleet modules, other top-level packages) that importing ``roots`` runs the imports of."""
    mods = modules("mass_fleet")
    seen: set[str] = set()
    outside: set[str] = set()
    todo = list(roots)
    while todo:
        name = todo.pop()
        while name and name not in mods:
            name = name.rpartition(".")[0]
        if not name or name in seen:
            continue
        seen.add(name)
        parent = name.rpartition(".")[0]
        todo += [parent] if parent else []  # importing a.b runs a/__init__ first
        for target in _names(_runs_at_import(ast.parse(mods[name].read_text()))):
            if target.split(".")[0] == "mass_fleet":
                todo.append(target)
            else:
                outside.add(target.split(".")[0])
    return seen, outside


def command_imports(command: str) -> set[str]:
    """What the body of cli.py's ``command`` imports (the commands import their work lazily)."""
    tree = ast.parse((ROOT / "mass_fleet" / "cli.py").read_text())
    body = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == command)
    return {n for n in _names([s for s in ast.walk(body) if isinstance(s, (ast.Import, ast.ImportFrom))])}


@pytest.mark.parametrize(("command", "layer"), [("agent", "mass_fleet.agent.node"), ("world", "mass_fleet.world.conductor"),
                                              ("router", "mass_fleet.comms.zenoh_config"),
                                              ("up", "mass_fleet.launch.supervisor")])
def test_that_the_fleets_commands_import_no_extra_at_import_time(command: str, layer: str) -> None:
    # given what the command imports; when following every import run at import time
    reached, outside = import_time_closure(command_imports(command) | {"mass_fleet.cli"})
    # then the reader found the command's layer, and no report-extra library is among what it loads
    assert layer in reached and "click" in outside
    assert outside & EXTRA_LIBRARIES == set()


def test_that_the_closure_reader_finds_an_extra_where_one_is_imported() -> None:
    # the plots import matplotlib and pillow at import time: a reader that misses them proves nothing
    assert {"matplotlib", "PIL"} <= import_time_closure({"mass_fleet.report.plots"})[1]
