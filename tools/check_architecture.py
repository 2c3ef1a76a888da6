"""Architecture checks that import-linter's contracts do not cover (run by ``make lint``).

1. No import cycle between any two modules of the package (Tarjan's strongly connected
   components on grimp's import graph, TYPE_CHECKING imports included).
2. No module imports another module's ``_private`` name (shared code gets a public name in
   the module that owns it).

Exit status 1 with one line per violation, 0 when clean.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import grimp

PACKAGE = "contact_residuals"


def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components with more than one module (iterative Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    cycles: list[list[str]] = []
    counter = 0
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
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
                    nxt = sorted(graph.find_modules_directly_imported_by(child))
                    work.append((child, iter(nxt)))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    cycles.append(sorted(comp))
    return cycles


def _is_package_parent_edge(importer: str, imported: str) -> bool:
    # ``a.b.c`` importing from ``a.b`` runs ``a/b/__init__.py`` first: an edge every
    # package's re-export creates with its own modules, not a design cycle
    return importer.startswith(imported + ".")


def private_imports(root: Path) -> list[str]:
    """``from contact_residuals.x import _name`` anywhere in the package."""
    found = []
    for path in sorted((root / PACKAGE).rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.split(".")[0] != PACKAGE:
                    continue
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        rel = path.relative_to(root)
                        found.append(f"{rel}:{node.lineno}: imports {node.module}.{alias.name}")
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names]
                mod = getattr(node, "module", None) or ""
                for name in [mod, *names]:
                    parts = name.split(".")
                    if parts[0] == PACKAGE and any(p.startswith("_") for p in parts[1:]):
                        rel = path.relative_to(root)
                        found.append(f"{rel}:{node.lineno}: imports private module {name}")
    return found


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    graph = grimp.build_graph(PACKAGE, cache_dir=None)
    for importer in list(graph.modules):
        for imported in list(graph.find_modules_directly_imported_by(importer)):
            if _is_package_parent_edge(importer, imported):
                graph.remove_import(importer=importer, imported=imported)
    problems = [f"import cycle: {' <-> '.join(c)}" for c in import_cycles(graph)]
    problems += private_imports(root)
    for p in problems:
        print(p)
    if problems:
        return 1
    print(f"architecture: {len(graph.modules)} modules, no import cycle, no private import")
    return 0


if __name__ == "__main__":
    sys.exit(main())
