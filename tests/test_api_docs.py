"""docs/api.md runs as written: its Python blocks, one after the other in one namespace, in a fresh
folder (so a block that stops working fails here)."""

import json
import re
from pathlib import Path

import gymnasium as gym
import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def test_every_block_of_the_api_docs_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 5
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"{DOC.name} block {i + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert (tmp_path / "runs" / "api-point" / "progress.csv").exists()
    assert (tmp_path / "runs" / "api-offline" / "final.json").exists()
    lines = out.splitlines()
    # the offline evaluation says it is one; its policy acts on the env's dict; resumed to 300
    assert lines[-3:] == ["True", "(2,) (2,)", "300"]
    assert "[1, 2] 2" in lines  # on_epoch saw both epochs, the resumed run logs both


def test_learn_result_and_predict_in_the_envs_box(tmp_path):
    import json

    import numpy as np

    import dher
    from tests.test_new_user import ASYM

    (tmp_path / "asym_api_envs.py").write_text(ASYM)
    import sys

    sys.path.insert(0, str(tmp_path))
    try:
        r = dher.learn("asym/Point-v0", env_module="asym_api_envs", epochs=1, n_cycles=2, n_workers=1,
                       progress=False, run_dir=tmp_path / "run")
    finally:
        sys.path.remove(str(tmp_path))
    obs = {"observation": np.zeros(4), "desired_goal": np.array([0.5, 0.5])}
    a, state = r.predict(obs)
    assert state is None and a.shape == (2,) and np.all((a >= 0.0) & (a <= 1.0))  # the env's [0, 1] box, not the actor's [-1, 1]
    batch, _ = r.predict({"observation": np.zeros((3, 4)), "desired_goal": np.zeros((3, 2))})
    assert batch.shape == (3, 2)
    import pytest

    # what a user used to flat observations passes: one clear error each, naming the dict it takes
    with pytest.raises(ValueError, match=r"predict takes a goal env's observation dict, \{'observation': \(4,\), "
                                         r"'desired_goal': \(2,\)\} \(or a batch\), not ndarray of shape \(6,\)"):
        r.predict(np.zeros(6))
    with pytest.raises(ValueError, match=r"the dict has no 'desired_goal' \(its keys: \['observation'\]\)"):
        r.predict({"observation": np.zeros(4)})
    with pytest.raises(ValueError, match=r"got 'observation' \(5,\) and 'desired_goal' \(2,\)"):
        r.predict({"observation": np.zeros(5), "desired_goal": np.zeros(2)})
    with pytest.raises(ValueError, match=r"got 'observation' \(3, 4\) and 'desired_goal' \(2, 2\)"):
        r.predict({"observation": np.zeros((3, 4)), "desired_goal": np.zeros((2, 2))})
    with pytest.raises(ValueError, match=r"predict takes .*: its 'desired_goal' holds NaN or inf"):
        r.predict({"observation": np.zeros(4), "desired_goal": np.array([0.5, np.nan])})  # used to answer NaN
    assert r.success == r.history[-1]["test_success"] and json.loads((r.run_dir / "config.json").read_text())
    assert np.allclose(dher.load(r.run_dir).predict(obs)[0], a)


