#!/usr/bin/env python3
"""Fail on an import circle among the Rust crate's module files.

Reads every ``.rs`` file under ``rust/gkpca/src`` (up to its ``#[cfg(test)]`` block: test
modules may use any module), takes the ``use crate::a::b`` paths and ``crate::a::b`` mentions,
resolves each to the module file it names (``a/b.rs``, ``a/b/mod.rs``, else ``a.rs`` or
``a/mod.rs``), and looks for a cycle in the file graph. Exits 1 and prints the cycle when
there is one.

``super::`` paths are resolved from the file's parent module, and a parent's relative
``use child::...`` counts as a use of the child's file. A child using its own ancestors'
items (``super::``, ``crate::parent::``) is not an edge: that is how a module's parts share
its types, not a circle between modules.

    python3 tools/module_graph.py [--print] [SRC]
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")

SRC = Path(__file__).resolve().parent.parent / "rust" / "gkpca" / "src"
PATH = re.compile(r"\b(crate|super)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")
MOD = re.compile(r"^\s*(?:pub(?:\([a-z]+\))?\s+)?mod\s+([a-z0-9_]+)\s*;", re.M)
GROUP = re.compile(r"\buse\s+crate::([A-Za-z0-9_:]*)\{([^;]*)\};", re.S)


def module_of(path: Path) -> tuple[str, ...]:
    rel = path.relative_to(SRC).with_suffix("")
    parts = rel.parts
    if parts[-1] in ("mod", "lib"):
        parts = parts[:-1]
    return tuple(parts)


def resolve(segments: list[str], files: dict[tuple[str, ...], Path]) -> Path | None:
    """The deepest module file a path names (a path may end in an item)."""
    for n in range(len(segments), 0, -1):
        f = files.get(tuple(segments[:n]))
        if f is not None:
            return f
    return None


def code_of(text: str) -> str:
    """The file without its test module and comments."""
    cut = text.find("#[cfg(test)]")
    if cut >= 0:
        text = text[:cut]
    return "\n".join(line.split("//")[0] for line in text.splitlines())


def graph() -> dict[Path, set[Path]]:
    files = {module_of(p): p for p in SRC.rglob("*.rs")}
    edges: dict[Path, set[Path]] = {p: set() for p in files.values()}
    for path in files.values():
        code = code_of(path.read_text())
        here = module_of(path)
        parent = list(here[:-1])
        paths = [
            (parent if m.group(1) == "super" else []) + m.group(2).strip(":").split("::")
            for m in PATH.finditer(code)
        ]
        children = set(MOD.findall(code))
        for m in re.finditer(r"\buse\s+([a-z0-9_]+)::([A-Za-z0-9_:]*)", code):
            if m.group(1) in children:
                paths.append(list(here) + [m.group(1)] + m.group(2).split("::"))
        for m in GROUP.finditer(code):  # use crate::a::{b, c::d}
            base = [s for s in m.group(1).split("::") if s]
            for item in re.split(r",", m.group(2)):
                item = item.strip().split(" as ")[0]
                if item and item != "self" and re.fullmatch(r"[A-Za-z0-9_:]+", item):
                    paths.append(base + item.split("::"))
        for segs in paths:
            target = resolve([s for s in segs if s], files)
            ancestor = target is not None and module_of(target) == here[: len(module_of(target))]
            if target is not None and not ancestor:
                edges[path].add(target)
    return edges


def find_cycle(edges: Mapping[T, Iterable[T]]) -> list[T] | None:
    """One cycle of the directed graph ``edges`` (first == last), or None (depth first, in
    sorted order: deterministic). ``tests/test_import_graph.py`` uses it for Python too."""
    state: dict[T, int] = {}
    stack: list[T] = []

    def visit(u: T) -> list[T] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(edges.get(u, ())):  # type: ignore[type-var]
            if state.get(v) == 1:
                return stack[stack.index(v) :] + [v]
            if v not in state:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(edges):  # type: ignore[type-var]
        if u not in state:
            found = visit(u)
            if found:
                return found
    return None


def main() -> int:
    global SRC
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if args:
        SRC = Path(args[0]).resolve()
    edges = graph()
    if "--print" in sys.argv:
        for u in sorted(edges):
            for v in sorted(edges.get(u, ())):  # type: ignore[type-var]
                print(f"{u.relative_to(SRC)} -> {v.relative_to(SRC)}")
    cycle = find_cycle(edges)
    if cycle:
        print("import circle: " + " -> ".join(str(p.relative_to(SRC)) for p in cycle))
        return 1
    n = sum(len(v) for v in edges.values())
    print(f"no import circle among {len(edges)} module files ({n} edges)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
