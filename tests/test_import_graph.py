"""The package's module-level imports form no circle.

The graph is built from the source with ``ast``: every ``import``/``from ... import`` that
runs when a module is imported (module body, ``if``/``try`` blocks at module level; not
function bodies, not ``if TYPE_CHECKING:``) is an edge from the importing module to the gkpca
module it names (``from . import x`` names ``gkpca.x`` when that is a module). A module that
imports its own package's ``__init__`` is not counted (a package runs its ``__init__`` first).
"""

from __future__ import annotations

import ast
import importlib.util
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1] / "python" / "gkpca"


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _top_level_imports(body: list[ast.stmt]) -> list[ast.Import | ast.ImportFrom]:
    """Import statements run at import time (not inside functions, classes' methods or
    ``if TYPE_CHECKING:``)."""
    out: list[ast.Import | ast.ImportFrom] = []
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                out += _top_level_imports(node.body)
            out += _top_level_imports(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody):
                out += _top_level_imports(block)
            for handler in node.handlers:
                out += _top_level_imports(handler.body)
        elif isinstance(node, (ast.With, ast.ClassDef)):
            out += _top_level_imports(node.body)
    return out


def import_graph(
    root: Path,
    collect: Callable[[list[ast.stmt]], list[ast.Import | ast.ImportFrom]] | None = None,
) -> dict[str, set[str]]:
    """Module name -> the package's modules it imports (at module level, or what ``collect``
    returns)."""
    collect = collect or _top_level_imports
    files = {_module_name(p, root): p for p in root.rglob("*.py")}
    packages = {name for name, p in files.items() if p.name == "__init__.py"}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        package = name if name in packages else name.rpartition(".")[0]
        edges: set[str] = set()
        for node in collect(ast.parse(path.read_text(encoding="utf-8")).body):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
            for t in targets:
                # the deepest gkpca module the name refers to
                while t and t not in files:
                    t = t.rpartition(".")[0]
                if t and t != name and not (t in packages and name.startswith(t + ".")):
                    edges.add(t)
        graph[name] = edges
    return graph