def test_learn_refuses_unknown_fields_and_envs_it_cannot_copy():
    import gymnasium as gym
    import pytest

    import dher
    from dher.envs.goal import GoalEnvError, PointGoalEnv

    with pytest.raises(TypeError, match="unknown config fields \\['epoch'\\] .*; did you mean epochs\\?"):
        dher.learn("dher/PointGoal-v0", epoch=3)
    with pytest.raises(TypeError, match="^dher.learn counts a run in epochs, not env steps \\(3 env steps was given\\)"):
        dher.learn("dher/PointGoal-v0", total_timesteps=3)
    with pytest.raises(TypeError, match="unknown config fields \\['total_steps'\\] \\(dher train --help lists them\\)$"):
        dher.learn("dher/PointGoal-v0", total_steps=3)
    # a value of the wrong type is refused before it reaches config.json (where the run's own resume would refuse it)
    with pytest.raises(TypeError, match="epochs is 1.0, not an int \\(a config field of dher train\\)"):
        dher.learn("dher/PointGoal-v0", epochs=1.0)
    with pytest.raises(TypeError, match="epochs is '2', not an int"):
        dher.learn("dher/PointGoal-v0", epochs="2")
    with pytest.raises(TypeError, match="steps is 5.0, not an int \\(a config field of dher offline\\)"):
        dher.learn_offline("no-such.hdf5", steps=5.0)
    # a value out of range is named by the keyword written, not by the CLI's flag
    with pytest.raises(ValueError, match="^epochs must be an integer >= 1, got 0$"):
        dher.learn("dher/PointGoal-v0", epochs=0)
    with pytest.raises(ValueError, match="^dh_bootstrap once needs a learner with a decayed head: algo ddpg, not td3$"):
        dher.learn("dher/PointGoal-v0", correction="decayed", dh_bootstrap="once", algo="td3")
    with pytest.raises(ValueError, match="^steps must be an integer >= 1, got 0$"):
        dher.learn_offline("no-such.hdf5", steps=0)
    with pytest.raises(TypeError, match="learn takes the env as its first argument .* not env_id="):
        dher.learn("dher/PointGoal-v0", env_id="FetchPush-v4")
    with pytest.raises(GoalEnvError, match="^the dher.envs.goal.PointGoalEnv instance given to dher.learn has no time limit: "
                                           "pass max_episode_steps=T$"):  # the whole message (a flag was garbled)
        dher.learn(PointGoalEnv())  # made without gymnasium.make and without a TimeLimit: copies, but no T
    with pytest.raises(TypeError, match="env must be"):
        dher.learn(3)
    assert gym  # noqa


def test_an_instance_trains_with_its_own_time_limit_and_kwargs(tmp_path):
    import json

    import gymnasium as gym

    import dher

    tiny = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1,
                n_workers=1, torch_threads=1, progress=False)
    cases = [(gym.make("dher/PointGoal-v0", max_episode_steps=7), 7, 0.2, False),  # no kwargs: the limit alone
             (gym.make("dher/PointGoal-v0", max_episode_steps=9, step_size=0.05), 9, 0.05, False),
             (gym.wrappers.RescaleAction(gym.make("dher/PointGoal-v0"), -0.5, 0.5), 20, 0.2, True)]
    for i, (env, horizon, step, clipped) in enumerate(cases):
        r = dher.learn(env, run_dir=tmp_path / f"run{i}", **tiny)
        assert json.loads((r.run_dir / "run.json").read_text())["horizon"] == horizon  # not the id's 20
        made = gym.make(json.loads((r.run_dir / "config.json").read_text())["env_id"])
        assert made.spec.max_episode_steps == horizon and made.unwrapped.step_size == step
        assert ("RescaleAction" in str(made)) == clipped  # the user's wrapper is kept
        made.close()
    plain = gym.make("dher/PointGoal-v0")
    assert dher.learn(plain, run_dir=tmp_path / "plain", **tiny).run_dir.joinpath("config.json").read_text().count(
        '"env_id": "dher/PointGoal-v0"') == 1  # as registered: the id itself, nothing registered


