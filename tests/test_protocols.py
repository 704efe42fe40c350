"""Every registry entry against its protocol (dher/core/protocols.py), member by member and argument by
argument, and the rule that the trainer and the learners know no correction by name."""

import inspect
import re
from pathlib import Path

import pytest

from dher import agents, corrections
from dher.replay import selectors
from dher.core.protocols import CorrectionHooks, GoalAgent, SelectorHooks

ROOT = Path(__file__).resolve().parents[1] / "dher"


def members(proto) -> dict[str, object]:
    """The protocol's own members: annotated attributes (None) and methods / properties."""
    out = {name: None for name in getattr(proto, "__annotations__", {})}
    for name, value in vars(proto).items():
        if not name.startswith("_") and (callable(value) or isinstance(value, (property, classmethod))):
            out[name] = value
    return out


def params(fn) -> list[str]:
    fn = fn.__func__ if isinstance(fn, classmethod) else fn
    fn = fn.fget if isinstance(fn, property) else fn
    return [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]


def missing(obj, proto) -> list[str]:
    """What ``obj`` lacks of ``proto``: absent members, and methods whose arguments differ."""
    bad = []
    for name, ref in members(proto).items():
        if not hasattr(obj, name):
            bad.append(f"{name}: absent")
        elif ref is not None and not isinstance(ref, property):
            got = inspect.getattr_static(type(obj) if not isinstance(obj, type) else obj, name)
            if isinstance(got, (staticmethod,)):
                got = got.__func__
            if params(got) != params(ref):
                bad.append(f"{name}: takes {params(got)}, the protocol {params(ref)}")
    return bad


def test_the_checker_finds_what_is_missing():
    class Half:  # a learner missing most members, with a wrong signature
        def update(self, batch, step):
            return {}

    bad = missing(Half(), GoalAgent)
    assert "act: absent" in bad and "update: takes ['batch', 'step'], the protocol ['batch']" in bad


@pytest.mark.parametrize("algo", list(agents.REGISTRY))
@pytest.mark.parametrize("head", [False, True])
def test_every_learner_is_a_goal_agent(algo, head):
    agent_cls, cfg_cls = agents.REGISTRY[algo]
    if head:
        agent_cls = agent_cls.with_head()
        if agent_cls is None:
            pytest.skip(f"{algo} has no head learner")
    agent = agent_cls(3, 2, 2, 1.0, 0.9, cfg_cls(hidden=8, layers=1))
    assert isinstance(agent, GoalAgent) and missing(agent, GoalAgent) == []


@pytest.mark.parametrize("name", list(corrections.REGISTRY))
def test_every_correction_has_every_hook(name):
    corr = corrections.make(corrections.CorrectionConfig(correction=name))
    assert isinstance(corr, CorrectionHooks) and missing(corr, CorrectionHooks) == []


@pytest.mark.parametrize("name", [n for n, s in selectors.REGISTRY.items() if s is not None])
def test_every_selector_has_every_hook(name):
    from dher.online.config import TrainConfig

    sel = selectors.make(TrainConfig(selector=name))
    assert isinstance(sel, SelectorHooks) and missing(sel, SelectorHooks) == []


from dher.offline import agents as offline_agents  # noqa: E402

NAMES = "|".join(sorted({*corrections.REGISTRY, *agents.REGISTRY, *selectors.REGISTRY, *offline_agents.REGISTRY}
                        - {"her"}))
BRANCH = re.compile(rf"""(==|!=|\bin)\s*\(?\s*["']({NAMES}|her)["']""")


def test_the_branch_pattern_finds_branches():
    assert BRANCH.search('if cfg.correction == "decayed":') and BRANCH.search("if algo in ('td3', 'x'):")
    assert BRANCH.search('selector != "uniform"') and not BRANCH.search('REGISTRY = {"decayed": DecayedHER}')


def test_no_branch_on_a_name_outside_its_own_file():
    """``x == "decayed"`` and the like appear only in the named thing's own file (or its registry),
    online and offline (the offline learners bc, brac, bcq, bear live in offline/agents.py)."""
    own = {"decayed": "corrections/decayed.py", "archer": "corrections/archer.py", "bher": "corrections/bher.py",
           "filtered": "corrections/filtered.py", "her": "corrections/her.py", "cher": "replay/selectors.py",
           "mep": "replay/selectors.py", "uniform": "replay/selectors.py", "ddpg": "agents/ddpg.py",
           "td3": "agents/td3.py", **dict.fromkeys(offline_agents.REGISTRY, "offline/agents.py")}
    assert all((ROOT / path).exists() for path in own.values())
    found = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT).as_posix()
        for i, line in enumerate(path.read_text().splitlines(), 1):
            for m in BRANCH.finditer(line.split("#")[0]):
                if own.get(m.group(2)) != rel:
                    found.append(f"{rel}:{i}: {line.strip()}")
    assert found == []
