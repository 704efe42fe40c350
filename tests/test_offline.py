"""Offline learners: hand-computed formulas (offline DH's target and m(e), BRAC's two targets,
MMD, soft clipped double Q, the tanh-Gaussian density), the goal-conditioned sampler's
invariants, errors, resume, and a learning test on the built-in env's small dataset."""

import json
from pathlib import Path
import math

import numpy as np
import pytest
import torch

from dher.offline.agents import (BRAC, BehaviourClone, OfflineAgentConfig, mmd_laplacian, offline_dh_target,
                                 soft_clipped_q)
from dher.offline.datasets import Trajectory, trajectories_to_d4rl, write_d4rl
from dher.offline.generate import point_dataset
from dher.offline.nets import TanhGaussianPolicy
from dher.offline.replay import OfflineBatch, OfflineReplay, goal_distance, segment_log_ratio, segment_m
from dher.offline.train import OfflineConfig, OfflineTrainer
from dher.core.runio import read_csv


def test_offline_dh_target_by_hand():
    # r = 1, eta = 10, gamma = 0.9, alpha = 0.1, m = 0.5:
    # paper's r~ = m r - (1 - m)(gamma eta + alpha) = 0.5 - 0.5 * 9.1 = -4.05; y = r~ + gamma eta = 4.95
    t = lambda *v: torch.tensor(v)  # noqa: E731
    # the second argument is the bootstrap mask 1 - terminal: the third row ends in a terminal
    y = offline_dh_target(t(1.0, 1.0, 1.0), t(1.0, 1.0, 0.0), t(10.0, 10.0, 10.0), t(0.5, 1.0, 0.5), 0.9, 0.1)
    np.testing.assert_allclose(y.numpy(), [4.95, 10.0, 0.5 - 0.05], rtol=1e-6)
    # m = 1 is the plain target; m -> 0 leaves only the penalty -alpha
    assert float(offline_dh_target(t(1.0), t(1.0), t(10.0), t(0.0), 0.9, 0.1)) == pytest.approx(-0.1)


def test_segment_log_ratio_by_hand():
    # log pi(a | s, g) = -(a - g)^2; rows: (g_h, g_o) = (1, 0) and (0, 1); actions 0.5, 1.0 (third masked)
    def log_prob(x, a):
        return -((a[:, 0] - x[:, 1]) ** 2)

    seg_obs = torch.zeros(2, 3, 1)
    seg_act = torch.tensor([[0.5, 1.0, 7.0], [0.5, 1.0, 7.0]]).unsqueeze(-1)
    mask = torch.tensor([[True, True, False], [True, True, False]])
    lr = segment_log_ratio(log_prob, seg_obs, seg_act, mask, torch.tensor([[1.0], [0.0]]), torch.tensor([[0.0], [1.0]]))
    # row 0: (-(0.25) + 0.25) + (-(0) + 1) = 1; row 1: the negative
    np.testing.assert_allclose(lr.numpy(), [1.0, -1.0], atol=1e-6)


def _line_trajs(n=3, t=5):
    trajs = []
    for i in range(n):
        obs = np.stack([np.arange(t + 1, dtype=np.float32) + 10 * i, np.zeros(t + 1, np.float32)], 1)
        trajs.append(Trajectory(obs, np.full((t, 1), 0.1 * i, np.float32), np.full(t, float(i), np.float32),
                                np.zeros(t, bool), np.r_[np.zeros(t - 1, bool), True]))
    return trajs