def test_the_same_registered_instance_is_taken_again_and_a_longer_t_than_a_factorys_is_refused(tmp_path):
    import dataclasses

    import numpy as np
    import pytest

    import dher
    from dher.api import _as_registered

    tiny = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1,
                n_workers=1, torch_threads=1, progress=False)
    env = gym.make("dher/PointGoalPositive-v0")  # registered with kwargs: the id itself is recorded
    r = dher.learn(env, run_dir=tmp_path / "pos", **tiny)
    assert dher.load(r.run_dir, env=env).predict({"observation": np.zeros(4), "desired_goal": np.zeros(2)})[0].shape == (2,)
    assert dher.evaluate(r.run_dir, episodes=1, env="dher/PointGoalPositive-v0")["episodes"] == 1
    with pytest.raises(ValueError, match="which dher makes itself: leave env out"):
        dher.load(r.run_dir, env=gym.make("dher/PointGoal-v0"))
    # a spec whose kwargs hold an array cannot be compared: taken as changed, copied from its spec
    spec = dataclasses.replace(gym.registry["dher/PointGoal-v0"], kwargs={"step_size": np.array([0.2, 0.2])})
    gym.register("arr/Point-v0", entry_point=spec.entry_point, kwargs={"step_size": np.array([0.2, 0.2])},
                 max_episode_steps=20)
    try:
        assert not _as_registered(dataclasses.replace(spec, id="arr/Point-v0"))
    finally:
        gym.registry.pop("arr/Point-v0")
    short = gym.make("dher/PointGoal-v0", max_episode_steps=7)
    with pytest.raises(ValueError, match="ends its episodes at 7 steps .* max_episode_steps=20 cannot hold"):
        dher.learn(short, max_episode_steps=20, **tiny)
    assert json.loads((dher.learn(short, max_episode_steps=5, run_dir=tmp_path / "t5", **tiny).run_dir
                       / "run.json").read_text())["horizon"] == 5  # a shorter T holds


class _Unrecorded(gym.Wrapper):
    """A wrapper that records no constructor arguments, so gymnasium cannot remake it from the spec."""

    def __init__(self, env, scale):
        super().__init__(env)
        self.scale = scale


def test_an_instance_that_cannot_be_remade_from_its_spec_asks_for_a_factory():
    import pytest

    import dher

    with pytest.raises(ValueError, match="cannot make copies of this env from its spec .*pass a factory"):
        dher.learn(_Unrecorded(gym.make("dher/PointGoal-v0"), 2.0), epochs=1)


FACTORY_RUN = """
import sys, dher
from dher.envs.goal import PointGoalEnv
from gymnasium.wrappers import TimeLimit
mode, run = sys.argv[1], sys.argv[2]
def other():  # another factory, made first in this process: it must never stand in for the run's env
    return TimeLimit(PointGoalEnv(step_size=0.05), max_episode_steps=50)
def same():
    return TimeLimit(PointGoalEnv(), max_episode_steps=20)
TINY = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1, n_workers=1,
            torch_threads=1, progress=False)
if mode == "train":
    dher.learn(same, run_dir=run, **TINY)
elif mode == "train-bare":  # a factory with no time limit of its own: dher.learn's max_episode_steps gives T
    dher.learn(PointGoalEnv, run_dir=run, max_episode_steps=20, **TINY)
elif mode == "reload-bare":  # the same factory given again: the run's T, not "a time limit of None steps"
    print("evaluated:", dher.evaluate(run, episodes=2, env=PointGoalEnv)["episodes"])
    print("resumed:", len(dher.resume(run, env=PointGoalEnv, epochs=2).history))
else:
    dher.learn(other, run_dir=run + "-other", **TINY)
    try:
        dher.evaluate(run, episodes=1)
    except ValueError as exc:
        print("refused:", exc)
    try:
        dher.evaluate(run, episodes=1, env=other)
    except ValueError as exc:
        print("refused:", exc)
    print("evaluated:", dher.evaluate(run, episodes=2, env=same)["episodes"])
    print("loaded:", dher.load(run, env=same).predict({"observation": [0.0] * 4, "desired_goal": [0.5, 0.5]})[0].shape)
    print("resumed:", len(dher.resume(run, env=same, epochs=2).history))
"""