def _load_tool() -> Any:
    """``tools/module_graph.py`` (the engine's check): its ``find_cycle`` serves both."""
    path = ROOT.parents[1] / "tools" / "module_graph.py"
    spec = importlib.util.spec_from_file_location("gkpca_module_graph", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


find_cycle = _load_tool().find_cycle


def _package(tmp_path: Path, sources: dict[str, str]) -> Path:
    """A package ``gkpca_t`` under ``tmp_path`` with one module per entry of ``sources``."""
    pkg = tmp_path / "gkpca_t"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name, src in sources.items():
        (pkg / f"{name}.py").write_text(src)
    return pkg


def test_package_has_no_import_cycle() -> None:
    graph = import_graph(ROOT)
    assert "gkpca._estimators" in graph and "gkpca.mocap.bvh" in graph  # the walk found them
    cycle = find_cycle(graph)
    assert cycle is None, "module-level import cycle: " + " -> ".join(cycle or [])


@pytest.mark.parametrize(
    ("sources", "cyclic"),
    [
        ({"a": "from . import b\n", "b": "from .a import f\n"}, True),
        ({"a": "from . import b\n", "b": "def f():\n    from . import a\n"}, False),
        (
            {
                "a": "import gkpca_t.b\n",
                "b": "if True:\n    from .c import x\n",
                "c": "from .a import y\n",
            },
            True,
        ),
        (
            {
                "a": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import B\n",
                "b": "from . import a\n",
            },
            False,
        ),
        (
            {
                "a": "try:\n    from .b import x\nexcept ImportError:\n    pass\n",
                "b": "from . import a\n",
            },
            True,
        ),
    ],
)
def test_cycle_finder_sees_module_level_imports_only(
    tmp_path: Path, sources: dict[str, str], cyclic: bool
) -> None:
    assert (find_cycle(import_graph(_package(tmp_path, sources))) is not None) is cyclic


def _all_imports(body: list[ast.stmt]) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement run at some point, also inside functions (lazy imports); not
    ``if TYPE_CHECKING:`` blocks (never run)."""
    out: list[ast.Import | ast.ImportFrom] = []
    todo: list[ast.AST] = list(body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        elif isinstance(node, ast.If) and _is_type_checking(node.test):
            todo += node.orelse
        else:
            todo += ast.iter_child_nodes(node)
    return out


def test_mocap_io_and_motion_do_not_import_each_other_even_lazily() -> None:
    """The readers build ``Motion`` objects and ``Motion.save`` writes BVH: the writer lives
    in its own module, so that no import inside a function hides a circle either."""
    graph = import_graph(ROOT, _all_imports)
    mocap = {
        u: {v for v in vs if v.startswith("gkpca.mocap.")}
        for u, vs in graph.items()
        if u.startswith("gkpca.mocap.")
    }
    assert "gkpca.mocap.bvh" in mocap["gkpca.mocap.asf"]  # lazy imports are seen
    cycle = find_cycle(mocap)
    assert cycle is None, "import cycle (function-level imports included): " + " -> ".join(
        cycle or []
    )


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of ``graph`` with more than one module (or a
    self-loop), each as a sorted list: the import circles, all of them, not only the first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0

    def strongconnect(u: str) -> None:
        nonlocal counter
        index[u] = low[u] = counter
        counter += 1
        stack.append(u)
        on_stack.add(u)
        for v in sorted(graph.get(u, ())):
            if v not in index:
                strongconnect(v)
                low[u] = min(low[u], low[v])
            elif v in on_stack:
                low[u] = min(low[u], index[v])
        if low[u] == index[u]:
            component: list[str] = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == u:
                    break
            if len(component) > 1 or u in graph.get(u, ()):
                out.append(sorted(component))

    for u in sorted(graph):
        if u not in index:
            strongconnect(u)
    return sorted(out)


def _describe(graph: dict[str, set[str]], component: list[str]) -> str:
    members = set(component)
    edges = [f"{u} -> {v}" for u in component for v in sorted(graph[u] & members)]
    return "{" + ", ".join(component) + "}: " + "; ".join(edges)


def test_package_has_no_import_cycle_even_through_imports_inside_functions() -> None:
    """No circle at all: imports inside function bodies (lazy imports) count too, only
    ``if TYPE_CHECKING:`` blocks (never run) do not. A lazy import that closes a circle only
    hides it; the fix is a dependency that points one way."""
    graph = import_graph(ROOT, _all_imports)
    assert "gkpca.mocap.bvh" in graph["gkpca.mocap.asf"]  # lazy imports are seen
    cycles = find_cycles(graph)
    assert not cycles, "import cycles (function-level imports included):\n" + "\n".join(
        _describe(graph, c) for c in cycles
    )


@pytest.mark.parametrize(
    ("sources", "n_cycles"),
    [
        ({"a": "from . import b\n", "b": "def f():\n    from . import a\n"}, 1),
        ({"a": "def f():\n    from .b import x\n", "b": "from .c import y\n", "c": "z = 1\n"}, 0),
        (
            {
                "a": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import B\n",
                "b": "def f():\n    from . import a\n",
            },
            0,
        ),
        (
            {
                "a": "class A:\n    def f(self):\n        from . import b\n",
                "b": "from .a import A\n",
                "c": "def g():\n    import gkpca_t.d\n",
                "d": "from .c import g\n",
            },
            2,
        ),
    ],
)
def test_cycle_finder_with_all_imports_sees_function_bodies(
    tmp_path: Path, sources: dict[str, str], n_cycles: int
) -> None:
    assert len(find_cycles(import_graph(_package(tmp_path, sources), _all_imports))) == n_cycles


def test_model_file_finds_every_estimator_through_the_registry() -> None:
    """``_io`` imports no estimator module: the estimator modules register their classes, and
    every saveable estimator is registered under its own name."""
    import gkpca
    from gkpca._registry import estimator_classes

    names = ("PCADenoiser", "KernelPCADenoiser", "GreedyKernelPCADenoiser", "MotionDenoiser")
    assert estimator_classes() == {n: getattr(gkpca, n) for n in names}
    graph = import_graph(ROOT, _all_imports)
    estimators = {"gkpca._estimators", "gkpca._greedy", "gkpca._motion_denoiser"}
    assert not graph["gkpca._io"] & estimators