def test_goal_sampler_invariants():
    rep = OfflineReplay(_line_trajs(), goal_conditioned=True, relabel_p=0.5, window=3, goal_top_frac=0.33,
                        goal_tol=1e-3, goal_reward_weight=2.0)
    b = rep.sample(4000, np.random.default_rng(0))
    h = b.relabelled
    assert 0.45 < h.mean() < 0.55
    # original goals come from the best trajectory (return 2 * 5): its states, normalised
    pool = rep.normalize(_line_trajs()[2].observations)
    assert all(np.isclose(pool, g).all(1).any() for g in b.g_orig[:50])
    np.testing.assert_array_equal(b.g[~h], b.g_orig[~h])
    np.testing.assert_array_equal(b.g[h], b.g_hind[h])
    # a hindsight goal is the state L = 1..window steps later in the same trajectory, L = mask length
    seg_len = b.seg_mask.sum(1)
    assert seg_len[h].min() == 1 and seg_len[h].max() == 3 and (seg_len[~h] == 0).all()
    s_t = b.obs[h]
    np.testing.assert_allclose((b.g_hind[h] - s_t)[:, 0] * rep.std[0], seg_len[h], rtol=1e-4)
    # segments never leave their trajectory and index consecutive steps from t
    idx = b.seg_idx[h]
    assert (rep.traj_id[idx] == rep.traj_id[idx[:, :1]]).all()
    # reward = external (the trajectory index) + 2 * goal signal; reached exactly when L = 1
    ext = rep.rew[idx[:, 0]]
    np.testing.assert_allclose(b.reward[h], ext + 2.0 * np.where(seg_len[h] == 1, 0.0, -1.0))


def test_segment_m_uses_the_policy_and_clips():
    rep = OfflineReplay(_line_trajs(), goal_conditioned=True, relabel_p=1.0, window=2)
    b = rep.sample(64, np.random.default_rng(1))
    m = segment_m(lambda x, a: torch.zeros(len(x)), rep, b, clip=0.99)  # equal densities: ratio 1, clipped
    np.testing.assert_allclose(m, 0.99)
    m = segment_m(lambda x, a: -10.0 * x[:, -2], rep, b, clip=0.99)  # depends on the goal's first dim
    expect = np.minimum(np.exp(-10.0 * (b.g_hind[:, 0] - b.g_orig[:, 0]) * b.seg_mask.sum(1)), 0.99)
    np.testing.assert_allclose(m, expect, rtol=1e-4)
    # a strongly goal-dependent density: the log-ratio is about -1e4 per unit of goal gap, so m
    # underflows to exactly 0 unless floored
    steep = lambda x, a: -1e4 * x[:, -2]  # noqa: E731
    lr = -1e4 * (b.g_hind[:, 0] - b.g_orig[:, 0]).astype(np.float64) * b.seg_mask.sum(1)
    assert (lr < -200).any() and segment_m(steep, rep, b, clip=0.99).min() == 0.0
    m = segment_m(steep, rep, b, clip=0.99, floor=1e-3)
    np.testing.assert_allclose(m, np.clip(np.exp(lr), 1e-3, 0.99), rtol=1e-4)


def test_brac_targets_v_p_and_dh_rows():
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(gamma=0.9, alpha=0.5, q_hidden=16, pi_hidden=16)
    beh = BehaviourClone(2, 1, 1.0, cfg)
    agent = BRAC(3, 2, 1, 1.0, cfg, beh)
    n = 5
    batch = OfflineBatch(x=torch.randn(n, 3), obs=torch.randn(n, 2), actions=torch.rand(n, 1) - 0.5,
                         reward=torch.ones(n), next_x=torch.randn(n, 3), next_obs=torch.randn(n, 2),
                         mask=1 - torch.tensor([0, 0, 1, 0, 0.0]))
    torch.manual_seed(1)
    y_p, _ = BRAC.target(_with(agent, "p"), batch)
    torch.manual_seed(1)
    with torch.no_grad():
        kl, a2 = agent.divergence(batch.next_x, batch.next_obs)
        eta = agent.q_t(batch.next_x, a2[0]).min(0).values
    torch.manual_seed(1)
    y_v, _ = agent.target(batch)
    np.testing.assert_allclose(y_p.numpy(), (1 + 0.9 * batch.mask * eta).numpy(), rtol=1e-5)
    np.testing.assert_allclose((y_p - y_v).numpy(), (0.9 * 0.5 * batch.mask * kl).numpy(), rtol=1e-4,
                               atol=1e-5)
    # hindsight rows take the decayed target, the others keep BRAC-v's
    m = torch.tensor([0.3, 1.0, 0.5, 0.0, 0.2])
    hind = torch.tensor([True, True, True, False, False])
    torch.manual_seed(1)
    y_dh, info = agent.target(batch.replace(decay=m, relabelled=hind))
    expect = torch.where(hind, offline_dh_target(batch.reward, batch.mask, eta, m, 0.9, 0.5), y_v)
    np.testing.assert_allclose(y_dh.numpy(), expect.numpy(), rtol=1e-5, atol=1e-5)
    # the decay raises a hindsight target exactly where m < 1 and the undecayed target is below -alpha
    y_her = batch.reward + 0.9 * batch.mask * eta
    h = hind
    assert info["dh_raised"] == pytest.approx(float(((y_her < -0.5) & (m < 1))[h].float().mean()))
    low = batch.replace(reward=torch.full((n,), -30.0), decay=m, relabelled=hind)
    torch.manual_seed(1)
    assert agent.target(low)[1]["dh_raised"] == pytest.approx(2 / 3)  # rows 0 and 2 (m < 1), not row 1 (m = 1)
    # dh_value_penalty: the decay acts on BRAC-v's value eta - alpha KL, so m = 1 rows equal BRAC-v's target
    torch.manual_seed(1)
    y_pen, _ = _with(agent, "v", dh_value_penalty=True).target(batch.replace(decay=m, relabelled=hind))
    expect = torch.where(hind, offline_dh_target(batch.reward, batch.mask, eta - 0.5 * kl, m, 0.9, 0.5), y_v)
    np.testing.assert_allclose(y_pen.numpy(), expect.numpy(), rtol=1e-5, atol=1e-5)
    assert float(y_pen[1]) == pytest.approx(float(y_v[1]), rel=1e-5)


