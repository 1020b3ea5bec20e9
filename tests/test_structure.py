"""The package's structure: no import cycle between its modules, lazy imports inside functions
included (a cycle makes the import order decide what a module sees)."""

import ast
from pathlib import Path

import fluidbed_jax

PACKAGE = Path(fluidbed_jax.__file__).parent


def _modules():
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = ["fluidbed_jax", *p.relative_to(PACKAGE).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name, path, modules):
    """Modules of the package that ``name`` imports anywhere in its source."""
    pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(pkg[: len(pkg) - node.level + 1] + ([node.module] if node.module else [])) if node.level else node.module
            for a in node.names:  # `from pkg import module` imports the module, `from mod import x` the module
                found.add(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base)
    return {m for m in found if m in modules and m != name}


def _cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while not comp or comp[-1] != v:
                comp.append(stack.pop())
                on.discard(comp[-1])
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    modules = _modules()
    graph = {m: _imports(m, p, modules) for m, p in modules.items()}
    assert "fluidbed_jax.ib.host" in graph["fluidbed_jax.ib.transfer"]  # the scan sees imports
    assert _cycles(graph) == []


def _function_lengths(source: str):
    """``(name, line, own lines, lines with nested functions)`` of every function in ``source``; a
    function's own lines are its span less the spans of the functions defined directly inside it."""
    out = []

    def visit(node, inside):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                span = child.end_lineno - child.lineno + 1
                nested = []
                visit(child, nested)
                out.append((child.name, child.lineno, span - sum(nested), span))
                inside.append(span)
            else:
                visit(child, inside)

    visit(ast.parse(source), [])
    return out


def test_the_length_count_subtracts_nested_functions():
    src = "def f():\n    x = 1\n    def g():\n        y = 2\n        return y\n    return g\n"
    assert sorted(_function_lengths(src)) == [("f", 1, 3, 6), ("g", 3, 3, 3)]


def test_no_function_over_90_lines_of_its_own():
    """No package function is over 90 lines of its own, or 150 with the functions inside it."""
    long = [f"{p.relative_to(PACKAGE)}:{line} {name} ({own} own, {span} in all)"
            for p in sorted(PACKAGE.rglob("*.py")) for name, line, own, span in _function_lengths(p.read_text())
            if own > 90 or span > 150]
    assert long == []


def test_the_config_imports_no_physics():
    """``config.py`` reads only the bottom floor: the grid's boundary kinds and the tables of kernels,
    closures and the calibrated retraction (``fluidbed_jax.tables``), which import nothing of the
    package. The models own the checks that need physics (closures, the IB's resolution)."""
    modules = _modules()
    graph = {m: _imports(m, p, modules) for m, p in modules.items()}
    assert graph["fluidbed_jax.config"] == {"fluidbed_jax.grid", "fluidbed_jax.tables"}
    assert graph["fluidbed_jax.tables"] == set() and graph["fluidbed_jax.grid"] == set()
    assert "fluidbed_jax.tables" in graph["fluidbed_jax.ib.kernels"] and "fluidbed_jax.tables" in graph["fluidbed_jax.closures.drag"]
