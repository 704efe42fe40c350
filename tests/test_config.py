"""The run config as sections: each holds its fields and checks, components get theirs by
``pick`` (never a hand copy), every learner parameter has a flag, ``auto`` is ``None``."""

import argparse
import dataclasses
import json

import pytest

from dher.agents import REGISTRY as AGENTS
from dher.agents import DDPGConfig, TD3Config
from dher.online.config import (LoggingConfig, RunConfig, TrainConfig, add_config_args, config_from_args, pick,
                         sections_of)
from dher.corrections import CorrectionConfig
from dher.replay.her import ReplayConfig
from dher.replay.selectors import SelectorConfig
from dher.online.train import Trainer, config_from_json

SMALL = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1,
             n_test_rollouts=1, progress=False, tensorboard=False, torch_threads=1, epochs=1)


def parse(*argv):
    p = argparse.ArgumentParser()
    add_config_args(p)
    return config_from_args(p.parse_args(list(argv)))


def test_sections_partition_the_fields():
    sections = sections_of(TrainConfig)
    # the built-in sections first; a learner's own section (docs/extending.md) may follow them
    assert sections[:6] == [RunConfig, ReplayConfig, TD3Config, CorrectionConfig, SelectorConfig, LoggingConfig]
    names = [f.name for s in sections for f in dataclasses.fields(s)]
    # TD3Config holds DDPG's fields too; every field belongs to exactly one section
    assert sorted(names) == sorted(f.name for f in dataclasses.fields(TrainConfig))
    assert len(names) == len(set(names))
    assert all(f.metadata.get("help") for f in dataclasses.fields(TrainConfig))


def test_pick_gives_a_component_its_section_with_the_run_values():
    cfg = TrainConfig(**{**SMALL, "lr_actor": 3e-4, "policy_delay": 3, "dh_c": 0.5, "correction": "decayed"})
    td3 = pick(cfg, TD3Config)
    assert isinstance(td3, TD3Config) and (td3.lr_actor, td3.policy_delay, td3.hidden) == (3e-4, 3, 16)
    ddpg = pick(cfg, DDPGConfig)
    assert type(ddpg) is DDPGConfig and not hasattr(ddpg, "policy_delay")
    cc = cfg.correction_config()
    assert (cc.correction, cc.dh_c) == ("decayed", 0.5)


def test_every_learner_parameter_is_a_flag():
    for _, cfg_cls in AGENTS.values():
        for f in dataclasses.fields(cfg_cls):
            assert f.name in {g.name for g in dataclasses.fields(TrainConfig)}, f.name
    cfg = parse("--algo", "td3", "--policy-delay", "3", "--policy-noise", "0.1", "--noise-clip", "0.3",
                "--norm-eps", "0.02")
    assert (cfg.policy_delay, cfg.policy_noise, cfg.noise_clip, cfg.norm_eps) == (3, 0.1, 0.3, 0.02)


def test_td3_parameters_reach_the_agent(tmp_path):
    t = Trainer(TrainConfig(**SMALL, algo="td3", policy_delay=3, noise_clip=0.25, norm_eps=0.05), tmp_path / "r")
    try:
        assert (t.agent.cfg.policy_delay, t.agent.cfg.noise_clip, t.agent.o_norm.eps) == (3, 0.25, 0.05)
        assert t.agent.v_miss == -1.0 / (1.0 - t.gamma)  # the measured reward range reaches the agent
    finally:
        t.close()


def test_auto_is_none_and_zero_is_a_value():
    cfg = parse("--gamma", "auto", "--max-episode-steps", "auto", "--torch-threads", "auto")
    assert (cfg.gamma, cfg.max_episode_steps, cfg.torch_threads) == (None, None, None)
    assert parse("--gamma", "0").gamma == 0.0  # a myopic learner, no longer "automatic"
    assert TrainConfig().gamma is None and TrainConfig().run_dir is None


def test_gamma_zero_is_used_and_auto_is_one_minus_one_over_t(tmp_path):
    t = Trainer(TrainConfig(**SMALL, gamma=0.0), tmp_path / "zero")
    u = Trainer(TrainConfig(**SMALL), tmp_path / "auto")
    try:
        assert t.gamma == 0.0 and u.gamma == pytest.approx(1 - 1 / 20)  # the point env's T = 20
    finally:
        t.close()
        u.close()