def test_brac_update_leaves_the_cloned_behaviour_alone():
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(q_hidden=16, pi_hidden=16, warm_start=0)
    beh = BehaviourClone(2, 1, 1.0, cfg)
    agent = BRAC(2, 2, 1, 1.0, cfg, beh)
    before = [p.detach().clone() for p in beh.policy.parameters()]
    n = 8
    batch = OfflineBatch(x=torch.randn(n, 2), obs=torch.randn(n, 2), actions=torch.rand(n, 1) - 0.5,
                         reward=torch.ones(n), next_x=torch.randn(n, 2), next_obs=torch.randn(n, 2), mask=torch.ones(n))
    for step in range(3):
        agent.update(batch, step)
    assert all(p.grad is None for p in beh.policy.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, beh.policy.parameters()))
    assert all(p.requires_grad for p in beh.policy.parameters())  # cloning can still train it


def _with(agent, variant, **changes):
    import copy

    clone = copy.copy(agent)
    clone.cfg = OfflineAgentConfig(**{**agent.cfg.__dict__, "brac_variant": variant, **changes})
    return clone


def test_mmd_and_soft_clipped_q_by_hand():
    a, b = torch.zeros(1, 1, 1), torch.ones(1, 1, 1)
    # k(a,a) = k(b,b) = 1, k(a,b) = exp(-1 / (2 * 0.5)) = e^-1
    assert float(mmd_laplacian(a, b, 0.5)) == pytest.approx(math.sqrt(2 - 2 * math.exp(-1) + 1e-6), rel=1e-5)
    assert float(mmd_laplacian(a, a, 0.5)) == pytest.approx(1e-3, rel=1e-3)
    q = torch.tensor([[1.0, 4.0], [3.0, 2.0]])
    np.testing.assert_allclose(soft_clipped_q(q, 0.75).numpy(), [1.5, 2.5])


def test_tanh_gaussian_log_prob_matches_change_of_variables():
    torch.manual_seed(0)
    pi = TanhGaussianPolicy(3, 2, 2.0, hidden=8)
    x, a = torch.randn(4, 3), torch.tensor([[0.5, -1.0], [1.9, 0.0], [-0.2, 0.3], [0.0, 1.5]])
    mu, log_std = pi.net(x).chunk(2, -1)
    u = torch.atanh(a / 2.0)
    expect = (torch.distributions.Normal(mu, log_std.clamp(-5, 2).exp()).log_prob(u)
              - torch.log(2.0 * (1 - (a / 2.0) ** 2))).sum(-1)
    np.testing.assert_allclose(pi.log_prob(x, a).detach().numpy(), expect.detach().numpy(), rtol=1e-4, atol=1e-4)
    assert torch.isfinite(pi.log_prob(x, torch.full((4, 2), 2.0))).all()  # actions on the bound


@pytest.fixture(scope="module")
def point_data(tmp_path_factory):
    return point_dataset(tmp_path_factory.mktemp("point") / "point.hdf5", episodes=200, seed=0)


