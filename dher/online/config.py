"""Run configuration: the online run's config, composed of one dataclass per section (the run's
here, the others beside their code), whose field docs are the CLI help.

Defaults are the paper's Table 3 (epochs 50, cycles M = 50, N = 40 updates, batch 256,
|R| = 1e6, T from the env) and the reference HER's DDPG settings (OpenAI baselines
``her/experiment/config.py``), with 5 virtual workers as in the paper's runs (section
4.1.1: "each test runs with 5 CPU workers ... 2 rollouts for each worker").
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from typing import Any, Optional


from ..agents.td3 import TD3Config
from ..corrections.config import CorrectionConfig
from ..core.fields import AUTO, check_finite_fields, choice, doc, field_parser, field_type, flag, pick, require, sections_of
from ..replay.her import ReplayConfig
from ..replay.selectors import SelectorConfig

__all__ = ["RunConfig", "LoggingConfig", "TrainConfig", "PRESETS", "check_finite_fields", "choice", "doc", "flag",
           "pick", "require", "sections_of", "field_parser", "add_config_args", "config_from_args"]

#: How the value-bias diagnostic draws its pairs (``--diagnostic-draw``).
DIAGNOSTIC_DRAWS = ("own", "sampler")


@dataclass
class RunConfig:
    """The run: env, seed, budget and loop sizes (paper Table 3), learner, discount, where it goes."""

    env_id: str = doc("Gymnasium id of a goal env (e.g. FetchPush-v4, PointMaze_UMaze-v3, parking-v0, "
                      "dher/PointGoal-v0, or MODULE:ID for an env that MODULE registers)", "FetchPush-v4")
    env_module: Optional[str] = doc("a module to import first, which registers your own goal env (e.g. mypkg.envs); with "
                                    "--resume, the module the run names, which dher imports only when named, or "
                                    "the one that registers its env id", None, unset="none")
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
    gamma: Optional[float] = doc("discount; auto: 1 - 1/T (0.98 Fetch, 0.99 Hand)", None)
    max_episode_steps: Optional[int] = doc("episode length T; auto: the env's own time limit", None)
    env_procs: int = doc("processes that step the envs: 1 steps them all here; P > 1 keeps a share here and "
                         "steps the rest in P - 1 worker processes over shared memory, bit-identical to 1 "
                         "(tested; while workers step, the policy runs on one torch thread); pays with "
                         "several envs, W >= 2, and an idle core", 1)
    lean_env: bool = doc("Fetch tasks: step them with dher's lean implementation (the same MuJoCo model and physics, "
                         "observations, rewards and success bit-identical to gymnasium-robotics', about 1.5x the "
                         "steps/s); gymnasium-robotics stays the reference and the default", False)
    overlap: bool = doc("collect each cycle's episodes (but an epoch's first) in a thread during the previous "
                        "cycle's updates, with a copy of the policy from before them: one cycle of policy lag, "
                        "and exploration drawn from a generator of its own (results differ from --overlap false); "
                        "env_steps_per_s then divides by the wait for the thread, not its collection time",
                        False)
    algo: str = doc("off-policy learner: ddpg (the reference HER) or td3", "ddpg")
    q_limit: float = doc("divergence guard: a mean critic estimate or target beyond this magnitude stops the run "
                         "as diverged (non-finite numbers always do)", 1e6)
    q_range_tolerance: float = doc("divergence guard: a mean critic estimate further outside the values the rewards "
                                   "allow ([miss, hit] / (1 - gamma)) than this share of that range's width counts "
                                   "as out of range (logged per epoch as q_range_excess)", 0.5)
    q_range_patience: int = doc("divergence guard: epochs in a row out of range that stop the run as diverged "
                                "(0: never stop for it)", 3)
    torch_threads: Optional[int] = doc("torch intra-op threads; auto: the cores divided by the runs sharing them "
                                       "and never more than other processes leave idle (the number used is in "
                                       "run.json)", None)
    run_dir: Optional[str] = doc("where the run is written; auto: runs/<env>-s<seed>-<time>", None)

    def validate(self) -> None:
        check_finite_fields(self, RunConfig)
        for name in ("epochs", "n_cycles", "n_workers", "rollouts_per_worker", "batch_size", "env_procs"):
            require(self, name, getattr(self, name) >= 1, "an integer >= 1")
        for name in ("n_batches", "seed"):
            require(self, name, getattr(self, name) >= 0, "an integer >= 0")
        for name in ("torch_threads", "max_episode_steps"):
            require(self, name, getattr(self, name) is None or getattr(self, name) >= 1, "an integer >= 1 or auto")
        require(self, "seed", self.seed < 2**32, "below 2**32")
        require(self, "gamma", self.gamma is None or 0.0 <= self.gamma < 1.0, "in [0, 1) or auto (1 - 1/T)")
        require(self, "q_limit", self.q_limit > 0, "> 0")
        require(self, "q_range_tolerance", self.q_range_tolerance >= 0, ">= 0")
        require(self, "q_range_patience", self.q_range_patience >= 0, "an integer >= 0")
        from ..agents import REGISTRY as AGENTS

        choice(self, "algo", tuple(AGENTS))
        from ..envs.goal import parse_reward_range

        parse_reward_range(self.reward_range)


@dataclass
class LoggingConfig:
    """What a run measures and writes besides learning: tests, the value-bias diagnostic, logs."""

    diagnostic_pairs: int = doc("value-bias diagnostic: (s, a, g) pairs per epoch whose Q is compared with a "
                                "Monte-Carlo return from the restored simulator state (0: off; paper: 50)", 0)
    diagnostic_horizon: int = doc("value-bias diagnostic: steps of each Monte-Carlo rollout; 0: the episode length "
                                  "T, which misses the gamma^T tail of the infinite-horizon value Q learns (it "
                                  "bootstraps through time limits); -1: until gamma^H < 1e-3", 0)
    diagnostic_draw: str = doc("value-bias diagnostic: how its pairs are drawn: own (as the run's updates draw "
                               "theirs: the goal selector, then the correction's resampling) or sampler (the "
                               "plain HER sampler for every variant, the same kind of pairs whatever the run trains on)", "own")
    n_test_rollouts: int = doc("deterministic test episodes after each epoch", 10)
    tensorboard: bool = doc("write TensorBoard event files", True)
    progress: bool = doc("show a progress bar", True)

    def validate(self) -> None:
        require(self, "n_test_rollouts", self.n_test_rollouts >= 1, "an integer >= 1")
        require(self, "diagnostic_pairs", self.diagnostic_pairs >= 0, "an integer >= 0")
        require(self, "diagnostic_horizon", self.diagnostic_horizon >= -1, "-1, 0 or a number of steps")
        choice(self, "diagnostic_draw", DIAGNOSTIC_DRAWS)


@dataclass
class TrainConfig(LoggingConfig, SelectorConfig, CorrectionConfig, TD3Config, ReplayConfig, RunConfig):
    """An online run's configuration, composed of its sections: the run (:class:`RunConfig`),
    replay (:class:`~dher.replay.her.ReplayConfig`), the learner (:class:`~dher.agents.td3.TD3Config`,
    DDPG's parameters and TD3's), the correction (:class:`~dher.corrections.config.CorrectionConfig`),
    the goal selector (:class:`~dher.replay.selectors.SelectorConfig`) and logging
    (:class:`LoggingConfig`).  Each section holds its own fields, docs (the CLI help) and checks;
    :func:`pick` gives a component its section.  Flags and ``config.json`` keys are the field
    names, one flat namespace, so ``--lr-actor`` and ``--set lr_actor=...`` stay one word."""

    def validate(self) -> None:
        """Raise ValueError, naming the flag and what it allows, for a configuration that cannot run:
        each section checks its own fields once, then the checks across sections."""
        from ..agents import REGISTRY as LEARNERS
        from ..corrections import REGISTRY as CORRECTIONS

        choice(self, "correction", tuple(CORRECTIONS))
        for section in sections_of(TrainConfig):
            section.validate(self)
        for name, correction in CORRECTIONS.items():  # each correction's checks across sections
            correction.check_run(self, LEARNERS, selected=name == self.correction)

    def correction_config(self) -> CorrectionConfig:
        return pick(self, CorrectionConfig)

    def idle_fields(self, given) -> list[str]:
        """The fields among ``given`` (those the user set) that this run never reads: a parameter of
        a correction, a goal selector or a learner other than the run's own (``dh_sigma`` with
        ``correction her``), each as a sentence.  Each correction and selector names the fields
        it alone reads (``fields``); a learner's are those of its config beyond the others'."""
        from ..agents import REGISTRY as LEARNERS
        from ..corrections import REGISTRY as CORRECTIONS
        from ..replay.selectors import REGISTRY as SELECTORS

        def owns(cls, name: str) -> bool:
            return any(name == f or (f.endswith("_") and name.startswith(f)) for f in getattr(cls, "fields", ()))

        learner_fields = {k: {f.name for f in dataclasses.fields(c)} for k, (_, c) in LEARNERS.items()}
        shared = set.intersection(*learner_fields.values())
        parts = (("correction", self.correction, {k: (lambda n, c=c: owns(c, n)) for k, c in CORRECTIONS.items()}),
                 ("selector", self.selector, {k: (lambda n, c=c: owns(c, n)) for k, c in SELECTORS.items()}),
                 ("algo", self.algo, {k: (lambda n, f=f: n in f - shared) for k, f in learner_fields.items()}))
        idle = []
        for name in given:
            for part, chosen, readers in parts:
                owners = [k for k, reads in readers.items() if reads(name)]
                if owners and chosen not in owners:
                    idle.append(f"{name} does nothing in this run: it is read by {part} {' or '.join(owners)} only "
                                f"(this run: {part} {chosen})")
        return idle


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


def add_config_args(parser: argparse.ArgumentParser, cls: type = TrainConfig) -> None:
    """One ``--flag`` per dataclass field, its help taken from the field."""
    for f in dataclasses.fields(cls):
        typ = field_parser(f)
        boolean = field_type(f)[0] == "bool"  # a value is required: --flag true / false
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            dest=f.name,
            type=typ,
            default=None,
            metavar="{true,false}" if boolean else None,
            help=f"{f.metadata.get('help', '')} ("
                 + ("no default" if f.default == "" else f"default: {f.metadata.get('unset', AUTO) if f.default is None else f.default}") + ")",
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