def test_a_run_trained_on_a_factory_is_rebuilt_in_a_new_process_only_from_the_env_given(tmp_path):
    """A factory's run names an id that exists only in the process that trained it: in a new
    process load / evaluate / resume need the env again (env=); without it, or with an env of
    another time limit, one clear error, and never another factory's env in its place."""
    import subprocess
    import sys

    script = tmp_path / "factory_run.py"
    script.write_text(FACTORY_RUN)
    run = str(tmp_path / "run")
    subprocess.run([sys.executable, str(script), "train", run], check=True, capture_output=True, cwd=tmp_path)
    got = subprocess.run([sys.executable, str(script), "reload", run], check=True, capture_output=True, text=True,
                         cwd=tmp_path)
    lines = got.stdout.splitlines()
    assert lines[0].startswith(f"refused: {run} was trained on an env given to dher.learn as a factory")
    assert "pass it again, env=..., to load, evaluate or resume" in lines[0]
    assert lines[1] == f"refused: the env given has a time limit of 50 steps; {run} was trained with T = 20"
    assert lines[2:] == ["evaluated: 2", "loaded: (2,)", "resumed: 2"]
    bare = str(tmp_path / "bare")
    subprocess.run([sys.executable, str(script), "train-bare", bare], check=True, capture_output=True, cwd=tmp_path)
    got = subprocess.run([sys.executable, str(script), "reload-bare", bare], capture_output=True, text=True,
                         cwd=tmp_path)
    assert got.stdout.splitlines() == ["evaluated: 2", "resumed: 2"], got.stderr
    cli = subprocess.run([sys.executable, "-m", "dher", "evaluate", bare, "--episodes", "1"], capture_output=True,
                         text=True, cwd=tmp_path)
    assert cli.returncode == 2 and "the command line cannot give it: evaluate, load or resume the run from Python, " \
        f"dher.evaluate('{bare}', env=<the same factory or env>)" in cli.stderr, cli.stderr


def _rollouts(env_id: str, act, episodes: int, flat: bool, seed: int = 12345) -> None:
    """Episodes of ``act(obs, k)`` from the seeds dher.evaluate uses, on the offline evaluation env
    (``flat``: a goal env flattened to [observation, desired_goal]) or on the env itself (its dicts)."""
    import gymnasium as gym

    from dher.offline.train import make_offline_env

    env = make_offline_env(env_id) if flat else gym.make(env_id)
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(act(obs, k))
            done = term or trunc
    env.close()


def test_an_offline_policy_predicts_what_its_evaluation_does(tmp_path, monkeypatch):
    """dher.load (and the result's predict) of an offline run feed the learner exactly the inputs
    the run's own evaluation feeds it, step by step from the same seeds (so the same actions and
    episodes), for each mode: not goal-conditioned, goal-conditioned on states, on the env's own
    goals; from the env's dicts and from the flattened observations."""
    import numpy as np
    import pytest

    import dher
    from dher.offline.agents import BehaviourClone
    from dher.offline.generate import point_dataset, point_goal_dataset

    fed = []
    act = BehaviourClone.act
    monkeypatch.setattr(BehaviourClone, "act", lambda self, x: (fed.append(x.numpy().copy()), act(self, x))[1])

    def same_inputs(run, policy_act, flat):
        fed.clear()
        dher.evaluate(run, episodes=2)
        evaluation = list(fed)
        fed.clear()
        _rollouts("dher/PointGoal-v0", policy_act, 2, flat)
        assert len(fed) == len(evaluation) == 40  # 2 episodes of T = 20
        for a, b in zip(evaluation, fed):
            np.testing.assert_allclose(a, b, atol=1e-6)

    small = dict(steps=30, eval_every=30, eval_episodes=1, final_episodes=1, pi_hidden=16, torch_threads=1,
                 progress=False)
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    r = dher.learn_offline(data, algo="bc", run_dir=tmp_path / "off", **small)
    policy = dher.load(r.run_dir)
    for flat in (True, False):
        same_inputs(r.run_dir, lambda o, k: policy.predict(o)[0], flat)
    obs = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)  # a batch: one action a row
    batch, state = r.predict(obs)
    assert state is None and batch.shape == (5, 2)
    np.testing.assert_allclose(batch[2], policy.predict(obs[2])[0], atol=1e-6)
    with pytest.raises(ValueError, match="not goal-conditioned: leave goal out"):
        policy.predict(obs[0], goal=obs[0])
    with pytest.raises(ValueError, match="takes 6-dim observations, got 4"):
        policy.predict(obs[0, :4])
    with pytest.raises(ValueError, match="the observation holds NaN or inf"):
        policy.predict(np.where(np.arange(6) == 3, np.nan, obs[0]))
    # goal-conditioned on states: the evaluation's goal k is example_goal(its seed)
    gc = dher.learn_offline(data, algo="bc", goal_conditioned=True, run_dir=tmp_path / "gc", **small)
    gpol = dher.load(gc.run_dir)
    same_inputs(gc.run_dir, lambda o, k: gpol.predict(o, goal=gpol.example_goal(12345 + k))[0], False)
    with pytest.raises(ValueError, match="goal-conditioned on states: pass goal="):
        gpol.predict(obs[0])
    with pytest.raises(ValueError, match="3 goals for 5 observations"):
        gpol.predict(obs, goal=obs[:3])
    with pytest.raises(ValueError, match="takes 6-dim goals"):
        gpol.predict(obs[0], goal=1.0)
    # the env's own goals (a Minari folder of goal dicts): the dict observation, or its flat form
    folder = point_goal_dataset(tmp_path / "goals", episodes=20, seed=0)
    ge = dher.learn_offline(folder, algo="bc", goal_conditioned=True, run_dir=tmp_path / "ge", **small)
    epol = dher.load(ge.run_dir)
    for flat in (True, False):
        same_inputs(ge.run_dir, lambda o, k: epol.predict(o)[0], flat)
    d = {"observation": obs[0, :4], "achieved_goal": obs[0, :2], "desired_goal": obs[0, 4:]}
    np.testing.assert_allclose(epol.predict(d)[0], epol.predict(obs[0])[0], atol=1e-6)
    np.testing.assert_allclose(ge.predict(d)[0], epol.predict(d)[0], atol=1e-6)
    with pytest.raises(ValueError, match="takes the env's own goal"):
        epol.predict(d, goal=obs[0, 4:])
    with pytest.raises(ValueError, match="only a policy goal-conditioned on states"):
        epol.example_goal()
    with pytest.raises(ValueError, match="is an offline run: its env is its dataset's"):
        dher.load(ge.run_dir, env="dher/PointGoal-v0")