def _cfg(data, tmp_path, **kw):
    base = dict(dataset=str(data), algo="brac", steps=1000, bc_steps=300, warm_start=200, eval_every=500,
                eval_episodes=20, final_episodes=50, torch_threads=1, progress=False, run_dir=str(tmp_path / "run"))
    return OfflineConfig(**{**base, **kw})


def test_brac_beats_the_behaviour_on_the_point_dataset(point_data, tmp_path):
    """Behaviour: 70 % uniform random actions, 30 % noisy goal-directed; BRAC must do better."""
    tr = OfflineTrainer(_cfg(point_data, tmp_path))
    tr.train(log=lambda *_: None)
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    behaviour = final["behaviour_return_mean"]
    assert behaviour < -14.0
    assert final["return_mean"] > behaviour + 6.0, final
    assert final["success"] > 0.6
    lo, hi = final["references"]["local"]
    assert final["score_local_ref"] == pytest.approx(100 * (final["return_mean"] - lo) / (hi - lo))


@pytest.mark.parametrize("algo", ["bcq", "bear", "bc"])
def test_other_learners_train_and_resume(point_data, tmp_path, algo):
    cfg = _cfg(point_data, tmp_path, algo=algo, steps=40, warm_start=10, eval_every=20, eval_episodes=2,
               final_episodes=2)
    straight = OfflineTrainer(cfg)
    straight.train(log=lambda *_: None)
    cut = OfflineTrainer(_cfg(point_data, tmp_path, algo=algo, steps=20, warm_start=10, eval_every=20,
                              eval_episodes=2, final_episodes=2, run_dir=str(tmp_path / "cut")))
    cut.train(log=lambda *_: None)
    resumed = OfflineTrainer.resume(tmp_path / "cut", steps=40)
    (tmp_path / "cut" / "final.json").unlink()
    resumed.history[0]["wall_s"] = 1000.0  # as if the first part had taken 1000 s
    resumed.train(log=lambda *_: None)
    assert [r["step"] for r in resumed.history] == [20, 40]
    assert 1000.0 < resumed.history[1]["wall_s"] < 1100.0  # the clock counts on over the resume
    # same seeds, same sampling: resuming gives the same run as running straight through
    for a, b in zip(straight.history, resumed.history):
        assert a["return_mean"] == pytest.approx(b["return_mean"], abs=1e-6)


def test_offline_dh_runs_goal_conditioned_and_logs_m(point_data, tmp_path):
    tr = OfflineTrainer(_cfg(point_data, tmp_path, goal_conditioned=True, correction="decayed", steps=20,
                             bc_steps=5, warm_start=5, eval_every=10, eval_episodes=2, final_episodes=2))
    tr.train(log=lambda *_: None)
    row = tr.history[-1]
    assert 0.0 <= row["dh_m_mean"] <= 0.99 and 0.0 <= row["dh_m_below_1e-3"] <= 1.0
    assert 0.0 <= row["success"] <= 1.0


def test_offline_config_errors(point_data, tmp_path):
    with pytest.raises(ValueError, match="needs --algo brac --goal-conditioned"):
        OfflineTrainer(_cfg(point_data, tmp_path, correction="decayed"))
    with pytest.raises(ValueError, match="--algo must be one of bc, brac, bcq, bear"):
        OfflineTrainer(_cfg(point_data, tmp_path, algo="cql"))
    with pytest.raises(ValueError, match=r"--dh-min must be in \[0, --dh-c\)"):
        OfflineTrainer(_cfg(point_data, tmp_path, dh_min=0.99))
    with pytest.raises(ValueError, match="--env-id Hopper-v5 does not match the dataset's env dher/PointGoal-v0"):
        OfflineTrainer(_cfg(point_data, tmp_path, env_id="Hopper-v5"))
    bare = tmp_path / "bare.hdf5"
    write_d4rl(bare, trajectories_to_d4rl(_line_trajs()), {})
    with pytest.raises(ValueError, match="no env_id in the metadata"):
        OfflineTrainer(_cfg(bare, tmp_path))
    with pytest.raises(ValueError, match="observations have 2 dims but Hopper-v5 gives 11"):
        OfflineTrainer(_cfg(bare, tmp_path, env_id="Hopper-v5"))
    OfflineTrainer(_cfg(point_data, tmp_path, steps=1, warm_start=0, eval_every=1, eval_episodes=1, final_episodes=1)).train(
        log=lambda *_: None)
    with pytest.raises(FileExistsError, match="already holds a run"):
        OfflineTrainer(_cfg(point_data, tmp_path))


