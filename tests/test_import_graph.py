"""Layering of the package: no import cycles among dnarod modules, no import of another module's private names.

The graph is read from the source with ``ast`` (imports inside functions count as much as those at the top),
so the check needs no build and sees imports that run only on some paths.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "python" / "dnarod"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE_ROOT.rglob("*.py"))}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """Absolute name of the module an ``ImportFrom`` reads from."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    # a package's own __init__ counts as level-1 home; a plain module's home is its parent
    keep = len(base) - node.level + (1 if is_package else 0)
    target = base[:keep]
    if node.module:
        target += node.module.split(".")
    return ".".join(target)


def import_edges() -> tuple[dict[str, set[str]], list[str]]:
    """Edges module -> dnarod module it imports, and the private-name imports found.

    ``from pkg import name`` where ``pkg.name`` is itself a module counts as an edge to that module.
    A private name is one with a leading underscore imported from *another* module; a module's private
    submodules (``dnarod._core``, ``dnarod._validate``) are allowed package-internal services, but a private
    *attribute* (``from dnarod.x import _helper``) is not, nor attribute access ``module._helper`` on an
    imported dnarod module.
    """
    modules = _modules()
    edges: dict[str, set[str]] = {m: set() for m in modules}
    private: list[str] = []
    for mod, path in modules.items():
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text(), filename=str(path))
        aliases: dict[str, str] = {}
        uses_core = False
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("dnarod"):
                        uses_core = uses_core or a.name in PRIVATE_SERVICES
                        edges[mod].add(_owning_module(a.name, modules))
                        aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else "dnarod"
            elif isinstance(node, ast.ImportFrom):
                src = _resolve(mod, is_pkg, node)
                if not src.startswith("dnarod"):
                    continue
                for a in node.names:
                    full = f"{src}.{a.name}"
                    if full in modules:
                        edges[mod].add(full)
                        aliases[a.asname or a.name] = full
                        continue
                    edges[mod].add(_owning_module(src, modules))
                    uses_core = uses_core or full in PRIVATE_SERVICES
                    if _is_private(a.name) and full not in PRIVATE_SERVICES:
                        private.append(f"{mod}: from {src} import {a.name}")
        owned = _private_names_defined(tree)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and _is_private(node.attr)):
                continue
            if isinstance(node.value, ast.Name) and node.value.id in aliases:
                target = aliases[node.value.id]
                if f"{target}.{node.attr}" in modules or f"{target}.{node.attr}" in PRIVATE_SERVICES:
                    continue  # a private submodule used as a service
                private.append(f"{mod}: {target}.{node.attr}")
            elif (not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))
                  and node.attr not in owned):
                # an object's private member that this module neither defines nor assigns: it belongs to
                # another module's class (e.g. ``model._kernel_args()`` on an imported model)
                private.append(f"{mod}:{node.lineno}: {ast.unparse(node)}")
        if mod.startswith("dnarod.cli") and uses_core:
            private.append(f"{mod}: the CLI imports the Rust extension dnarod._core")
        edges[mod].discard(mod)
    return edges, private


#: private submodules that are package-internal services, importable by any layer except the CLI
PRIVATE_SERVICES = {"dnarod._core"}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _private_names_defined(tree: ast.AST) -> set[str]:
    """Private names a module defines: functions, classes, and attributes it assigns on any object."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and _is_private(node.name):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and _is_private(node.attr):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and _is_private(node.id):
            names.add(node.id)
    return names


def _owning_module(name: str, modules: dict[str, Path]) -> str:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name


def _package_of(mod: str, modules: dict[str, Path]) -> bool:
    return modules[mod].name == "__init__.py"


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each a cycle to report.

    A package's ``__init__`` re-exporting its own submodules, and those submodules importing siblings, is not
    a cycle: edges from a package to its own submodules are dropped, because importing ``pkg.sub`` always
    runs ``pkg/__init__`` first and that is Python's package mechanism, not a layering choice.
    """
    graph = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in edges.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_checker_sees_a_cycle_and_a_private_import():
    """The checker itself must be able to fail."""
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"p": {"p.x"}, "p.x": {"p"}}) == []
    node = ast.parse("from ..x import _helper").body[0]
    assert _resolve("dnarod.a.b", False, node) == "dnarod.x"
    assert _resolve("dnarod.a", True, ast.parse("from .b import c").body[0]) == "dnarod.a.b"


def test_no_import_cycles():
    edges, _ = import_edges()
    cycles = find_cycles(edges)
    assert not cycles, "import cycles among dnarod modules: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_private_names_of_other_modules():
    _, private = import_edges()
    assert not private, "private names used across modules:\n" + "\n".join(private)


def room_of(module: str) -> str:
    """The room a module lives in: ``dnarod.rod.model`` -> ``dnarod.rod``; top-level modules are rooms."""
    return ".".join(module.split(".")[:2])


def test_rooms_import_in_one_direction():
    """Rooms (top-level modules and subpackages) form a layered graph: no two rooms import each other."""
    edges, _ = import_edges()
    rooms: dict[str, set[str]] = {}
    for m, ts in edges.items():
        for t in ts:
            a, b = room_of(m), room_of(t)
            if a != b and b != "dnarod":
                rooms.setdefault(a, set()).add(b)
    cycles = find_cycles(rooms)
    assert not cycles, "rooms importing each other: " + "; ".join(" <-> ".join(c) for c in cycles)
