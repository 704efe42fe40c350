"""Regression: short runs of every learner, correction and selector, online and offline, give
the numbers recorded before the refactor of issue 11 (one interface for corrections and
learners), recorded at commit b000345.  Each run's fingerprint: the sum of the actor's (offline:
every network's) weights, the critic's, and the last logged Q, loss and success or return.

On a CPU of the kind they were recorded on (:func:`cpu_kind`: torch's capability and the CPU's
vendor, 'AVX512 GenuineIntel') the numbers must be equal to the last bit; elsewhere matrix
kernels round differently and the differences grow through training, so a relative 1e-5 is
allowed there (on an AVX2 CPU FetchReach's last critic loss differs by 2.3e-6 relative; on an AMD
EPYC with AVX512, measured 2026-12-20, ddpg-her's actor sum was -6.963331997 against the recorded
-6.963331854, 2e-8 relative; a change of behaviour moves these numbers by far more).  Cases added
later name their CPU kind in ``RECORDED_ON``.  ``scripts/fingerprints.py`` records,
compares and prints these numbers (a refactor records them before and after, on one machine,
and compares them to the last bit).

The CHER + DH and MEP cases pin the selector readings they were recorded with (``cher_graph``
symmetric, ``mep_score_stored`` false); ``ddpg-cher`` and ``ddpg-mep-scored`` have today's.
The DH cases pin ``dh_frame="shifted"``, Decayed-HER's default when they were recorded; the literal
frame, the default since, has its own fingerprint, recorded when it became the default.
"""

import contextlib
import io
import json
import tempfile

import pytest
import torch

def cpu_kind() -> str:
    """torch's CPU capability and the CPU's vendor (``/proc/cpuinfo``'s ``vendor_id``): two CPUs
    with one capability but of two vendors run other kernels (AMD's AVX512 rounds otherwise than
    Intel's)."""
    vendor = ""
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo") as fh:
            vendor = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("vendor_id")), "")
    return f"{torch.backends.cpu.get_cpu_capability()} {vendor}".strip()


RECORDED_CPU = 'AVX512 GenuineIntel'
RECORDED = {
    'ddpg-her': [-6.963331853825366, 4.619090489853988, -0.30960026383399963, 0.31070614606142044, 0.0],
    'ddpg-archer': [-6.96669674347504, 4.822267438648851, -0.30933402106165886, 0.801675334572792, 0.0],
    'ddpg-filtered': [-6.901698155706981, 5.400552140199579, -0.33627979705731076, 0.4673583929737409, 0.0],
    # BHER as its public code runs it (issue 13), recorded when it replaced the former loss-weight variant,
    # whose fingerprint was [-6.984904276294401, 4.612751683758688, -0.30880069484313327, 0.30276329442858696, 0.0]
    'ddpg-bher': [-6.963333755818894, 4.618951902957633, -0.30960433433453244, 0.3106880411505699, 0.0],
    'ddpg-dh': [-6.898078094207449, 4.843118255230365, -0.3150097467005253, 35.2671537399292, 0.0],
    'ddpg-dh-mixture-mean': [-6.931235724448925, 4.965890729421517, -0.3244423208137353, 3.1151813566684723, 0.0],
    'td3-dh': [-6.338549576990772, 4.880534011957934, -0.32143619656562805, 75.74902264277141, 0.0],
    'ddpg-cher-dh': [-7.101683740358567, 5.150931043201126, -0.34472645819187164, 56.94232686360677, 0.0],
    'ddpg-mep': [-7.099714593990939, 4.4583989038656, -0.3332821950316429, 0.35687650243441266, 0.0],
    'fetchreach-her': [-1.6829102651390713, 0.005184878449654207, -0.08391099656000733, 0.3622984830290079, 0.0],
    'off-bc': [35.2411233971543, -20.0, 0.0],
    'off-brac': [-442.1432141397806, -20.0, -0.9388258457183838],
    'off-gc-dh': [-347.881757139942, -20.0, -1.3447600603103638],
    # the literal frame (dher's default reading since issue 13's readings study), recorded when it became the default
    'ddpg-dh-literal': [-6.999883842392592, 3.8439161038259044, -0.2866026858488719, 0.25182652845978737, 0.0],
    # BCQ / BEAR as their public code runs them (2026-12-21: BCQ's VAE loss weighting and 100 candidates when
    # acting; BEAR's raw-action MMD, target actor and mean-over-samples Q), recorded on an AMD EPYC; before,
    # off-bcq [-445.9103313691073, -20.0, -1.0737791061401367],
    # off-bear [-425.96774772972935, -20.0, -0.9847806692123413]
    # 2026-12-24: an evaluation seeds its own fork of torch's generator (it drew from training's, so the
    # step-10 evaluation moved what BCQ and BEAR learnt after it); recorded on an AMD EPYC, before,
    # off-bcq [-446.08461696317215, -20.0, -1.073785424232483],
    # off-bear [-423.05565812333646, -20.0, -0.9807190299034119]; BC, BRAC and offline DH: the same to the last bit
    'off-bcq': [-445.9752046987653, -20.0, -1.0737833976745605],
    'off-bear': [-422.42826983239564, -20.0, -0.9809039831161499],
    # paths without a fingerprint until issue 27, recorded before its refactor on an AVX2 CPU
    'ddpg-dh-once': [-6.386185097129783, 4.529731297283433, -0.18095126934349537, 0.6104144354661306, 0.0],
    'ddpg-dh-once-shifted': [-6.423573159438092, 4.5333156763226725, -0.19101379004617533, 37.16996240615845, 0.0],
    'ddpg-dh-store': [-7.607091143232537, 3.5127440494543407, -0.30263922984401387, 0.2640393003821373, 0.0],
    'td3-her': [-6.326691173147992, 4.624341675429605, -0.3084287854532401, 0.7315571953852972, 0.0],
    'ddpg-bher-multiply': [-6.963329482561676, 4.6192367606417974, -0.3095969806114833, 0.31072765837113064, 0.0],
    'off-gc-dh-penalty': [-356.0825406406694, -20.0, -1.329925537109375],
    # the public codes' CHER graph and MEP scoring at store, recorded when they became the defaults (2026-12-21)
    'ddpg-cher': [-6.896292058954714, 4.189313419745304, -0.3187273753186067, 0.3450312813123067, 0.0],
    'ddpg-mep-scored': [-7.044047572213458, 4.566905451763887, -0.3277120143175125, 0.3654518872499466, 0.0],
}
#: The CPU kind each fingerprint was recorded on, where it is not RECORDED_CPU.
RECORDED_ON = {name: 'AVX2 AuthenticAMD' for name in ('ddpg-dh-once', 'ddpg-dh-once-shifted', 'ddpg-dh-store', 'td3-her',
                                         'ddpg-bher-multiply', 'off-gc-dh-penalty')}