def test_goal_distance_is_rms():
    assert goal_distance(np.array([3.0, 4.0]), np.zeros(2)) == pytest.approx(np.sqrt(12.5))


def test_offline_compare_plans_runs_and_tabulates(point_data, tmp_path):
    import shutil

    from dher.compare.pool import execute
    from dher.compare.offline import plan, run_one
    from dher.offline.report import datasets_table, figure6, table7

    root = tmp_path / "datasets" / "point"
    root.mkdir(parents=True)
    shutil.copy(point_data, root / "point-medium.hdf5")
    with pytest.raises(FileNotFoundError, match="point-medium-replay.hdf5 is missing"):
        plan(tmp_path / "datasets", ["point"], ["medium-replay"], ["brac"], [0], {}, tmp_path / "runs")
    with pytest.raises(ValueError, match="unknown methods"):
        plan(tmp_path / "datasets", ["point"], ["medium"], ["cql"], [0], {}, tmp_path / "runs")
    small = {"steps": 10, "bc_steps": 5, "warm_start": 5, "eval_every": 5, "eval_episodes": 2, "final_episodes": 3,
             "torch_threads": 1}
    cfgs = plan(tmp_path / "datasets", ["point"], ["medium"], ["gc", "dh"], [0, 1], small, tmp_path / "runs")
    runs = execute(cfgs, run_one, jobs=1, log=lambda *_: None)
    assert len(runs) == 4
    text = table7(runs)
    finals = [json.loads((Path(r) / "final.json").read_text()) for r in runs if r.endswith(("-dh-s0", "-dh-s1"))]
    mean = np.mean([f["score_local_ref"] for f in finals])
    std = np.std([f["score_local_ref"] for f in finals])
    assert f"{mean:.1f} +- {std:.1f} (2)" in text and "built-in point env" in text and "NOT the D4RL" not in text
    assert "the paper's Table 7" not in text  # no row of the paper's for this task: no empty section
    # the DH runs' last m statistics, averaged over the two seeds
    last = [read_csv(Path(r) / "progress.csv")[-1] for r in runs if r.endswith(("-dh-s0", "-dh-s1"))]
    m_mean = np.mean([x["dh_m_mean"] for x in last])
    raised = np.mean([x["dh_raised"] for x in last])
    assert f"| point-medium | offline Decayed-HER | {m_mean:.3f} |" in text and f"| {raised:.2f} |" in text
    assert figure6(runs, "point", tmp_path / "fig6.png") and (tmp_path / "fig6.png").stat().st_size > 1000
    assert not figure6(runs, "hopper", tmp_path / "none.png") and not (tmp_path / "none.png").exists()
    assert "point-medium | 4000 | 200 |" in datasets_table(tmp_path / "datasets")
    # running the same plan again keeps the finished runs
    before = (Path(runs[0]) / "final.json").stat().st_mtime
    execute(cfgs[:1], run_one, jobs=1, log=lambda *_: None)
    assert (Path(runs[0]) / "final.json").stat().st_mtime == before
    # a longer budget resumes it, and its final score is the new last step's
    execute([{**cfgs[0], "steps": 15}], run_one, jobs=1, log=lambda *_: None)
    assert json.loads((Path(runs[0]) / "final.json").read_text())["step"] == 15
    # Table 7 never averages seeds of other settings (gc seed 0 now has 15 steps, seed 1 10) ...
    with pytest.raises(ValueError, match="are seeds of point-medium gc but differ in steps \\(15 and 10\\)"):
        table7(runs)
    dh = [r for r in runs if "-dh-" in r]
    assert "(2)" in table7(dh)
    # ... nor a final.json of another step than the budget's (a resume to more steps, cut off) ...
    cfg_path = Path(dh[1]) / "config.json"
    cfg_path.write_text(json.dumps({**json.loads(cfg_path.read_text()), "steps": 20}))
    with pytest.raises(ValueError, match="scores step 10, but .* is configured for 20 steps: it is no final score"):
        table7(dh)
    cfg_path.write_text(json.dumps({**json.loads(cfg_path.read_text()), "steps": 10}))
    # ... and a diverged run that kept an older final.json is counted once, as diverged
    (Path(dh[1]) / "diverged.json").write_text(json.dumps({"diverged": True, "what": "q is nan", "where": "step 9"}))
    one = json.loads((Path(dh[0]) / "final.json").read_text())["score_local_ref"]
    assert f"{one:.1f} +- 0.0 (1, 1 diverged)" in table7(dh)


