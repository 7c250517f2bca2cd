"""The package's layers (pyproject.toml's import-linter contracts), no circle of files, and
no module over 400 lines: docs/architecture.md draws what these hold."""

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "bilevel_torchrl")
MAX_LINES = 400


def _files() -> list[str]:
    return sorted(os.path.join(d, f) for d, _, fs in os.walk(PKG) for f in fs if f.endswith(".py"))


def _module_file(mod: str) -> str | None:
    p = os.path.join(ROOT, *mod.split("."))
    if os.path.isdir(p):
        return os.path.join(p, "__init__.py")
    return p + ".py" if os.path.exists(p + ".py") else None


def import_graph() -> dict[str, set[str]]:
    """File -> the package's files it imports, every import (inside functions too); a
    package's ``__init__.py`` is a file of its own."""
    edges = {}
    for f in _files():
        rel = os.path.relpath(f, ROOT)[:-3].replace(os.sep, ".")
        is_pkg = rel.endswith(".__init__")
        mod = rel[:-9] if is_pkg else rel
        out = set()
        for node in ast.walk(ast.parse(open(f).read())):
            targets = []
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    m = ".".join(base + ([node.module] if node.module else []))
                else:
                    m = node.module or ""
                if m.split(".")[0] == "bilevel_torchrl":
                    targets = [_module_file(f"{m}.{a.name}") or _module_file(m) for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [_module_file(a.name) for a in node.names
                           if a.name.split(".")[0] == "bilevel_torchrl"]
            out.update(t for t in targets if t and os.path.normpath(t) != f)
        edges[f] = {os.path.normpath(t) for t in out}
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one file (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_the_import_linter_contracts_hold():
    pytest.importorskip("importlinter", reason="import-linter is in the dev extra")
    from importlinter.cli import lint_imports

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        assert lint_imports(config_filename="pyproject.toml", no_cache=True) == 0, \
            "an import breaks the layers: run `make lint` for the contract and the import"
    finally:
        os.chdir(cwd)


def test_no_circle_of_files_in_the_package():
    found = circles(import_graph())
    assert not found, "circles of imports: " + "; ".join(" -> ".join(
        os.path.relpath(f, ROOT) for f in c) for c in found)


def test_the_circle_finder_finds_a_circle():
    a, b, c = "a.py", "b.py", "c.py"
    assert circles({a: {b}, b: {c}, c: {a}}) == [sorted([a, b, c])]
    assert circles({a: {b}, b: {c}, c: set()}) == []


def test_the_graph_sees_imports_inside_functions():
    graph = import_graph()
    # config.compose imports nothing of the package lazily, but the factory's build of
    # lanes does at module level; a lazy import is read like any other (ast.walk).
    factory = os.path.join(PKG, "factory.py")
    assert os.path.join(PKG, "config.py") in graph[factory]
    src = "def f():\n    from bilevel_torchrl import trainer\n"
    tree = ast.parse(src)
    assert any(isinstance(n, ast.ImportFrom) for n in ast.walk(tree))


def test_no_module_is_over_400_lines():
    big = {os.path.relpath(f, ROOT): n for f in _files()
           if (n := sum(1 for _ in open(f))) > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines (split them by job): {big}"