def test_offline_and_online_runs_evaluate_alike_and_refuse_the_others_resume(tmp_path):
    import pytest

    import dher
    from dher.offline.generate import point_dataset

    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    r = dher.learn_offline(data, algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1, pi_hidden=8,
                           torch_threads=1, progress=False, run_dir=tmp_path / "off")
    with pytest.raises(ValueError, match="is an offline run: dher.resume_offline\\(run_dir, steps=...\\) continues it"):
        dher.resume(r.run_dir, epochs=2)
    online = dher.learn("dher/PointGoal-v0", epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1,
                        n_test_rollouts=1, n_workers=1, torch_threads=1, progress=False, run_dir=tmp_path / "on")
    # one evaluation dict for both kinds: success_rate and mean_return (offline: beside its own names)
    off_ev, on_ev = dher.evaluate(r.run_dir, episodes=2), dher.evaluate(online.run_dir, episodes=2)
    assert {"success_rate", "mean_return", "episodes", "diverged"} <= set(off_ev) & set(on_ev)
    assert off_ev["success_rate"] == off_ev["success"] and off_ev["mean_return"] == off_ev["return_mean"]
    # each names the log it scored, so a table can tell an evaluation of an earlier training of the folder
    from dher.core.runio import log_digest

    assert off_ev["log_sha256"] == log_digest(r.run_dir) and on_ev["log_sha256"] == log_digest(online.run_dir)
    assert len(on_ev["log_sha256"]) == 64 and on_ev["log_sha256"] != off_ev["log_sha256"]
    with pytest.raises(ValueError, match="is an online run: dher.resume\\(run_dir, epochs=...\\) continues it"):
        dher.resume_offline(online.run_dir, steps=4)