def test_offline_cli_runs_resumes_and_reports_errors(point_data, tmp_path, capsys):
    from dher.cli import main
    from dher.compare.pool import parse_set

    run = tmp_path / "cli-run"
    args = ["offline", "--dataset", str(point_data), "--algo", "bc", "--steps", "10", "--eval-every", "5",
            "--eval-episodes", "1", "--final-episodes", "1", "--progress", "false", "--run-dir", str(run)]
    assert main(args) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 10
    assert list((run / "tb").glob("events.out.tfevents.*"))
    assert main(["offline", "--resume", str(run), "--steps", "15"]) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 15  # the step-10 score is replaced
    before = (run / "final.json").read_bytes()
    assert main(["offline", "--resume", str(run), "--steps", "15"]) == 0  # nothing to train: kept as it is
    assert (run / "final.json").read_bytes() == before
    (run / "final.json").unlink()  # killed between the last checkpoint and final.json: written on resume
    assert main(["offline", "--resume", str(run), "--steps", "15"]) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 15
    assert main(["offline", "--dataset", str(tmp_path / "missing.hdf5"), "--run-dir", str(tmp_path / "x")]) == 2
    assert "missing.hdf5: no such file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no config field 'bogus'"):
        parse_set(["bogus=1"], OfflineConfig)


def test_offline_config_sections_and_an_earlier_checkpoint(point_data, tmp_path):
    """The learner section reaches the agent by pick (q_hidden, tau were not settable before); a
    checkpoint whose config has the former name dh_clip and '' / 0 for automatic still resumes."""
    import dataclasses

    import torch

    from dher.core import runio
    from dher.core.fields import sections_of
    from dher.offline.agents import OfflineAgentConfig
    from dher.offline.train import OfflineRunConfig

    assert sections_of(OfflineConfig) == [OfflineRunConfig, OfflineAgentConfig]
    cfg = _cfg(point_data, tmp_path, algo="bc", steps=4, eval_every=2, eval_episodes=1, final_episodes=1,
               pi_hidden=8, lr_bc=1e-3, correction="her")
    tr = OfflineTrainer(cfg)
    assert tr.agent.policy.net[0].out_features == 8 and tr.agent.opt.param_groups[0]["lr"] == 1e-3
    tr.train(log=lambda *_: None)
    tr.close()
    ckpt = tmp_path / "run" / runio.CHECKPOINT
    state = runio.safe_load(ckpt)
    old = dataclasses.asdict(cfg)
    old.pop("dh_c")
    old["dh_clip"] = 0.9
    old.update(env_id="", max_episode_steps=0, run_dir="")
    state["config"] = old
    torch.save(state, ckpt)
    (tmp_path / "run" / "config.json").write_text(json.dumps(old))  # as that version wrote it too
    back = OfflineTrainer.resume(tmp_path / "run", steps=6, progress=False)
    assert (back.cfg.dh_c, back.cfg.env_id, back.cfg.max_episode_steps, back.step) == (0.9, None, None, 4)
    back.close()


def test_offline_and_online_share_one_metric_vocabulary(tmp_path):
    """An offline log of an earlier version (q_loss, pi_loss, m_mean, ...) reads under today's
    names, the online ones; today's offline learners log those names."""
    path = tmp_path / "progress.csv"
    path.write_text("step,q_loss,pi_loss,m_mean,m_at_clip,m_below_1e-3\n10,1.5,-2.0,0.25,0.5,0.0\n")
    row = read_csv(path)[0]
    assert row == {"step": 10.0, "critic_loss": 1.5, "actor_loss": -2.0, "dh_m_mean": 0.25, "dh_m_at_clip": 0.5,
                   "dh_m_below_1e-3": 0.0}


