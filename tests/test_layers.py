"""The layer contract, read from the source (every import statement, also inside functions, plus
``importlib.import_module("...")`` / ``__import__("...")`` string literals, ``"module:attr"`` entry-point
strings such as gymnasium's ``entry_point``, and any string that is exactly a module's dotted name):

    perception  <  ssl_blackout_env  <  policies  <  hardware  <  ssl_blackout (the command line)

A layer imports only layers below it; in hardware only the simulator peer (``hardware/sim_peer.py``)
imports the simulator; and no two modules import each other, directly or around a longer loop."""

from __future__ import annotations

import ast
import re
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("perception", "ssl_blackout_env", "policies", "hardware", "ssl_blackout")
"""Bottom to top."""
SIM_PEER = "hardware.sim_peer"
ENTRY_POINT = re.compile(r"^(%s)(\.\w+)*:\w+$" % "|".join(LAYERS))


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the layers."""
    out = {}
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imported_names(source: str, module: str, is_package: bool, known: set[str]) -> set[str]:
    """Every project-internal module that ``source`` (the module ``module``) imports, resolved to the
    longest known module name (``from perception import observation`` -> ``perception.observation``)."""
    names: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                names.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                names.add(node.args[0].value)
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if ENTRY_POINT.match(node.value):
                names.add(node.value.partition(":")[0])
            elif node.value in known:  # a module named by a string, for a dynamic import elsewhere
                names.add(node.value)
    resolved = set()
    for name in names:
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            candidate = ".".join(parts[:k])
            if candidate in known:
                resolved.add(candidate)
                break
    resolved.discard(module)
    return resolved


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    known = set(files)
    return {m: imported_names(p.read_text(encoding="utf-8"), m, p.name == "__init__.py", known)
            for m, p in files.items()}


GRAPH = import_graph()


def layer_of(module: str) -> str:
    return module.split(".")[0]


def test_the_walk_finds_every_kind_of_import():
    src = '''
import perception.camera
from perception import observation, field as f
from . import sibling
def later():
    from ssl_blackout_env.onboard import OnboardRenderer
    import importlib
    importlib.import_module("policies.scripted")
    __import__("hardware.links")
ENTRY = "ssl_blackout_env.env:SSLBlackoutEnv"
LATER = ("policies.cli", "not a module")
'''
    known = {"perception", "perception.camera", "perception.observation", "perception.field", "ssl_blackout_env",
             "ssl_blackout_env.onboard", "ssl_blackout_env.env", "policies.scripted", "hardware.links",
             "hardware.sibling", "hardware.me", "policies.cli"}
    assert imported_names(src, "hardware.me", False, known) == {
        "perception.camera", "perception.observation", "perception.field", "hardware.sibling",
        "ssl_blackout_env.onboard", "policies.scripted", "hardware.links", "ssl_blackout_env.env", "policies.cli"}
    assert len(GRAPH) > 50 and "perception.observation" in GRAPH["perception.onboard_step"]


def test_each_layer_imports_only_layers_below_it():
    wrong = []
    for module, imports in sorted(GRAPH.items()):
        rank = LAYERS.index(layer_of(module))
        for name in sorted(imports):
            if LAYERS.index(layer_of(name)) > rank:
                wrong.append(f"{module} imports {name}")
    assert not wrong, "imports of a higher layer:\n" + "\n".join(wrong)


def test_in_hardware_only_the_simulator_peer_imports_the_simulator():
    wrong = [f"{m} imports {n}" for m, imports in sorted(GRAPH.items()) if layer_of(m) == "hardware" and m != SIM_PEER
             for n in sorted(imports) if layer_of(n) == "ssl_blackout_env"]
    assert not wrong, "\n".join(wrong)


def strongly_connected_components(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm (iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    component.append(m)
                    if m == node:
                        break
                out.append(sorted(component))
    return out


def test_cycle_finder_finds_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"d"}}
    assert sorted(c for c in strongly_connected_components(graph) if len(c) > 1) == [["a", "b", "c"]]


def test_no_import_cycles():
    cycles = [c for c in strongly_connected_components(GRAPH) if len(c) > 1]
    assert not cycles, "modules that import each other: " + "; ".join(" <-> ".join(c) for c in cycles)
