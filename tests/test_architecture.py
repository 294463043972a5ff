"""The import graph between snn_cl's rooms points only downward (the layering in snn_cl/__init__.py).

Read from the source with ``ast`` (nothing is imported): every ``import`` / ``from ... import`` of
``snn_cl`` anywhere in a module (function-level imports included, they are arrows too) and every
``importlib.import_module("snn_cl...")`` with a constant name.  A room is the first name below
``snn_cl`` (``snn_cl.data.sequence`` -> ``data``; ``snn_cl/boxes.py`` -> ``boxes``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "snn_cl"

#: the declared order, lowest first; a room may import only rooms of a strictly lower tier (and itself).
#: Keep in sync with the docstring of snn_cl/__init__.py.
TIERS = (
    (
        "_atomic",
        "_lazy",
        "_locks",
        "_optional",
        "_stored",
        "_validation",
        "_version",
        "boxes",
        "runtime",
    ),  # infrastructure, imports nothing of snn_cl
    ("assets",),  # finding and fetching the real files (writes them atomically)
    ("events",),
    ("data",),
    ("nn",),
    ("labels",),  # label maps live on nn's patch grid; labelling reads data's Sequence
    ("eval",),
    ("baselines",),  # the offline CNN baselines (events for DVS frames, eval for their maps)
    ("learn",),  # the continual learner and the protocol, which also runs the baselines
    ("pipeline",),  # data + labels composed: labelled sequences of every data kind
    ("config",),  # the main job's structured config: the schema of configs/, bound to the library's tables
    ("app",),  # the main job's config checked and run
    ("cli",),  # every command
    ("__main__", "__init__"),  # python -m snn_cl; the package root, which only re-exports lazily
)
TIER = {room: level for level, rooms in enumerate(TIERS) for room in rooms}


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _room(module: str, path: Path) -> str:
    parts = module.split(".")
    if len(parts) > 1:
        return parts[1]
    return path.stem  # snn_cl/__init__.py itself


def _imported_modules(tree: ast.AST, module: str, is_package: bool) -> list[tuple[str, int]]:
    """``(absolute module name, line)`` of every snn_cl import in ``tree``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package (the module itself for an __init__)
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # "from snn_cl import data" imports the room data, not the package root
            if target == "snn_cl":
                found += [(f"snn_cl.{alias.name}", node.lineno) for alias in node.names]
            else:
                found.append((target, node.lineno))
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.args[0].value, node.lineno))
    return [(name, line) for name, line in found if name == "snn_cl" or name.startswith("snn_cl.")]


def room_graph(root: Path = PACKAGE) -> dict[str, dict[str, list[str]]]:
    """``{room: {imported room: ["file:line", ...]}}`` for the package at ``root``."""
    graph: dict[str, dict[str, list[str]]] = {}
    for path in sorted(root.rglob("*.py")):
        module = _module_name(path, root)
        source = _room(module, path)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for name, line in _imported_modules(tree, module, path.name == "__init__.py"):
            parts = name.split(".")
            target = parts[1] if len(parts) > 1 else "__init__"
            if target != source:
                where = f"{path.relative_to(root.parent)}:{line}"
                graph.setdefault(source, {}).setdefault(target, []).append(where)
    return graph


def layering_violations(graph) -> list[str]:
    """Arrows against the declared order, and rooms the order does not name."""
    problems = []
    for source, targets in sorted(graph.items()):
        for target, where in sorted(targets.items()):
            unknown = [room for room in (source, target) if room not in TIER]
            if unknown:
                problems.append(f"{source} -> {target}: room(s) {unknown} not in the declared order ({where[0]})")
            elif TIER[target] >= TIER[source]:
                problems.append(
                    f"{source} -> {target} points up or sideways in the declared order "
                    f"(tier {TIER[source]} -> {TIER[target]}): {', '.join(where)}"
                )
    return problems