def test_an_earlier_config_json_with_zeros_for_auto_loads(tmp_path):
    old = {**dataclasses.asdict(TrainConfig(**SMALL)), "gamma": 0.0, "max_episode_steps": 0, "torch_threads": 0,
           "run_dir": "", "env_module": ""}
    for new in ("env_procs", "lean_env", "overlap", "policy_noise", "noise_clip", "policy_delay", "norm_eps"):
        del old[new]  # fields an earlier version did not write
    path = tmp_path / "config.json"
    path.write_text(json.dumps(old))
    cfg = config_from_json(path)
    assert (cfg.gamma, cfg.max_episode_steps, cfg.torch_threads, cfg.run_dir, cfg.env_module) == (None,) * 5


def test_decayed_defaults_to_the_literal_frame_and_earlier_runs_keep_the_shifted_one(tmp_path):
    from dher.compare.online import VARIANTS

    assert TrainConfig().dh_frame == "literal"
    old = {k: v for k, v in dataclasses.asdict(TrainConfig(**SMALL, correction="decayed")).items() if k != "dh_frame"}
    path = tmp_path / "config.json"
    path.write_text(json.dumps(old))  # written before the frame was an option: the shifted frame ran
    assert config_from_json(path).dh_frame == "shifted"
    path.write_text(json.dumps({**old, "dh_frame": "literal"}))
    assert config_from_json(path).dh_frame == "literal"
    path.write_text(json.dumps({**old, "correction": "her"}))
    assert config_from_json(path).dh_frame == "literal"  # irrelevant to HER: the default
    # the one-dimension readings stay those the committed tables ran (from the shifted frame)
    assert VARIANTS["dh"] == {"correction": "decayed"} and VARIANTS["dh_shifted"]["dh_frame"] == "shifted"
    assert all(VARIANTS[v]["dh_frame"] == "shifted" for v in ("dh_episode", "dh_step", "dh_mixture", "dh_scaled",
                                                                "dh_once", "dh_store"))


def test_each_section_checks_its_own_fields():
    with pytest.raises(ValueError, match="--cher-keep must lie in 1..--cher-candidates"):
        SelectorConfig(cher_keep=200).validate()
    with pytest.raises(ValueError, match="--replay-strategy must be one of"):
        ReplayConfig(replay_strategy="nearest").validate()
    with pytest.raises(ValueError, match="--policy-delay must be an integer >= 1"):
        TD3Config(policy_delay=0).validate()
    with pytest.raises(ValueError, match="--lr-actor must be > 0"):
        DDPGConfig(lr_actor=0.0).validate()
    with pytest.raises(ValueError, match="--diagnostic-horizon must be -1, 0 or a number"):
        LoggingConfig(diagnostic_horizon=-2).validate()
    for section in sections_of(TrainConfig):
        section().validate()  # each section's defaults are valid on their own


def test_a_run_with_gamma_zero_keeps_it_on_resume(tmp_path):
    import contextlib
    import io

    t = Trainer(TrainConfig(**SMALL, gamma=0.0), tmp_path / "r")
    with contextlib.redirect_stdout(io.StringIO()):
        t.train()
    t.close()
    back = Trainer.resume(tmp_path / "r", epochs=2)
    try:
        assert back.cfg.gamma == 0.0 and back.gamma == 0.0
    finally:
        back.close()


def test_td3_parameters_must_be_finite():
    with pytest.raises(ValueError, match="--policy-noise must be a finite number"):
        TD3Config(policy_noise=float("inf")).validate()


def test_python_names_writes_a_fields_flag_as_its_keyword_and_leaves_the_rest():
    from dher.core.fields import python_names
    from dher.online.config import TrainConfig

    assert python_names("--lr-actor must be > 0, got 0", TrainConfig) == "lr_actor must be > 0, got 0"
    assert python_names("--dh-timing store has no --dh-bootstrap once", TrainConfig) == \
        "dh_timing store has no dh_bootstrap once"
    # not a field (a flag of the command alone), inside a word, or a range: unchanged
    assert python_names("--overwrite and --resume; a--epochs; 1--2", TrainConfig) == \
        "--overwrite and --resume; a--epochs; 1--2"


def test_an_int_flag_takes_the_notation_help_writes_budgets_in():
    """``--steps 1e3`` was "invalid int value" while ``--help`` writes budgets as 5e5; a whole number
    in that notation is taken now, and one that is not whole (or a decimal such as 3.0) is not."""
    from dher.offline.train import OfflineConfig

    p = argparse.ArgumentParser()
    add_config_args(p, OfflineConfig)
    assert p.parse_args(["--steps", "1e3"]).steps == 1000 and p.parse_args(["--steps", "5E5"]).steps == 500_000
    assert p.parse_args(["--steps", "1_000"]).steps == 1000
    for bad in ("1.5e0", "1e-3", "3.0", "1e400", "many"):
        with pytest.raises(SystemExit):
            p.parse_args(["--steps", bad])
