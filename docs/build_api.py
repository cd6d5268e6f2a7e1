"""Build the API reference of gkpca from its docstrings with pdoc (see docs/api.md).

    python docs/build_api.py [-o out/api]

Every warning pdoc (or an import it makes) raises is an error: the script lists them and
exits with status 1, so a docstring that does not render fails ``make docs`` and its test.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

#: The package documented: it and every public module in it (no ``_`` in the dotted name).
PACKAGE = "gkpca"


def modules(package: str) -> list[str]:
    """``package`` and its public submodules, sorted (``gkpca`` lists only its API in
    ``__all__``, so pdoc would not find the submodules by itself)."""
    import importlib
    import pkgutil

    import pdoc.extract

    pkg = importlib.import_module(package)
    names = [package]
    for info in pkgutil.walk_packages(pkg.__path__, prefix=package + "."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    # only the specs pdoc does not reach by itself (a module given twice is a warning)
    specs: list[str] = []
    covered: set[str] = set()
    for name in sorted(names):
        if name not in covered:
            specs.append(name)
            covered = set(pdoc.extract.walk_specs(specs))
    return specs


def build(out: Path) -> list[str]:
    """Render the reference into ``out``; return the warnings (empty when clean)."""
    import pdoc
    import pdoc.render

    pdoc.render.configure(
        docformat="numpy",
        show_source=False,
        footer_text="gkpca API reference",
        search=True,
    )
    problems: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            pdoc.pdoc(*modules(PACKAGE), output_directory=out)
        except Exception as exc:  # a module that does not import
            cause = exc.__cause__ or exc
            problems.append(f"{exc}: {type(cause).__name__}: {cause}")
    return problems + [f"{w.category.__name__}: {w.message}" for w in caught]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="out/api", help="output folder")
    args = p.parse_args(argv)
    out = Path(args.output)
    problems = build(out)
    for line in problems:
        print(f"docs: warning: {line}", file=sys.stderr)
    if problems:
        print(f"docs: {len(problems)} warning(s); the reference is not clean", file=sys.stderr)
        return 1
    print(f"docs: wrote {out / 'index.html'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