RECORDED_ON |= {name: 'AVX512 AuthenticAMD' for name in ('off-bcq', 'off-bear')}
RECORDED_ON.update({name: 'AVX512 AuthenticAMD' for name in ('ddpg-cher', 'ddpg-mep-scored')})

def online(**kw):
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer
    base = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=3, n_batches=4, batch_size=32, hidden=32, layers=2,
                n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1, epochs=2)
    base.update(kw)
    with tempfile.TemporaryDirectory() as d:
        t = Trainer(TrainConfig(**base), d + "/r")
        with contextlib.redirect_stdout(io.StringIO()):
            t.train()
        t.close()
        w = float(sum(p.double().sum() for p in t.agent.actor.parameters()))
        c = float(sum(p.double().sum() for p in t.agent.critic.parameters()))
        last = t.history[-1]
        return [w, c, last["q_mean"], last["critic_loss"], last["test_success"]]

def offline(**kw):
    from dher.offline.generate import point_dataset
    from dher.offline.train import OfflineConfig, OfflineTrainer
    with tempfile.TemporaryDirectory() as d:
        data = point_dataset(d + "/p.hdf5", episodes=30, seed=0)
        base = dict(dataset=str(data), steps=20, bc_steps=10, warm_start=5, eval_every=10, eval_episodes=1,
                    final_episodes=2, vae_hidden=32, torch_threads=1, progress=False, tensorboard=False, run_dir=d + "/r")
        base.update(kw)
        t = OfflineTrainer(OfflineConfig(**base))
        t.train(log=lambda *_: None)
        fin = json.loads(open(d + "/r/final.json").read())
        w = float(sum(p.double().sum() for m in vars(t.agent).values() if isinstance(m, torch.nn.Module) for p in m.parameters()))
        return [w, fin["return_mean"], t.history[-1].get("q_mean", 0.0)]


CASES = {
    "ddpg-her": lambda: online(),
    "ddpg-archer": lambda: online(correction="archer"),
    "ddpg-filtered": lambda: online(correction="filtered"),
    "ddpg-bher": lambda: online(correction="bher"),
    "ddpg-dh": lambda: online(correction="decayed", dh_frame="shifted"),
    "ddpg-dh-mixture-mean": lambda: online(correction="decayed", dh_frame="shifted", dh_density="mixture", dh_reduce="mean"),
    "td3-dh": lambda: online(algo="td3", correction="decayed", dh_frame="shifted"),
    "ddpg-cher-dh": lambda: online(selector="cher", correction="decayed", cher_candidates=32, cher_keep=16, dh_frame="shifted",
                                   cher_graph="symmetric"),
    "ddpg-dh-literal": lambda: online(correction="decayed"),
    "ddpg-mep": lambda: online(selector="mep", mep_score_stored=False),
    # CHER's directed graph and MEP's scoring at store (the public codes'; the defaults since 2026-12-21)
    "ddpg-cher": lambda: online(selector="cher", cher_candidates=32, cher_keep=16),
    "ddpg-mep-scored": lambda: online(selector="mep"),
    "fetchreach-her": lambda: online(env_id="FetchReach-v4", epochs=1, n_cycles=2, max_episode_steps=10),
    "off-bc": lambda: offline(algo="bc"),
    "off-brac": lambda: offline(algo="brac"),
    "off-gc-dh": lambda: offline(algo="brac", goal_conditioned=True, correction="decayed"),
    "off-bcq": lambda: offline(algo="bcq"),
    "off-bear": lambda: offline(algo="bear"),
    "ddpg-dh-once": lambda: online(correction="decayed", dh_bootstrap="once"),
    "ddpg-dh-once-shifted": lambda: online(correction="decayed", dh_bootstrap="once", dh_frame="shifted"),
    "ddpg-dh-store": lambda: online(correction="decayed", dh_timing="store"),
    "td3-her": lambda: online(algo="td3"),
    "ddpg-bher-multiply": lambda: online(correction="bher", bher_mode="multiply"),
    "off-gc-dh-penalty": lambda: offline(algo="brac", goal_conditioned=True, correction="decayed", dh_value_penalty=True),
}


@pytest.mark.parametrize("name", list(RECORDED))
def test_results_are_unchanged(name):
    got = CASES[name]()
    if cpu_kind() == RECORDED_ON.get(name, RECORDED_CPU):
        assert got == RECORDED[name]
    else:
        assert got == pytest.approx(RECORDED[name], rel=1e-5, abs=1e-8)
