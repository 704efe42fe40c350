"""The code passes ruff's pyflakes rules and has no syntax errors (``[tool.ruff.lint]`` in
pyproject.toml): no unused import or variable, no undefined name, no f-string without a field."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert ruff, "ruff is in requirements.txt: bash scripts/install.sh installs it"
    out = subprocess.run([ruff, "check", "--no-cache", "dher", "tests", "scripts", "benchmarks"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
