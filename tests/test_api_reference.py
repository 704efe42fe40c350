"""The API reference builds from the docstrings (scripts/api_reference.py, pdoc): a page for every
module, and every name dher exports documented on the package's page."""

import importlib.util
import pkgutil
from pathlib import Path

import dher

ROOT = Path(__file__).resolve().parents[1]


def test_the_api_reference_builds_with_every_module_and_export(tmp_path):
    spec = importlib.util.spec_from_file_location("api_reference", ROOT / "scripts" / "api_reference.py")
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    pages = {p.relative_to(tmp_path).as_posix() for p in ref.build(tmp_path)}
    modules = [m.name for m in pkgutil.walk_packages(dher.__path__, "dher.") if m.name != "dher.__main__"]
    assert {m.replace(".", "/") + ".html" for m in modules} <= pages
    front = (tmp_path / "dher.html").read_text()
    for name in dher.__all__:
        if name != "__version__":
            assert f'id="{name}"' in front, name
    learn = (tmp_path / "dher" / "api.html").read_text()
    assert "RunResult" in learn and "predict" in learn