def test_the_data_note_follows_the_datasets_metadata():
    """Table 7 and the datasets table say what the data is from its own metadata, never assume it."""
    from dher.offline.report import NOT_D4RL, provenance

    local = {"recipe": "D4RL (Fu et al. 2020) regenerated locally; NOT the D4RL files"}
    d4rl = {"algorithm": "SAC", "iteration": 1000000}  # what a D4RL file's metadata looks like: no dher recipe
    point = {"recipe": "built-in point env: random and noisy goal-directed actions"}
    assert provenance([local, local]) == NOT_D4RL
    assert "did not generate" in provenance([d4rl]) and "NOT the D4RL" not in provenance([d4rl])
    assert "point env" in provenance([point]) and "NOT the D4RL" not in provenance([point])
    mixed = provenance([local, d4rl, local])
    assert mixed.startswith("Data: MIXED (2 local, 1 other of 3")
    assert "no dataset metadata" in provenance([])


def test_the_datasets_table_counts_minari_folders_too(tmp_path):
    from dher.offline.datasets import load, write_minari
    from dher.offline.generate import point_dataset
    from dher.offline.report import datasets_table

    p = point_dataset(tmp_path / "d" / "point" / "point-medium.hdf5", episodes=20, seed=0)
    ds = load(p)
    write_minari(tmp_path / "d" / "point" / "point-expert", ds.trajectories, ds.metadata)
    text = datasets_table(tmp_path / "d")
    assert "| point-medium | 400 | 20 |" in text and "| point-expert | 400 | 20 |" in text


def test_a_dataset_off_the_envs_action_scale_is_refused_and_n_by_1_rewards_train(point_data, tmp_path):
    """Actions 10x outside the env's box are refused before training, naming the dimension and the
    box (the policy can only act inside it; a likelihood clamps them to its edge); rewards and
    terminals stored (N, 1) train as (N,) (they used to fail in the first update)."""
    import shutil

    import h5py

    scaled, column = tmp_path / "scaled.hdf5", tmp_path / "column.hdf5"
    for p in (scaled, column):
        shutil.copy(point_data, p)
    with h5py.File(scaled, "a") as f:
        a = f["actions"][()]
        del f["actions"]
        f.create_dataset("actions", data=10.0 * a)
    with pytest.raises(ValueError, match=r"scaled\.hdf5: actions of dimension 0 span \[-\d+(\.\d+)?, \d+(\.\d+)?\], "
                                         r"outside dher/PointGoal-v0's action space \[-1, 1\]"):
        OfflineTrainer(_cfg(scaled, tmp_path, algo="bc"))
    with h5py.File(column, "a") as f:
        for key in ("rewards", "terminals"):
            v = f[key][()]
            del f[key]
            f.create_dataset(key, data=v[:, None])
    tr = OfflineTrainer(_cfg(column, tmp_path, algo="bcq", steps=4, warm_start=2, eval_every=4, eval_episodes=1,
                             final_episodes=1))
    tr.train(log=lambda *_: None)
    assert tr.step == 4 and np.isfinite(tr.history[-1]["return_mean"])


def test_a_reference_without_a_finite_expert_return_scores_nothing_and_the_report_says_so(point_data, tmp_path):
    """A tiny generated dataset whose expert rollouts hold no complete episode measures its local
    expert return as NaN: no local score is made from it, and Table 7 shows '-' (it used to crash
    after every run had trained, blaming a missing D4RL reference)."""
    import shutil

    import h5py

    from dher.offline.report import table7

    data = tmp_path / "point-noexpert.hdf5"
    shutil.copy(point_data, data)
    with h5py.File(data, "a") as f:
        f["metadata"].attrs["local_random_return"] = -20.0
        f["metadata"].attrs["local_expert_return"] = float("nan")
    tr = OfflineTrainer(_cfg(data, tmp_path, algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1))
    assert tr.references()["local"] is None
    tr.train(log=lambda *_: None)
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    assert "score_local_ref" not in final and final["references"]["local"] is None
    text = table7([str(tmp_path / "run")])
    assert "| point-noexpert | - | - |" in text  # the data and the run: no local score
