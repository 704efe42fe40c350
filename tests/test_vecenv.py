"""Envs stepped in worker processes (``--env-procs``): runs bit-identical to serial stepping,
the value-bias diagnostic's state restore included; subsets, non-finite actions and worker
errors handled as serial stepping handles them; a resumed run may change the process count."""

import contextlib
import io
import multiprocessing as mp

import numpy as np
import pytest
import torch

from dher.cli import main
from dher.online.config import TrainConfig
from dher.envs.goal import make_env
from dher.online.rollout import run_episodes
from dher.online.train import Trainer
from dher.online.vecenv import EnvFactory, EnvGroup

SMALL = dict(n_workers=2, n_cycles=2, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=3,
             progress=False, tensorboard=False, torch_threads=1, epochs=2)


def _train(tmp_path, name, **kw):
    t = Trainer(TrainConfig(**{**SMALL, **kw}), tmp_path / name)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            t.train()
        weights = [p.detach().clone() for p in [*t.agent.actor.parameters(), *t.agent.critic.parameters()]]
        t.procs_used = t.envs.procs
        return t, weights
    finally:
        t.close()


def _same(a, b, same_rows):
    (ta, wa), (tb, wb) = a, b
    assert len(ta.history) == len(tb.history)
    assert all(same_rows(x, y) for x, y in zip(ta.history, tb.history))
    assert all(torch.equal(x, y) for x, y in zip(wa, wb))


@pytest.mark.parametrize("env_id,extra", [
    ("dher/PointGoal-v0", {}),
    # MuJoCo, with the diagnostic restoring simulator states into env 0 and states recorded in the buffer
    ("FetchReach-v4", {"max_episode_steps": 10, "diagnostic_pairs": 3}),
])
def test_worker_processes_are_bit_identical_to_serial(tmp_path, same_rows, env_id, extra):
    serial = _train(tmp_path, "serial", env_id=env_id, **extra)
    parallel = _train(tmp_path, "parallel", env_id=env_id, env_procs=2, **extra)
    _same(serial, parallel, same_rows)
    if extra:
        assert "diag_gap" in parallel[0].history[-1]
        assert parallel[0].buffer.states is not None and np.abs(parallel[0].buffer.states).sum() > 0


def test_three_processes_and_more_processes_than_envs(tmp_path, same_rows):
    serial = _train(tmp_path, "serial", env_id="dher/PointGoal-v0", n_workers=3)
    three = _train(tmp_path, "three", env_id="dher/PointGoal-v0", n_workers=3, env_procs=3)
    many = _train(tmp_path, "many", env_id="dher/PointGoal-v0", n_workers=1, rollouts_per_worker=2, env_procs=8)
    _same(serial, three, same_rows)
    assert three[0].procs_used == 3 and many[0].procs_used == 2  # at most one process per env


def test_a_resumed_run_may_change_the_process_count(tmp_path, same_rows):
    whole = _train(tmp_path, "whole", env_id="dher/PointGoal-v0")
    first = Trainer(TrainConfig(**{**SMALL, "epochs": 1, "env_id": "dher/PointGoal-v0"}), tmp_path / "split")
    with contextlib.redirect_stdout(io.StringIO()):
        first.train()
    first.close()
    assert main(["train", "--resume", str(tmp_path / "split"), "--epochs", "2", "--env-procs", "2",
                 "--progress", "false"]) == 0
    back = Trainer.resume(tmp_path / "split")
    try:
        assert back.cfg.env_procs == 2 and len(back.history) == len(whole[0].history) == 2
        assert all(same_rows(x, y) for x, y in zip(whole[0].history, back.history))
    finally:
        back.close()


def _group(n=4, procs=2, env_id="dher/PointGoal-v0"):
    local = [make_env(env_id, seed=i)[0] for i in range(EnvGroup.local_count(n, procs))]
    _, spec = make_env(env_id, seed=0)
    factory = EnvFactory(env_id, list(range(n)), spec.horizon, None, "auto")
    return EnvGroup(local, (spec.obs_dim, spec.goal_dim, spec.act_dim), spec.success_key, procs, factory, n=n), spec