def cycles(graph) -> list[list[str]]:
    """Every circle of rooms (one per strongly connected component with more than one room)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(room):
        index[room] = low[room] = len(index)
        stack.append(room)
        on_stack.add(room)
        for target in graph.get(room, {}):
            if target not in index:
                visit(target)
                low[room] = min(low[room], low[target])
            elif target in on_stack:
                low[room] = min(low[room], index[target])
        if low[room] == index[room]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == room:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for room in sorted(graph):
        if room not in index:
            visit(room)
    return found


def test_rooms_form_no_circle():
    assert cycles(room_graph()) == []


def test_every_arrow_points_down_the_declared_order():
    assert layering_violations(room_graph()) == []


def test_every_room_is_in_the_declared_order():
    rooms = {
        p.stem if p.is_file() else p.name
        for p in PACKAGE.iterdir()
        if (p.suffix == ".py") or (p.is_dir() and (p / "__init__.py").is_file())
    }
    assert rooms <= set(TIER), sorted(rooms - set(TIER))


def test_data_imports_nothing_of_labels_or_above():
    reached = set(room_graph().get("data", {}))
    assert not reached & {"labels", "eval", "learn", "pipeline", "app", "cli"}, reached


@pytest.mark.parametrize(
    "planted,expected",
    [
        ("from snn_cl.labels.labelling import label_sequence\n", "data -> labels points up"),
        ("def _later():\n    from snn_cl.pipeline import load_vtest_drone\n", "data -> pipeline points up"),
        ("import importlib\nimportlib.import_module('snn_cl.app')\n", "data -> app points up"),
    ],
)
def test_a_planted_upward_import_is_caught(tmp_path, planted, expected):
    import shutil

    copy = tmp_path / "snn_cl"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with open(copy / "data" / "sequence.py", "a", encoding="utf-8") as handle:
        handle.write("\n" + planted)
    problems = layering_violations(room_graph(copy))
    assert any(expected in p and "snn_cl/data/sequence.py" in p for p in problems), problems


def test_a_planted_circle_is_caught(tmp_path):
    import shutil

    copy = tmp_path / "snn_cl"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with open(copy / "events" / "types.py", "a", encoding="utf-8") as handle:
        handle.write("\nfrom ..data import sequence  # relative, and upward: events <-> data\n")
    assert ["data", "events"] in cycles(room_graph(copy))


def module_graph(root: Path = PACKAGE) -> dict[str, dict[str, list[str]]]:
    """``{module: {imported module: ["file:line", ...]}}`` inside the package at ``root``: every import
    (function-level and ``TYPE_CHECKING`` ones included: a type-only import is an arrow too), ``from
    . import name`` read as the submodule ``name`` when there is one, else the package."""
    paths = {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    graph: dict[str, dict[str, list[str]]] = {}
    for module, path in paths.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        targets = []
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)] if node.level else []
                package = ".".join(base + ([node.module] if node.module else []))
                for alias in node.names:
                    sub = f"{package}.{alias.name}"
                    targets.append((sub if sub in paths else package, node.lineno))
            elif isinstance(node, ast.Import):
                targets += [(alias.name, node.lineno) for alias in node.names]
        for target, line in targets:
            while target not in paths and "." in target:
                target = target.rsplit(".", 1)[0]
            if target in paths and target != module:
                graph.setdefault(module, {}).setdefault(target, []).append(f"{path.relative_to(root.parent)}:{line}")
    return graph


def test_modules_form_no_circle():
    # inside a room too: a circle of modules (a type-only import included) is one unit that reads as two
    assert cycles(module_graph()) == []


def test_a_planted_module_circle_is_caught(tmp_path):
    import shutil

    copy = tmp_path / "snn_cl"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with open(copy / "learn" / "export.py", "a", encoding="utf-8") as handle:
        handle.write("\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .protocol import run_protocol\n")
    found = cycles(module_graph(copy))
    assert any({"snn_cl.learn.export", "snn_cl.learn.protocol"} <= set(circle) for circle in found), found
