"""The package's layers (the import-linter contract in pyproject.toml) are kept, and no module
imports itself through others (no import circle), lazy imports included."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def lint(cwd: Path, config: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([str(LINT), str(config), "--no-cache"], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def cycles(package: str) -> list[tuple[str, str]]:
    g = grimp.build_graph(package, exclude_type_checking_imports=True, cache_dir=None)
    found = set()
    for a in g.modules:
        for b in g.find_modules_directly_imported_by(a):
            if b != a and g.find_shortest_chain(importer=b, imported=a):
                found.add(tuple(sorted((a, b))))
    return sorted(found)


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """A package whose lower layer imports its upper one (lazily), and so a circle too."""
    pkg = tmp_path / "toy"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "high.py").write_text("from . import low\n")
    (pkg / "low.py").write_text("def f():\n    from . import high\n")
    (tmp_path / "toy.toml").write_text(textwrap.dedent("""
        [tool.importlinter]
        root_package = "toy"
        [[tool.importlinter.contracts]]
        name = "toy layers"
        type = "layers"
        layers = ["toy.high", "toy.low"]
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_the_checks_find_a_broken_layer_and_a_circle(toy):
    out = lint(toy, toy / "toy.toml", toy)
    assert out.returncode != 0 and "BROKEN" in out.stdout
    assert cycles("toy") == [("toy.high", "toy.low")]


def test_dher_keeps_its_layers():
    out = lint(ROOT, ROOT / "pyproject.toml", ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1 kept, 0 broken" in out.stdout


def test_dher_has_no_import_circle():
    assert cycles("dher") == []


def test_old_module_names_still_import_with_a_warning():
    """Code written against the flat layout keeps working: the old name is the new module."""
    import importlib
    import warnings

    import dher
    from dher.online import train

    for old, new in dher.MOVED.items():
        sys.modules.pop(old, None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = importlib.import_module(old)
        assert module is importlib.import_module(new) and module.__spec__.name == new
        assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught), old
    from dher.train import Trainer  # noqa: F401  (the form users wrote)

    assert Trainer is train.Trainer
