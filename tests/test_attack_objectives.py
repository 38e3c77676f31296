"""The registered attack objectives and the L∞ attacks' outputs, bit for bit against the
if-chain they replaced and the outputs recorded before norms existed."""

import hashlib
import json
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from acoe.algorithms import get_algo
from acoe.attacks import make_attack
from acoe.attacks.gradient import OBJECTIVES, PGD, objective
from acoe.core.errors import AcoeError
from acoe.policy.distributions import kl
from acoe.runs.agent import Agent
from acoe.runs.config import resolve_config
from acoe.runs.training import prepare

DIGESTS = Path(__file__).parent / "fixtures" / "linf_attack_digests.json"
VICTIMS = {"categorical": ("CartPole-v1", "ppo"), "gaussian": ("Pendulum-v1", "ppo"), "q": ("CartPole-v1", "dqn")}
SPECS = [
    "random",
    "fgsm",
    "pgd",
    "pgd-action",
    "mad",
    "mad-sappo",
    "critic-sappo",
    "pgd-sadqn",
    "pgd:objective=kl",
    "pgd:steps=3,start=one-step",
]


def untrained(kind):
    """A freshly initialized (seed 0) agent of victim `kind`: the same weights on every run."""
    env, algo = VICTIMS[kind]
    cfg = resolve_config(env, algo, extra={"seed": 0})
    venv = prepare(cfg)
    torch.manual_seed(0)
    return Agent(get_algo(algo).build(cfg, venv, "cpu", None), cfg)


@pytest.fixture(scope="module")
def victims():
    out = {}
    for kind in VICTIMS:
        agent = untrained(kind)
        x = torch.randn((7, *agent.model.observation_space.shape), generator=torch.Generator().manual_seed(5))
        out[kind] = (agent, x)
    return out


def digests(victims):
    """sha256 of every spec's output (seed 3) at ε 0 and 0.1 on each victim it applies to."""
    out = {}
    for kind, (agent, x) in victims.items():
        victim = agent.victim()
        for spec in SPECS:
            for eps in (0.0, 0.1):
                attack = make_attack(spec, agent.threat(eps, "policy"), seed=3)
                try:
                    attack.check(victim)
                except AcoeError:
                    continue
                out[f"{kind}|{spec}|{eps}"] = hashlib.sha256(attack(victim, x).numpy().tobytes()).hexdigest()
    return out


def test_linf_attacks_give_the_recorded_outputs_bit_for_bit(victims):
    assert digests(victims) == json.loads(DIGESTS.read_text())


def old_objective(victim, name, x):
    """The objective if-chain the registry replaced, kept as the reference."""
    with torch.no_grad():
        clean = victim.dist(x).detach()
    if name == "action" and not clean.is_gaussian:
        name = "ce"
    if name == "mad" and not clean.is_gaussian:
        name = "kl"
    if name == "ce":
        target = clean.logits.argmax(-1)
        return lambda xa: F.cross_entropy(victim.dist(xa).logits, target, reduction="none")
    if name == "critic":
        return lambda xa: -victim.value(xa)
    if name == "action":
        sigma = clean.log_std.exp()
        return lambda xa: (((victim.dist(xa).mean - clean.mean) / sigma) ** 2).sum(-1)
    if name == "kl":
        return lambda xa: kl(clean, victim.dist(xa))
    sigma = clean.log_std.exp()
    sigma_hat = sigma / sigma.mean(-1, keepdim=True)
    return lambda xa: (((victim.dist(xa).mean - clean.mean) / sigma_hat) ** 2).sum(-1)


@pytest.mark.parametrize("kind", list(VICTIMS))
@pytest.mark.parametrize("name", ["ce", "critic", "action", "kl", "mad"])
def test_each_registered_objective_gives_the_old_numbers(victims, kind, name):
    agent, x = victims[kind]
    victim = agent.victim()
    if (name == "ce" and kind == "gaussian") or (name == "critic" and not victim.has_value):
        with pytest.raises(AcoeError, match=f"'{name}' objective needs"):
            objective(victim, name, x)
        return
    xa = x + 0.1 * torch.randn(x.shape, generator=torch.Generator().manual_seed(1))
    new = objective(victim, name, x)(xa)
    assert new.shape == (len(x),)
    assert torch.equal(new, old_objective(victim, name, x)(xa))
    assert torch.equal(new, OBJECTIVES[name](victim, victim.dist(x).detach(), x)(xa))


def test_unknown_objective_is_refused_with_the_registered_names():
    with pytest.raises(AcoeError, match="unknown objective 'bogus' .*ce, critic, action, kl, mad"):
        make_attack("pgd:objective=bogus", untrained("categorical").threat(0.1, "policy"))


def test_a_subclass_overrides_its_objective(victims):
    agent, x = victims["categorical"]
    victim = agent.victim()

    class Toward(PGD):  # not registered: pushes the first coordinate up
        def objective(self, victim, x):
            return lambda xa: xa[:, 0]

    out = Toward(agent.threat(0.1, "policy"), seed=0)(victim, x)
    torch.testing.assert_close(out[:, 0], x[:, 0] + 0.1, rtol=0, atol=1e-6)
