"""Run configuration: one dataclass, whose field docs are the CLI help.

Defaults are the paper's Table 3 (epochs 50, cycles M = 50, N = 40 updates, batch 256,
|R| = 1e6, T from the env) and the reference HER's DDPG settings (OpenAI baselines
``her/experiment/config.py``), with 5 virtual workers as in the paper's runs (section
4.1.1: "each test runs with 5 CPU workers ... 2 rollouts for each worker").
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from typing import Any


def doc(text: str, default: Any) -> Any:
    return field(default=default, metadata={"help": text})


def flag(name: str) -> str:
    """The command-line flag of a config field: ``lr_actor`` -> ``--lr-actor``."""
    return "--" + name.replace("_", "-")


def require(cfg: Any, name: str, ok: bool, allowed: str) -> None:
    """Raise ``ValueError('--name must be <allowed>, got <value>')`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{flag(name)} must be {allowed}, got {getattr(cfg, name)!r}")


def choice(cfg: Any, name: str, options: tuple[str, ...]) -> None:
    value = getattr(cfg, name)
    if value not in options:
        raise ValueError(f"{flag(name)} must be one of {', '.join(options)}, got {value!r}")


def check_finite_fields(cfg: Any) -> None:
    """Every float field of a config dataclass must be a finite number (NaN and inf are refused:
    they would run to NaN losses and, on some envs, to a perfect-looking success rate)."""
    import math

    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{flag(f.name)} must be a finite number, got {v}")


@dataclass
class TrainConfig:
    env_id: str = doc("Gymnasium id of a goal env (e.g. FetchPush-v4, PointMaze_UMaze-v3, parking-v0, "
                      "dher/PointGoal-v0, or MODULE:ID for an env that MODULE registers)", "FetchPush-v4")
    env_module: str = doc("a module to import first, which registers your own goal env (e.g. mypkg.envs)", "")
    success_key: str = doc("info key of the success flag; auto: is_success, else success, else success is "
                           "logged as missing (never as 0)", "auto")
    reward_range: str = doc("per-step reward range MISS,HIT of compute_reward (e.g. -1,0), which sets the target "
                            "clip [MISS, HIT] / (1 - gamma) and DH's never-reaching value; auto: measured from "
                            "compute_reward on reached and unreached goals", "auto")
    seed: int = doc("random seed (networks, exploration, env resets)", 0)
    epochs: int = doc("training epochs (paper Table 3: 50)", 50)
    n_cycles: int = doc("cycles per epoch, the paper's episode number M (50)", 50)
    n_workers: int = doc(
        "virtual workers W: each cycle collects W * rollouts_per_worker episodes and each update "
        "uses a batch of W * batch_size, as W MPI workers with averaged gradients do (paper: 5)",
        5,
    )
    rollouts_per_worker: int = doc("episodes per worker per cycle (paper: 2)", 2)
    n_batches: int = doc("updates per cycle, N (paper: 40)", 40)
    batch_size: int = doc("batch size per worker, |B| (paper: 256)", 256)
    buffer_size: int = doc("replay capacity in transitions, |R| (paper: 1e6)", 1_000_000)
    replay_strategy: str = doc("hindsight goal strategy: future, final, episode, random, none", "future")
    replay_k: float = doc("relabel ratio k: a share 1 - 1/(1+k) of each batch is relabelled", 4.0)
    gamma: float = doc("discount; 0 means 1 - 1/T (0.98 Fetch, 0.99 Hand)", 0.0)
    max_episode_steps: int = doc("episode length T; 0 means the env's own time limit", 0)
    algo: str = doc("off-policy learner: ddpg (the reference HER) or td3", "ddpg")
    correction: str = doc("hindsight-bias correction: her, archer, filtered, bher, decayed", "her")
    selector: str = doc("goal selector: uniform, cher (curriculum by diversity and proximity), mep (episode "
                        "priority by trajectory density)", "uniform")
    cher_candidates: int = doc("CHER: candidate transitions per group", 128)
    cher_keep: int = doc("CHER: transitions kept per group", 64)
    cher_lambda0: float = doc("CHER: initial weight of the proximity term, grows as (1 + 1e-4)^updates", 1.0)
    mep_temperature: float = doc("MEP: rank temperature", 1.0)
    archer_lambda_real: float = doc("ARCHER: factor on real rows' rewards", 2.0)
    archer_lambda_hindsight: float = doc("ARCHER: factor on hindsight rows' rewards (numerically greater)", 1.0)
    filtered_max_rounds: int = doc("Filtered-HER: resampling rounds before a rejected row keeps its own goal", 10)
    bher_mode: str = doc("BHER (its public code): projection (real rows' rewards divided by the relabelled rows' "
                         "mean weight, the public default) or multiply (every reward times its weight, --ismuti)",
                         "projection")
    bher_r_bias: float = doc("BHER: r_bias, the scale of the summed squared-distance difference (public: 0.002)",
                             0.002)
    bher_clip_low: float = doc("BHER: lower clip of the weight exp(r_b) (public: 0)", 0.0)
    bher_clip_high: float = doc("BHER: upper clip of the weight exp(r_b) (public: 10; 5 for the Egg tasks)", 10.0)
    dh_c: float = doc("Decayed-HER: upper clip c of m(e) (paper: 0.99)", 0.99)
    dh_sigma: float = doc("Decayed-HER: std of the policy density, in units of max_u", 0.2)
    dh_segment: str = doc("Decayed-HER: steps of m(e): to_goal (t .. goal step - 1), step (t only) or episode "
                          "(every step of the row's episode, as BHER sums)", "to_goal")
    dh_density: str = doc("Decayed-HER: pi(a|s,g) of m(e): gaussian (around mu, std dh_sigma), mixture (the "
                          "exploration policy itself: uniform with prob. random_eps, else the Gaussian) or scaled "
                          "(BHER's scale: log-ratio = dh_temperature * the squared-distance difference)", "gaussian")
    dh_temperature: float = doc("Decayed-HER with --dh-density scaled: the factor on the summed squared-distance "
                                "difference (BHER's r_bias: 0.002)", 0.002)
    dh_bootstrap: str = doc("Decayed-HER: compound (the decayed critic bootstraps from itself, so the decay "
                            "compounds) or once (a decayed head learns m-decayed targets that bootstrap from an "
                            "undecayed HER critic, the proof's E_f[Q(e')]; the actor maximises the head; DDPG only)",
                            "compound")
    dh_timing: str = doc("Decayed-HER: sample (m and the decayed target computed when a batch is used) or store "
                         "(Algorithm 1: r~ computed when the episode is stored, eta at the stored next action, "
                         "then replayed as a plain reward)", "sample")
    dh_frame: str = doc("Decayed-HER: shifted (the target decays toward the never-reaching value, so it never rises "
                        "above HER's) or literal (the printed m (r + gamma eta) on the env's own rewards, which "
                        "raises targets when rewards are {-1, 0})", "shifted")
    dh_reduce: str = doc("Decayed-HER: sum (the paper's product of step ratios) or mean (their geometric mean) "
                         "of the per-step log-ratios", "sum")
    dh_precision: str = doc("Decayed-HER and BHER: arithmetic of the actor pass over the segments: fp32 (exact) "
                            "or bf16 (m(e) about 2x faster on CPUs with AMX; mu off by up to about 1e-2)", "fp32")
    hidden: int = doc("hidden units per layer", 256)
    layers: int = doc("hidden layers", 3)
    lr_actor: float = doc("actor learning rate (Adam)", 1e-3)
    lr_critic: float = doc("critic learning rate (Adam)", 1e-3)
    polyak: float = doc("Polyak factor of the target nets, updated once per cycle", 0.95)
    action_l2: float = doc("L2 penalty on (mu / max_u) in the actor loss", 1.0)
    noise_eps: float = doc("std of Gaussian exploration noise, in units of max_u", 0.2)
    random_eps: float = doc("probability of a uniform random action while exploring", 0.3)
    clip_obs: float = doc("raw observations and goals are clipped to +-clip_obs", 200.0)
    norm_clip: float = doc("normalised inputs are clipped to +-norm_clip", 5.0)
    clip_return: bool = doc("clip critic targets to the value range [MISS, HIT] / (1 - gamma) of --reward-range "
                            "([-1/(1-gamma), 0] for the {-1, 0} rewards of Fetch and Hand)", True)
    precision: str = doc("network arithmetic: fp32, or bf16 (hidden layers in bfloat16, fp32 master weights "
                         "and output layer; several times faster on CPUs with AMX)", "fp32")
    diagnostic_pairs: int = doc("value-bias diagnostic: (s, a, g) pairs per epoch whose Q is compared with a "
                                "Monte-Carlo return from the restored simulator state (0: off; paper: 50)", 0)
    diagnostic_horizon: int = doc("value-bias diagnostic: steps of each Monte-Carlo rollout; 0: the episode length "
                                  "T, which misses the gamma^T tail of the infinite-horizon value Q learns (it "
                                  "bootstraps through time limits); -1: until gamma^H < 1e-3", 0)
    n_test_rollouts: int = doc("deterministic test episodes after each epoch", 10)
    q_limit: float = doc("divergence guard: a mean critic estimate or target beyond this magnitude stops the run "
                         "as diverged (non-finite numbers always do)", 1e6)
    torch_threads: int = doc("torch intra-op threads; 0: auto, the cores divided by the runs sharing them and "
                             "never more than other processes leave idle (the number used is in run.json)", 0)
    run_dir: str = doc("where the run is written; empty means runs/<env>-s<seed>-<time>", "")
    tensorboard: bool = doc("write TensorBoard event files", True)
    progress: bool = doc("show a progress bar", True)

    def validate(self) -> None:
        """Raise ValueError, naming the flag and what it allows, for a configuration that cannot run."""
        check_finite_fields(self)
        for name in ("epochs", "n_cycles", "n_workers", "rollouts_per_worker", "batch_size", "buffer_size",
                     "hidden", "layers", "n_test_rollouts"):
            require(self, name, getattr(self, name) >= 1, "an integer >= 1")
        for name in ("n_batches", "diagnostic_pairs", "seed", "torch_threads", "max_episode_steps",
                     "filtered_max_rounds"):
            require(self, name, getattr(self, name) >= 0, "an integer >= 0")
        require(self, "seed", self.seed < 2**32, "below 2**32")
        require(self, "diagnostic_horizon", self.diagnostic_horizon >= -1, "-1, 0 or a number of steps")
        require(self, "gamma", 0.0 <= self.gamma < 1.0, "in [0, 1) (0 means 1 - 1/T)")
        require(self, "polyak", 0.0 <= self.polyak <= 1.0, "in [0, 1]")
        require(self, "random_eps", 0.0 <= self.random_eps <= 1.0, "in [0, 1]")
        require(self, "replay_k", self.replay_k >= 0, ">= 0")
        for name in ("lr_actor", "lr_critic", "clip_obs", "norm_clip", "q_limit"):
            require(self, name, getattr(self, name) > 0, "> 0")
        for name in ("noise_eps", "action_l2", "mep_temperature"):
            require(self, name, getattr(self, name) >= 0, ">= 0")
        require(self, "cher_lambda0", self.cher_lambda0 >= 0, ">= 0")
        choice(self, "precision", ("fp32", "bf16"))
        choice(self, "selector", ("uniform", "cher", "mep"))
        from .agents import REGISTRY as AGENTS

        choice(self, "algo", tuple(AGENTS))
        choice(self, "replay_strategy", ("future", "final", "episode", "random", "none"))
        if not 0 < self.cher_keep <= self.cher_candidates:
            raise ValueError(f"--cher-keep must lie in 1..--cher-candidates ({self.cher_candidates}), "
                             f"got {self.cher_keep}")
        self.correction_config().validate()
        if self.dh_bootstrap != "compound" and self.correction != "decayed":
            raise ValueError(f"--dh-bootstrap {self.dh_bootstrap} applies to --correction decayed only")
        if self.dh_bootstrap == "once" and self.algo != "ddpg":
            raise ValueError(f"--dh-bootstrap once needs a learner with a decayed head: --algo ddpg, not {self.algo}")
        from .envs import parse_reward_range

        parse_reward_range(self.reward_range)

    def correction_config(self):
        from .corrections import CorrectionConfig

        return CorrectionConfig(
            name=self.correction, archer_lambda_real=self.archer_lambda_real,
            archer_lambda_hindsight=self.archer_lambda_hindsight, filtered_max_rounds=self.filtered_max_rounds,
            bher_mode=self.bher_mode, bher_r_bias=self.bher_r_bias, bher_clip_low=self.bher_clip_low,
            bher_clip_high=self.bher_clip_high, dh_c=self.dh_c, dh_sigma=self.dh_sigma, dh_segment=self.dh_segment,
            dh_density=self.dh_density, dh_temperature=self.dh_temperature, dh_frame=self.dh_frame,
            dh_bootstrap=self.dh_bootstrap, dh_timing=self.dh_timing,
            dh_reduce=self.dh_reduce, dh_precision=self.dh_precision,
        )


#: Named settings; ``paper`` is the dataclass default, ``demo`` learns FetchReach in minutes,
#: ``dh-text`` is Decayed-HER exactly as the paper's text prints it (Algorithm 1: r~ computed when
#: the episode is stored, the printed formula on the env's own rewards, the decay compounding,
#: the exploration Gaussian as the density, m clipped at c = 0.99), over the paper defaults.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "demo": {"env_id": "FetchReach-v4", "epochs": 5, "n_cycles": 10, "n_workers": 1},
    "point": {"env_id": "dher/PointGoal-v0", "epochs": 5, "n_cycles": 10, "n_workers": 1},
    "dh-text": {"correction": "decayed", "dh_timing": "store", "dh_frame": "literal", "dh_bootstrap": "compound",
                "dh_density": "gaussian", "dh_segment": "to_goal", "dh_reduce": "sum", "dh_c": 0.99},
}


def _parse_bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes", "on"):
        return True
    if s.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {s!r}")


def field_parser(f: dataclasses.Field):
    """The string-to-value parser of a config field (bool, int, float or str)."""
    name = f.type if isinstance(f.type, str) else f.type.__name__
    return {"bool": _parse_bool, "int": int, "float": float, "str": str}[name]


def add_config_args(parser: argparse.ArgumentParser, cls: type = TrainConfig) -> None:
    """One ``--flag`` per dataclass field, its help taken from the field."""
    for f in dataclasses.fields(cls):
        typ = field_parser(f)
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            dest=f.name,
            type=typ,
            default=None,
            help=f"{f.metadata.get('help', '')} (default: {f.default})",
        )


def config_from_args(args: argparse.Namespace, cls: type = TrainConfig, base: Any = None) -> Any:
    """Preset (if any), then explicit flags, over the dataclass defaults or ``base``."""
    cfg = base if base is not None else cls()
    preset = getattr(args, "preset", None)
    if preset:
        cfg = dataclasses.replace(cfg, **PRESETS[preset])
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None}
    cfg = dataclasses.replace(cfg, **overrides)
    if hasattr(cfg, "validate"):
        cfg.validate()
    return cfg