def test_group_steps_subsets_like_separate_envs():
    group, spec = _group()
    envs = [make_env("dher/PointGoal-v0", seed=i)[0] for i in range(4)]
    try:
        assert group.procs == 2 and len(group) == 4 and len(group.local) == 2
        group.reset([0, 1, 2, 3], [10, 11, 12, 13])
        ref = [e.reset(seed=10 + i)[0] for i, e in enumerate(envs)]
        np.testing.assert_array_equal(group.obs[0], [r["observation"] for r in ref])
        rng = np.random.default_rng(0)
        for _ in range(25):
            idx = np.flatnonzero(rng.random(4) < 0.6)  # a local env, a remote one, both or neither
            acts = [rng.uniform(-1, 1, spec.act_dim).astype(np.float32) for _ in idx]
            group.step(idx, acts)
            for i, a in zip(idx, acts):
                o, r, term, trunc, info = envs[i].step(a)
                assert np.array_equal(group.obs[0][i], o["observation"]) and group.reward[i] == r
                assert (group.term[i], group.trunc[i]) == (term, trunc)
                assert group.success[i] == float(info["is_success"])
                if term or trunc:
                    seed = int(rng.integers(100))
                    group.reset([i], [seed])
                    envs[i].reset(seed=seed)
    finally:
        group.close()
        for e in envs:
            e.close()


def test_non_finite_actions_end_episodes_as_serially(tmp_path):
    def policy(o, g):
        a = np.clip(g - o[:, :2], -1, 1).astype(np.float32)
        a[o[:, 0] > 0.3] = np.nan  # some episodes, on local and remote envs, meet a NaN action
        return a

    group, spec = _group()
    envs = [make_env("dher/PointGoal-v0", seed=i)[0] for i in range(4)]
    try:
        dims = (spec.obs_dim, spec.goal_dim, spec.act_dim)
        a, sa = run_episodes(group, spec.horizon, policy, np.random.default_rng(3), dims)
        b, sb = run_episodes(envs, spec.horizon, policy, np.random.default_rng(3), dims)
        assert sa.nonfinite.any() and np.array_equal(sa.nonfinite, sb.nonfinite) and sa.steps == sb.steps
        for k in ("obs", "ag", "g", "actions", "lengths", "terminated", "truncated"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), k
        assert np.array_equal(sa.success, sb.success) and np.array_equal(sa.returns, sb.returns)
    finally:
        group.close()
        for e in envs:
            e.close()


def test_a_worker_error_is_raised_here_and_close_leaves_no_process(monkeypatch):
    from dher.envs.goal import PointGoalEnv

    def broken(self, action):
        if action[0] > 5:
            raise FloatingPointError("the simulator blew up")
        return step(self, action)

    step = PointGoalEnv.step
    monkeypatch.setattr(PointGoalEnv, "step", broken)  # the forked workers inherit it
    group, spec = _group()
    try:
        group.reset([0, 1, 2, 3], [0, 1, 2, 3])
        with pytest.raises(RuntimeError, match="an env worker failed: FloatingPointError: the simulator blew up"):
            group.step([1, 3], [np.zeros(spec.act_dim, np.float32), np.full(spec.act_dim, 9.0, np.float32)])
    finally:
        group.close()
    assert not [p for p in mp.active_children() if p.is_alive()]


def test_overlap_is_deterministic_resumable_and_collects_as_many_episodes(tmp_path, same_rows):
    kw = dict(env_id="dher/PointGoal-v0", n_cycles=3, overlap=True)
    a, b = _train(tmp_path, "a", **kw), _train(tmp_path, "b", **kw, env_procs=2)
    _same(a, b, same_rows)  # with worker processes too
    plain = _train(tmp_path, "plain", env_id="dher/PointGoal-v0", n_cycles=3)
    assert [r["episodes"] for r in a[0].history] == [r["episodes"] for r in plain[0].history] == [12, 24]
    assert a[0].history[-1]["test_success"] != plain[0].history[-1]["test_success"] or \
        a[0].history[-1]["q_mean"] != plain[0].history[-1]["q_mean"]  # one cycle of lag changes the run
    first = Trainer(TrainConfig(**{**SMALL, **kw, "epochs": 1}), tmp_path / "split")
    with contextlib.redirect_stdout(io.StringIO()):
        first.train()
    first.close()
    back = Trainer.resume(tmp_path / "split", epochs=2)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            back.train()
        assert len(back.history) == len(a[0].history) == 2
        assert all(same_rows(x, y) for x, y in zip(a[0].history, back.history))
    finally:
        back.close()


