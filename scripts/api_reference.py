"""Build dher's API reference from its docstrings with pdoc (HTML, one page per module).

    python scripts/api_reference.py                 # into docs/reference/ (not committed: build it)
    python scripts/api_reference.py --out DIR

Every module is imported and documented except ``dher.__main__`` (the ``python -m dher`` entry,
which runs the CLI).  ``tests/test_api_reference.py`` builds it on every test run, so the reference
cannot fall behind the code.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build(out: Path) -> list[Path]:
    """Write the reference into ``out``; returns the pages written."""
    # importing mujoco's GL bindings runs a subprocess, which pdoc refuses unless allowed
    os.environ.setdefault("PDOC_ALLOW_EXEC", "1")
    import pdoc
    import pdoc.render

    sys.path.insert(0, str(ROOT))
    pdoc.render.configure(docformat="restructuredtext", show_source=False,
                          footer_text="dher: generated from the docstrings")
    import pkgutil

    import dher

    # every module by name: pdoc alone follows a package's __all__, which names no submodule here
    names = ["dher"] + [m.name for m in pkgutil.walk_packages(dher.__path__, "dher.") if m.name != "dher.__main__"]
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():  # a package without __all__ lists its submodules itself: no repeat
        warnings.filterwarnings("ignore", message="The module specification")
        pdoc.pdoc(*names, output_directory=out)
    return sorted(out.rglob("*.html"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "reference")
    args = p.parse_args(argv)
    pages = build(args.out)
    print(f"wrote {len(pages)} pages under {args.out} (open {args.out / 'dher.html'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
