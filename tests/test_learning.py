"""Learning test: HER solves the built-in point env; the same agent without relabelling does worse.

Budget: 20 epochs x 10 cycles x (2 episodes, 40 updates) with 64-unit networks, about 30 s
each on one core.  Measured when this test was written: HER 0.97 / 1.00 (seeds 0 / 1),
no relabelling 0.65 (seed 0), over 100 evaluation episodes.
"""

import contextlib
import io

import pytest

from dher.online.config import PRESETS, TrainConfig
from dher.online.train import Trainer


def final_success(tmp_path, replay_strategy: str, seed: int = 0) -> float:
    cfg = TrainConfig(**{**PRESETS["point"], "epochs": 20, "hidden": 64, "replay_strategy": replay_strategy,
                         "seed": seed, "progress": False, "tensorboard": False, "torch_threads": 1})
    trainer = Trainer(cfg, tmp_path / replay_strategy)
    with contextlib.redirect_stdout(io.StringIO()):
        trainer.train()
    success, _ = trainer.evaluate(100)
    trainer.close()
    return success


def test_her_solves_point_env_and_beats_no_relabelling(tmp_path):
    # the two runs side by side, one process and one torch thread each (each is seeded alone, so
    # this gives what one after the other gives, in half the wall clock on two idle cores)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        her, plain = pool.map(final_success, [tmp_path, tmp_path], ["future", "none"])
    assert her >= 0.9, her
    assert plain <= her - 0.2, (her, plain)


@pytest.mark.slow
def test_her_solves_fetch_reach(tmp_path):
    """The quickstart demo: HER on FetchReach-v4, 5 epochs x 10 cycles, one worker (about 30 s)."""
    cfg = TrainConfig(**{**PRESETS["demo"], "progress": False, "tensorboard": False, "torch_threads": 1})
    trainer = Trainer(cfg, tmp_path / "reach")
    with contextlib.redirect_stdout(io.StringIO()):
        trainer.train()
    success, _ = trainer.evaluate(50)
    assert success >= 0.9, success
