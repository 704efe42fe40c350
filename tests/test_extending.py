"""The guide in docs/extending.md: a correction and a learner added by one class each and one
registry line, with nothing else changed, train through the Trainer."""

import contextlib
import dataclasses
import io

import textwrap

import numpy as np
import pytest

from dher import agents, corrections
from dher.agents import DDPG, DDPGConfig
from dher.online.config import TrainConfig
from dher.online.train import Trainer

SMALL = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=2, n_batches=3, batch_size=16, hidden=16, layers=1,
             n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1, epochs=1)


class Halved(corrections.Correction):
    """Hindsight rows at half weight in the critic loss."""

    def apply(self, batch, ctx):
        batch.weight = np.where(batch.relabelled, 0.5, 1.0).astype(np.float32)
        return {"halved_rows": float(batch.relabelled.mean())}


@dataclasses.dataclass
class CountingConfig(DDPGConfig):
    """A learner config with a field of its own, which the run config does not have."""

    count_step: int = 1


class CountingDDPG(DDPG):
    """DDPG that counts its updates."""

    def update(self, batch):
        self.count = getattr(self, "count", 0) + self.cfg.count_step
        return super().update(batch)


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(corrections.REGISTRY, "halved", Halved)
    monkeypatch.setitem(agents.REGISTRY, "counting", (CountingDDPG, CountingConfig))


def test_a_new_correction_and_learner_train(registered, tmp_path):
    t = Trainer(TrainConfig(**SMALL, correction="halved", algo="counting", lr_actor=5e-4), tmp_path / "r")
    with contextlib.redirect_stdout(io.StringIO()):
        t.train()
    t.close()
    assert isinstance(t.agent, CountingDDPG) and t.agent.count == 2 * 3
    # its config is picked from the run's: the run's values for shared fields, its own default otherwise
    assert type(t.agent.cfg) is CountingConfig and t.agent.cfg.lr_actor == 5e-4 and t.agent.cfg.count_step == 1
    assert 0.0 < t.history[-1]["halved_rows"] <= 1.0


def test_unregistered_names_are_refused():
    with pytest.raises(ValueError, match="--correction must be one of her, archer"):
        TrainConfig(**SMALL, correction="halved").validate()
    with pytest.raises(ValueError, match="--algo must be one of ddpg, td3"):
        TrainConfig(**SMALL, algo="counting").validate()


# ----------------------------------------------------------------------------- the recipes, as written
import ast
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "extending.md"


def recipe_blocks(text: str) -> list[tuple[str, str]]:
    """Each python block of the guide whose first line is an instruction: (instruction, code)."""
    out = []
    for block in re.findall(r"```python\n(.*?)```", text, re.S):
        first, _, code = block.partition("\n")
        if first.startswith("# "):
            out.append((first[2:], code))
    return out


def apply(root: Path, instruction: str, code: str) -> None:
    """Carry out one instruction of the guide on the copy of dher under ``root``."""
    m = re.fullmatch(r"new file: (\S+)", instruction)
    if m:
        path = root / m.group(1)
        assert not path.exists(), f"{path} exists already"
        path.write_text(code)
        return
    m = re.fullmatch(r"(\S+): (.+)", instruction)
    assert m, f"not an instruction: {instruction!r}"
    path, what = root / m.group(1), m.group(2)
    lines = path.read_text().split("\n")
    tree = ast.parse("\n".join(lines))
    classes = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)}
    if mm := re.fullmatch(r'add after the line "(.+)"', what):
        at = next(i for i, line in enumerate(lines) if line == mm.group(1)) + 1
    elif mm := re.fullmatch(r"add to the end of the fields of (\w+)", what):
        fields = [n for n in classes[mm.group(1)].body if isinstance(n, ast.AnnAssign)]
        at = fields[-1].end_lineno
    elif mm := re.fullmatch(r"add to the end of (\w+)\.(\w+)", what):
        method = next(n for n in classes[mm.group(1)].body if isinstance(n, ast.FunctionDef) and n.name == mm.group(2))
        at = method.end_lineno
    elif mm := re.fullmatch(r"add to the bases of (\w+)", what):
        node = classes[mm.group(1)]
        i = node.lineno - 1
        lines[i] = lines[i].replace(f"class {node.name}(", f"class {node.name}({code.strip()}, ", 1)
        path.write_text("\n".join(lines))
        return
    else:
        raise AssertionError(f"the guide says something the test cannot carry out: {what!r}")
    lines[at:at] = code.rstrip("\n").split("\n")
    path.write_text("\n".join(lines))


def test_the_guide_names_both_recipes_and_only_known_instructions():
    blocks = recipe_blocks(GUIDE.read_text())
    files = {b[0] for b in blocks if b[0].startswith("new file:")}
    assert files == {"new file: dher/corrections/halved.py", "new file: dher/agents/counting.py"}
    assert len(blocks) == 10


def test_the_recipes_run_as_written(tmp_path):
    """Both recipes applied to a copy of dher, then both extensions trained from the CLI with
    their own flags, and the protocol and partition checks passed on the copy."""
    shutil.copytree(ROOT / "dher", tmp_path / "dher", ignore=shutil.ignore_patterns("__pycache__"))
    for instruction, code in recipe_blocks(GUIDE.read_text()):
        apply(tmp_path, instruction, code)
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path)}
    small = ["--env-id", "dher/PointGoal-v0", "--epochs", "1", "--n-cycles", "2", "--n-workers", "1",
             "--n-batches", "3", "--batch-size", "16", "--hidden", "16", "--layers", "1", "--n-test-rollouts", "2",
             "--progress", "false", "--tensorboard", "false", "--torch-threads", "1"]
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "dher", "train", *small, "--correction", "halved", "--halved-factor",
                          "0.25", "--algo", "counting", "--count-step", "2", "--run-dir", str(run)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    cfg = json.loads((run / "config.json").read_text())
    assert (cfg["correction"], cfg["halved_factor"], cfg["algo"], cfg["count_step"]) == ("halved", 0.25, "counting", 2)
    rows = (run / "progress.csv").read_text().splitlines()
    header, values = rows[0].split(","), rows[1].split(",")
    assert len(rows) == 2 and "halved_rows" in header
    # 2 cycles x 3 updates counting by 2: 2, 4, ..., 12, whose mean the epoch logs
    assert float(values[header.index("count")]) == 7.0
    bad = subprocess.run([sys.executable, "-m", "dher", "train", *small, "--correction", "halved", "--halved-factor",
                          "2"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--halved-factor must be in (0, 1]" in bad.stderr
    check = textwrap.dedent("""
        import dataclasses
        from dher.agents import REGISTRY
        from dher.online.config import TrainConfig
        from dher.core.fields import sections_of
        names = [f.name for s in sections_of(TrainConfig) for f in dataclasses.fields(s)]
        assert sorted(names) == sorted(f.name for f in dataclasses.fields(TrainConfig)) and len(names) == len(set(names))
        from dher import corrections
        from dher.core.protocols import CorrectionHooks, GoalAgent
        agent_cls, cfg_cls = REGISTRY["counting"]
        assert isinstance(agent_cls(3, 2, 2, 1.0, 0.9, cfg_cls(hidden=8, layers=1)), GoalAgent)
        corr = corrections.make(corrections.CorrectionConfig(correction="halved", halved_factor=0.25))
        assert isinstance(corr, CorrectionHooks) and corr.cfg.halved_factor == 0.25
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", check], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stdout + out.stderr
