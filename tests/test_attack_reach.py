"""Gradient attacks reach the whole ball: on a trained continuous policy (Hopper-v5 after 40 PPO
updates of 512-step rollouts, 20,480 steps, whose KL landscape is not a near-random policy's: MAD
at ε 0.1 reaches a KL of about 0.14 on it, against 0.0006 after 5 updates of 2,048 steps), the
default `mad` and `pgd` reach at least what the peers' recipes reach on the same states, and at
least 90% of the same attack run for 50 steps."""

import pytest
import torch

from acoe.attacks import make_attack
from acoe.attacks.gradient import objective, signed_ascent
from acoe.policy.threat import ThreatModel
from acoe.runs.config import resolve_config
from acoe.runs.training import train

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def hopper(tmp_path_factory):
    cfg = resolve_config(
        "Hopper-v5", "ppo", overrides={"n_steps": "512", "n_minibatches": "8"}, extra={"steps": 20_480, "seed": 0}
    )
    agent = train(cfg, tmp_path_factory.mktemp("reach") / "hopper", progress=False).agent
    venv = agent.make_env(n_envs=8, seed=5)
    victim = agent.victim()
    obs, xs = venv.reset(), []
    for _ in range(64):  # 512 states the policy visits
        xs.append(victim.to_input(obs))
        obs, *_ = venv.step(agent.act(obs))
    low, high = agent.input_bounds()
    return victim, torch.cat(xs), (low, high)


def _value(victim, states, spec, obj, bounds, eps=0.1, seed=0):
    threat = ThreatModel(eps, low=bounds[0], high=bounds[1])
    out = make_attack(spec, threat, seed=seed)(victim, states)
    with torch.no_grad():
        return objective(victim, obj, states)(out)


def test_default_mad_reaches_the_peers_mad_and_its_own_50_step_run(hopper):
    victim, states, bounds = hopper
    ours = _value(victim, states, "mad", "kl", bounds).mean().item()
    peers = _value(victim, states, "mad-sappo", "kl", bounds).mean().item()
    long = _value(victim, states, "mad:steps=50", "kl", bounds).mean().item()
    assert ours >= peers, (ours, peers)
    assert ours >= 0.9 * long, (ours, long)


def test_default_pgd_reaches_the_peers_critic_attack_and_its_own_50_step_run(hopper):
    victim, states, bounds = hopper
    with torch.no_grad():
        clean = victim.value(states)
    drop = {
        spec: (clean + _value(victim, states, spec, "critic", bounds)).mean().item()  # V(s) − V(ŝ)
        for spec in ("pgd", "critic-sappo", "pgd:steps=50")
    }
    assert drop["pgd"] > 0
    assert drop["pgd"] >= drop["critic-sappo"], drop
    assert drop["pgd"] >= 0.9 * drop["pgd:steps=50"], drop


def test_every_coordinate_can_reach_the_face_it_is_pushed_to():
    """A linear objective pushes every coordinate to one face. From the worst start (the opposite
    face) the default travel of 2.5ε reaches it; the version-1 travel of 1ε could not."""
    w = torch.tensor([[1.0, -1.0, 1.0]])
    x = torch.zeros(1, 3)
    threat = ThreatModel(0.1)

    class Opposite:  # a start at the face opposite to where the gradient points
        def sample(self, x, generator=None, n=None):
            return x - 0.1 * w.sign()

        def __getattr__(self, name):
            return getattr(threat, name)

    g = torch.Generator().manual_seed(0)
    reach = signed_ascent(lambda v: (v * w).sum(-1), x, Opposite(), 10, 0.25 * 0.1, g)
    assert torch.allclose(reach, 0.1 * w.sign())
    short = signed_ascent(lambda v: (v * w).sum(-1), x, Opposite(), 10, 0.1 * 0.1, g)
    assert torch.allclose(short, torch.zeros(1, 3), atol=1e-6)  # 10 × 0.1ε from −ε ends at 0


def test_peers_recipes_start_and_step_as_coded():
    """SA-PPO's MAD starts at x ± one step and moves ε/10 per step; the last iterate is kept."""
    x = torch.zeros(4, 6)
    threat = ThreatModel(0.2)
    first = signed_ascent(
        lambda v: torch.zeros(len(v)),
        x,
        threat,
        0,
        0.02,
        torch.Generator().manual_seed(1),
        start="one-step",
        keep_best=False,
    )
    assert torch.allclose(first.abs(), torch.full_like(x, 0.02))
    uniform = signed_ascent(
        lambda v: torch.zeros(len(v)),
        x,
        threat,
        0,
        0.02,
        torch.Generator().manual_seed(1),
        start="step-uniform",
        keep_best=False,
    )
    assert uniform.abs().max() <= 0.02 and uniform.abs().max() > 0
    # an objective peaked at 0.014 with steps of 0.01 from 0: the walk 0, .01, .02, .01, .02 ends at
    # .02 (the last iterate, the peers' rule) while the best iterate seen is .01
    f = lambda v: -((v - 0.014) ** 2).sum(-1)  # noqa: E731
    args = (torch.zeros(1, 2), ThreatModel(0.1), 4, 0.01)
    last = signed_ascent(f, *args, torch.Generator().manual_seed(0), start="clean", keep_best=False)
    best = signed_ascent(f, *args, torch.Generator().manual_seed(0), start="clean")
    assert torch.allclose(last, torch.full((1, 2), 0.02))
    assert torch.allclose(best, torch.full((1, 2), 0.01))


def test_an_attack_called_inside_no_grad_still_ascends():
    w = torch.tensor([[1.0, -2.0]])
    with torch.no_grad():
        out = signed_ascent(
            lambda v: (v * w).sum(-1), torch.zeros(1, 2), ThreatModel(0.1), 10, 0.025, torch.Generator().manual_seed(0)
        )
    assert torch.allclose(out, torch.tensor([[0.1, -0.1]]))
