"""The import rule of the project's packages, read from the installed sources.

Layers, bottom to top: ``description`` (robot files, formats, plans, register map) imports no
project package; ``hdl`` imports only ``description``; ``reference`` (float kinematics and
cascade) and ``plant`` import only ``description``; ``firmware_model`` (the Nios side)
imports ``description`` and ``reference``, and reaches the IC through the register-map
description only; ``cosim`` sits on top and nothing imports it; ``verification`` (cocotb
components for testbenches of the generated Verilog) is a top layer beside it that imports
only ``description``; ``formal`` (property wrappers and proofs of the gateware) imports
``description`` and ``hdl``, and ``cosim`` runs it for ``motion-ic prove``; ``controllers``
(the SCARA seeds' float controllers) imports ``description``, ``reference`` and ``plant``
(a computed-torque law carries its own model of the arm), and ``cosim`` runs its studies. No two modules import each other, directly or around a loop, counting
imports inside functions too.
"""

import ast
import importlib.util
from pathlib import Path

import pytest


PACKAGES = ("description", "hdl", "reference", "plant", "firmware_model", "cosim",
            "verification", "controllers")

#: What each package may import of the project (besides itself).
ALLOWED = {
    "description": set(),
    "hdl": {"description"},
    "reference": {"description"},
    "plant": {"description"},
    "firmware_model": {"description", "reference"},
    "cosim": {"description", "hdl", "reference", "plant", "firmware_model", "formal",
              "controllers"},
    "verification": {"description"},
    "formal": {"description", "hdl"},
    "controllers": {"description", "reference", "plant"},
}


def _package_dir(name):
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.submodule_search_locations, f"package {name} not found"
    return Path(next(iter(spec.submodule_search_locations)))


def _module_name(package, root, path):
    parts = [package, *path.relative_to(root).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(module, path, modules):
    """Project modules that ``module`` (the file ``path``) imports, anywhere in the file."""
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[:len(base) - node.level + (1 if is_package else 0)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module
            # ``from pkg import mod`` imports the module pkg.mod when there is one.
            names = [f"{prefix}.{alias.name}" if f"{prefix}.{alias.name}" in modules
                     else prefix for alias in node.names]
        else:
            continue
        for name in names:
            # The deepest project module the name lies in.
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
    return found


def import_graph():
    """``{module: set of project modules it imports}`` over every project package."""
    files = {}
    for package in PACKAGES:
        root = _package_dir(package)
        for path in sorted(root.rglob("*.py")):
            files[_module_name(package, root, path)] = path
    return {module: _imports(module, path, files) for module, path in files.items()}


def _cycles(graph):
    """Every strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_graph_covers_every_package(graph):
    assert {module.partition(".")[0] for module in graph} == set(PACKAGES)
    # The reader sees relative and function-level imports: known edges are there.
    assert "description.fixed" in graph["hdl.fixed"]
    assert "description.regmap" in graph["firmware_model.driver"]
    assert "hdl.models.loops" in graph["hdl.models.axis"]


def test_no_module_imports_itself_around_a_loop(graph):
    assert _cycles(graph) == []


def test_no_package_imports_upward(graph):
    upward = sorted(
        f"{module} imports {target}"
        for module, targets in graph.items()
        for target in targets
        if (src := module.partition(".")[0]) != (dst := target.partition(".")[0])
        and dst not in ALLOWED[src])
    assert upward == []


def test_the_firmware_and_the_references_need_no_amaranth():
    """The Nios side, the float references and the testbench library import no gateware,
    so no Amaranth."""
    for package in ("description", "reference", "firmware_model", "plant", "verification",
                    "controllers"):
        for path in _package_dir(package).rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    roots = [alias.name.partition(".")[0] for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    roots = [node.module.partition(".")[0]]
                else:
                    continue
                # description.fixed builds an Amaranth shape on request only, inside
                # QFormat.shape: the one function-level import allowed.
                if "amaranth" in roots and not (path.name == "fixed.py"
                                                and package == "description"):
                    pytest.fail(f"{path}: imports amaranth")


def test_the_checks_catch_a_cycle_and_an_upward_import():
    graph = {"hdl.a": {"hdl.b"}, "hdl.b": {"hdl.c"}, "hdl.c": {"hdl.a"}, "cosim.x": set()}
    assert _cycles(graph) == [["hdl.a", "hdl.b", "hdl.c"]]
    assert "cosim" not in ALLOWED["hdl"] and "hdl" not in ALLOWED["plant"]
    assert ALLOWED["description"] == set()