def test_the_frozen_policy_ignores_later_updates(toy_batch):
    from dher.agents import DDPG

    agent = DDPG(3, 2, 2, 1.0, 0.9)
    b = toy_batch()
    act = agent.frozen_policy()
    before = act(b.obs, b.g)
    np.testing.assert_array_equal(before, agent.act(b.obs, b.g))
    for _ in range(3):
        agent.update(b)
    agent.update_normalizers(b.obs * 5, b.g * 5)
    assert not np.array_equal(agent.act(b.obs, b.g), before)
    np.testing.assert_array_equal(act(b.obs, b.g), before)


def test_lean_env_runs_are_bit_identical_to_gymnasium_robotics(tmp_path, same_rows):
    kw = dict(env_id="FetchPush-v4", max_episode_steps=10, diagnostic_pairs=2, n_cycles=1, epochs=2)
    reference = _train(tmp_path, "reference", **kw)
    lean = _train(tmp_path, "lean", **kw, lean_env=True, env_procs=2)
    _same(reference, lean, same_rows)
    assert type(lean[0].state_io.env).__name__ == "LeanFetchEnv"


def test_lean_env_on_another_env_is_refused(tmp_path):
    with pytest.raises(Exception, match="--lean-env has a lean step for FetchReach-v4, FetchPush-v4"):
        Trainer(TrainConfig(**{**SMALL, "env_id": "dher/PointGoal-v0", "lean_env": True}), tmp_path / "r")


def test_two_torch_threads_with_worker_processes_are_bit_identical_too(tmp_path, same_rows):
    """With env workers the policy runs on one torch thread while collecting (so that no spinning
    OpenMP thread takes a worker's core); the actor's small forward passes give the same bits."""
    kw = dict(env_id="FetchReach-v4", max_episode_steps=10, torch_threads=2, n_cycles=1)
    _same(_train(tmp_path, "serial", **kw), _train(tmp_path, "procs", **kw, env_procs=2), same_rows)


def test_a_failed_trainer_leaves_no_worker_process(tmp_path, monkeypatch):
    from dher.core import nets

    monkeypatch.setattr(nets, "cpu_flags", lambda: {"avx2"})  # bf16 is refused after the workers started
    monkeypatch.delenv(nets.BF16_ENV, raising=False)
    with pytest.raises(ValueError, match="--precision bf16 needs a CPU with native bfloat16"):
        Trainer(TrainConfig(**{**SMALL, "env_id": "dher/PointGoal-v0", "env_procs": 2, "precision": "bf16"}),
                tmp_path / "r")
    assert not [p for p in mp.active_children() if p.is_alive()]


def test_a_worker_that_cannot_start_is_a_clear_error():
    _, spec = make_env("dher/PointGoal-v0", seed=0)
    local = [make_env("dher/PointGoal-v0", seed=0)[0]]
    bad = EnvFactory("dher/NoSuchEnv-v0", [0, 1], spec.horizon, None, "auto")
    with pytest.raises(RuntimeError, match="an env worker did not start"):
        EnvGroup(local, (spec.obs_dim, spec.goal_dim, spec.act_dim), spec.success_key, 2, bad, n=2)
    assert not [p for p in mp.active_children() if p.is_alive()]


def test_env_procs_for_a_factory_without_fork_is_a_clear_error(tmp_path, monkeypatch):
    """Where processes can only be spawned (Windows), a worker starts without the env dher.learn
    registered for a factory: that is refused in one sentence that names the way out, and no
    worker process is left behind."""
    import gymnasium as gym

    import dher
    import dher.envs.goal  # noqa: F401  registers dher/PointGoal-v0

    monkeypatch.setattr(mp, "get_all_start_methods", lambda: ["spawn"])
    with pytest.raises(ValueError, match="cannot start without fork on this platform .* set env_procs=1"):
        dher.learn(lambda: gym.make("dher/PointGoal-v0"), run_dir=tmp_path / "r", **{**SMALL, "env_procs": 2})
    assert not [p for p in mp.active_children() if p.is_alive()]
