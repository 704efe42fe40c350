"""The guide in docs/extending.md: a correction and a learner added by one class each and one
registry line, with nothing else changed, train through the Trainer."""

import contextlib
import dataclasses
import io

import numpy as np
import pytest

from dher import agents, corrections
from dher.agents import DDPG, DDPGConfig
from dher.config import TrainConfig
from dher.train import Trainer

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
