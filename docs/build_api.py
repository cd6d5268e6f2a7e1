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

#: Modules documented (pdoc follows their public submodules).
MODULES = ["gkpca"]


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
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*MODULES, output_directory=out)
    return [f"{w.category.__name__}: {w.message}" for w in caught]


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