def test_learn_offline_warns_when_the_cloning_outlasts_the_steps(tmp_path):
    """BRAC clones the behaviour for bc_steps on top of steps (300,000 by default): a short run
    asked for from Python says so before it starts (the warning is raised as an error here, so
    nothing trains), and a run whose cloning is shorter than its steps is not warned about."""
    import warnings

    import pytest

    import dher
    from dher.offline.generate import point_dataset

    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="learn_offline")
        with pytest.raises(UserWarning, match="learn_offline: 300,000 steps of behaviour cloning, then 100 steps of "
                                              "brac .*: 300,100 gradient steps in all; the behaviour cloning"):
            dher.learn_offline(data, steps=100, warm_start=50, run_dir=tmp_path / "a", progress=False)
    assert not (tmp_path / "a").exists()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        r = dher.learn_offline(data, steps=4, bc_steps=2, warm_start=2, eval_every=4, eval_episodes=1, final_episodes=1,
                               pi_hidden=8, q_hidden=8, torch_threads=1, run_dir=tmp_path / "b", progress=False)
    assert r.history[-1]["step"] == 4 and not [w for w in seen if "learn_offline" in str(w.message)]


def test_an_offline_policy_loads_from_its_checkpoint_alone(tmp_path):
    """dher.load of an offline run needs no dataset (the checkpoint keeps the policy's inputs);
    evaluate, which scores with the dataset's reference returns, says the dataset is gone; an
    older checkpoint without those inputs falls back to reading the dataset."""
    import numpy as np
    import pytest

    import dher
    from dher.core import runio
    from dher.offline.datasets import DatasetError
    from dher.offline.generate import point_dataset

    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    r = dher.learn_offline(data, algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1, pi_hidden=8,
                           torch_threads=1, progress=False, run_dir=tmp_path / "off")
    obs = np.random.default_rng(0).normal(size=(4, 6)).astype(np.float32)
    data.rename(tmp_path / "moved.hdf5")
    # the policy needs only the checkpoint: it loads and acts as the trained one without the dataset
    np.testing.assert_array_equal(dher.load(r.run_dir).predict(obs)[0], r.predict(obs)[0])
    with pytest.raises(DatasetError, match=r"point.hdf5: no such file \(.*was trained on this dataset: resuming "
                                           r"or evaluating the run, or loading a policy from a checkpoint older"):
        dher.evaluate(r.run_dir, episodes=1)  # scores need the dataset's reference returns
    # a checkpoint written before the policy's inputs were kept in it: load reads the dataset again
    path = r.run_dir / runio.CHECKPOINT
    state = runio.load_checkpoint(r.run_dir)
    del state["policy_inputs"]
    runio.atomic_torch_save(state, path)
    with pytest.raises(DatasetError, match="was trained on this dataset"):
        dher.load(r.run_dir)
    (tmp_path / "moved.hdf5").rename(data)
    np.testing.assert_allclose(dher.load(r.run_dir).predict(obs)[0], r.predict(obs)[0], atol=1e-6)


@pytest.mark.parametrize("algo", ["brac", "bcq", "bear"])
def test_every_offline_learner_loads_from_its_checkpoint_as_trained(tmp_path, algo):
    """BRAC (with its cloned behaviour), BCQ and BEAR (sampled candidate actions) rebuilt from the
    checkpoint alone act as the trained learner, on the env's own goals, under the same torch seed."""
    import numpy as np
    import torch

    import dher
    from dher.offline.generate import point_goal_dataset

    folder = point_goal_dataset(tmp_path / "goals", episodes=10, seed=0)
    r = dher.learn_offline(folder, algo=algo, goal_conditioned=True, steps=4, bc_steps=2, warm_start=2, eval_every=4,
                           eval_episodes=1, final_episodes=1, pi_hidden=8, q_hidden=8, vae_hidden=8, torch_threads=1,
                           progress=False, run_dir=tmp_path / algo)
    loaded = dher.load(r.run_dir)
    obs = {"observation": np.zeros((3, 4), np.float32), "achieved_goal": np.zeros((3, 2), np.float32),
           "desired_goal": np.ones((3, 2), np.float32)}
    torch.manual_seed(0)
    want = r.predict(obs)[0]
    torch.manual_seed(0)
    np.testing.assert_array_equal(loaded.predict(obs)[0], want)
    for part in type(loaded.agent)._parts:  # every network, weight by weight (optimisers aside)
        net, again = getattr(r.policy.agent, part), getattr(loaded.agent, part)
        if isinstance(net, torch.nn.Module):
            assert all(torch.equal(x, y) for x, y in zip(net.state_dict().values(), again.state_dict().values())), part


