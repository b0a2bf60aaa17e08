"""No import cycles among the project's modules (backend/, sim/): the layers import downwards only.

The graph is built with `ast` from every import statement: module-level imports (what runs when a
module is imported, and typing-only ones under `if TYPE_CHECKING`) must form no cycle at all;
imports inside functions are counted too (a function-level import can hide a cycle), held to a
ceiling of cycles that may only go down: 0 now.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("backend", "sim")
FUNCTION_LEVEL_CYCLE_CEILING = 0      # strongly connected components > 1 when function-level imports count too


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")}


def _resolve(name: str, known: set[str]) -> str | None:
    """The project module an import of `name` loads (a package's __init__ or the module), or None."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(mod: str, path: Path, known: set[str]) -> tuple[set[str], set[str]]:
    """(module-level imports, function-level imports) of one module, as project module names."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    top, inner = set(), set()

    def targets(node) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        base = node.module or ""
        if node.level:
            pkg = mod.split(".") if is_pkg else mod.split(".")[:-1]
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        # `from pkg import sub` imports the submodule pkg.sub when there is one
        return [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]

    def walk(node, in_function: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for t in targets(child):
                    r = _resolve(t, known)
                    if r and r != mod:
                        (inner if in_function else top).add(r)
            else:         # typing-only imports (if TYPE_CHECKING) count: a cycle of concepts is still a cycle
                walk(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    walk(tree, False)
    return top, inner


def graph(function_level: bool = False) -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    g = {}
    for m, p in mods.items():
        top, inner = _imports(m, p, known)
        g[m] = top | inner if function_level else top
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in sorted(g):
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in g:
                    continue
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_no_import_cycle_among_module_level_imports():
    found = cycles(graph())
    assert not found, "import cycles (module-level): " + "; ".join(" <-> ".join(c) for c in found)


def test_function_level_imports_close_no_more_cycles_than_the_ceiling():
    found = cycles(graph(function_level=True))
    assert len(found) <= FUNCTION_LEVEL_CYCLE_CEILING, \
        "import cycles through function-level imports: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


if __name__ == "__main__":
    for fl in (False, True):
        cs = cycles(graph(fl))
        print(f"{'with' if fl else 'without'} function-level imports: {len(cs)} cycle(s)")
        for c in cs:
            print("   ", " <-> ".join(c) if len(c) < 12 else f"{len(c)} modules: {', '.join(c[:12])}, ...")