def test_the_readme_python_block_runs_as_written(tmp_path, monkeypatch, capsys):
    readme = DOC.parents[1] / "README.md"
    block = re.search(r"## From Python\n\n```python\n(.*?)```", readme.read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md From Python", "exec"), {})
    assert (tmp_path / "runs" / "readme-point" / "checkpoint.pt").exists()
    assert len(runio_rows(tmp_path / "runs" / "readme-point")) == 3  # resumed to 3 epochs
    assert (tmp_path / "runs" / "readme-offline" / "final.json").exists()


def runio_rows(run):
    from dher.core import runio

    return runio.read_csv(run / "progress.csv")


def test_the_env_given_again_must_be_the_one_the_run_was_trained_on(tmp_path):
    """run.json records what an instance given to dher.learn was made from (id, kwargs, T) and the
    sizes of its spaces; load / evaluate / resume refuse an env given again that differs (another
    kwarg would silently score another task; other sizes used to blame the checkpoint)."""
    import json

    import dher

    tiny = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1,
                n_workers=1, torch_threads=1, progress=False)
    run = tmp_path / "run"
    dher.learn(gym.make("dher/PointGoal-v0", step_size=0.1), run_dir=run, **tiny)
    made = json.loads((run / "run.json").read_text())["env_made_from"]
    assert made == {"id": "dher/PointGoal-v0", "kwargs": {"step_size": 0.1}, "max_episode_steps": 20,
                    "dims": [4, 2, 2], "class": "dher.envs.goal.PointGoalEnv"}
    with pytest.raises(ValueError, match=r"the env given is dher/PointGoal-v0 with kwargs \{'step_size': 0.3\} and "
                                         r"T = 20; .* was trained on dher/PointGoal-v0 with kwargs \{'step_size': 0.1\}"):
        dher.evaluate(run, episodes=1, env=gym.make("dher/PointGoal-v0", step_size=0.3))
    with pytest.raises(ValueError, match=r"the env given has observation, goal and action sizes \[\d+, \d+, \d+\]; "
                                         r".* was trained on an env with \[4, 2, 2\]"):
        dher.load(run, env=gym.make("dher/RiskyLine-v0"))
    assert dher.evaluate(run, episodes=2, env=gym.make("dher/PointGoal-v0", step_size=0.1))["episodes"] == 2
    assert len(dher.resume(run, env=gym.make("dher/PointGoal-v0", step_size=0.1), epochs=2).history) == 2
    # an instance's own time limit bounds T, as a factory's does (it used to run longer episodes)
    with pytest.raises(ValueError, match="ends its episodes at 20 steps .* max_episode_steps=50 cannot hold"):
        dher.learn(gym.make("dher/PointGoal-v0"), run_dir=tmp_path / "long", max_episode_steps=50, **tiny)


def test_an_instance_with_another_reward_is_refused_on_resume_and_warned_on_evaluate(tmp_path):
    """An instance given again with another distance threshold probes the same goals (same seed)
    but rewards them otherwise: a resume would train on another reward, refused; an evaluation
    warns (it scores another task); the env it was trained on resumes.  Its class and sizes are
    the run's, so nothing else told them apart."""
    import dher
    from dher.envs.goal import PointGoalEnv

    run = tmp_path / "r"
    tiny = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1,
                n_workers=1, torch_threads=1, progress=False)
    dher.learn(PointGoalEnv(distance_threshold=0.15), run_dir=run, max_episode_steps=20, **tiny)
    with pytest.raises(ValueError, match=r"compute_reward gives other rewards than when .* on the same \d+ pairs of "
                                         r"probed goals: its reward changed .*resuming would train on another reward"):
        dher.resume(run, env=PointGoalEnv(distance_threshold=0.6), epochs=2)
    with pytest.warns(UserWarning, match="this scores the policy on that other task"):
        dher.evaluate(run, episodes=1, env=PointGoalEnv(distance_threshold=0.6))
    assert len(dher.resume(run, env=PointGoalEnv(distance_threshold=0.15), epochs=2).history) == 2
