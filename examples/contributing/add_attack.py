"""Adding an attack: `pgd-margin`, PGD on the action margin of a discrete policy.

With a* the clean greedy action and z the logits (the Q-values of a DQN victim), the attack
maximizes f(x̃) = max_{a≠a*} z_a(x̃) − z_{a*}(x̃) ``[B]`` over the ε-ball; f > 0 once the greedy
action has changed. Unlike the cross-entropy of `pgd`, the margin does not saturate once a* has
become unlikely and ignores the logits below the best other one.

In the package the classes below would live in ``src/acoe/attacks/margin.py`` (with the module
added to the import line of ``src/acoe/attacks/__init__.py``); `@register` works the same from
any module, so this script defines the attack, trains a small CartPole PPO victim, checks the
attack's contract and evaluates it. Run: ``python examples/contributing/add_attack.py``.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass

import torch

from acoe.attacks.base import Attack, make_attack, register
from acoe.core.errors import AcoeError
from acoe.policy.ascent import STARTS, signed_ascent


@dataclass
class MarginParams:
    steps: int = 10
    travel: float = 2.5  # total path length in units of ε: each step moves travel·ε/steps
    start: str = "ball"  # first iterate: a uniform point of the ball (see acoe.policy.ascent.start_point)

    def validate(self) -> None:
        if self.steps < 1:
            raise AcoeError(f"steps must be at least 1, got {self.steps}")
        if not (math.isfinite(self.travel) and self.travel > 0):
            raise AcoeError(f"travel must be positive, got {self.travel}")
        if self.start not in STARTS:
            raise AcoeError(f"unknown start '{self.start}' (use {', '.join(STARTS)})")


@register
class Margin(Attack):
    name = "pgd-margin"
    label = "PGD-margin"
    kind = "gradient"
    eps_group = "pgd"  # default ε: the env preset's PGD entry (paper 0.1)
    victim_kinds = ("categorical", "q")  # needs logits or Q-values
    supports_recurrent = True  # reads π at the current step only
    Params = MarginParams
    summary = "PGD on the margin max_{a≠a*} z_a − z_{a*} of the clean greedy action (discrete and DQN)"

    def run(self, victim, x: torch.Tensor) -> torch.Tensor:
        p = self.params
        with torch.no_grad():
            clean = victim.dist(x).logits  # [B, A]
        best = clean.argmax(-1, keepdim=True)  # a* [B, 1]
        others = torch.ones_like(clean, dtype=torch.bool).scatter_(1, best, False)

        def margin(xa: torch.Tensor) -> torch.Tensor:
            z = victim.dist(xa).logits
            return z.masked_fill(~others, -math.inf).max(-1).values - z.gather(1, best).squeeze(1)

        step = self.threat.radius_like(x) * (p.travel / p.steps)
        return signed_ascent(margin, x, self.threat, p.steps, step, self.generator, start=p.start)


def visited_states(agent, victim, n: int) -> torch.Tensor:
    """`n` policy inputs ``[n, *obs]`` the clean policy visits (4 envs, seed 1)."""
    venv, xs = agent.make_env(n_envs=4, seed=1), []
    obs = venv.reset()
    while sum(len(x) for x in xs) < n:
        xs.append(victim.to_input(obs))
        obs, *_ = venv.step(agent.act(obs))
    venv.close()
    return torch.cat(xs)[:n]


def main() -> None:
    from acoe.runs.config import resolve_config
    from acoe.runs.training import train

    torch.set_num_threads(1)
    small = {"n_envs": "2", "n_steps": "64", "n_epochs": "4"}
    cfg = resolve_config("CartPole-v1", "ppo", overrides=small, extra={"steps": 512, "seed": 0})
    agent = train(cfg, "runs/victim", progress=False).agent
    victim, threat = agent.victim(), agent.threat(0.1)  # ε 0.1 in policy-input units
    x = visited_states(agent, victim, 128)

    # the contract: inside the ball, ε = 0 is the identity, the same seed gives the same output
    attack = make_attack("pgd-margin", threat, seed=0)
    attack.check(victim)
    out = attack(victim, x)
    assert threat.contains(out, x) and not torch.equal(out, x)
    assert torch.equal(make_attack("pgd-margin", agent.threat(0.0))(victim, x), x)
    assert torch.equal(make_attack("pgd-margin", threat, seed=0)(victim, x), out)
    # with two actions CE = log(1 + exp(margin)), increasing in the margin: pgd's steps exactly
    assert torch.equal(make_attack("pgd", threat, seed=0)(victim, x), out)
    for bad, message in (("pgd-margin:steps=0", "steps must be at least 1"), ("pgd-margin:start=mid", "unknown start")):
        try:
            make_attack(bad, threat)
        except AcoeError as exc:
            assert message in str(exc), exc
        else:
            raise AssertionError(f"{bad} was accepted")

    clean, changed = victim.act(x), {}
    print(f"clean return {agent.evaluate(episodes=2, seed=0).returns.mean():.1f}")
    for spec in ("random", "pgd", "pgd-margin"):
        changed[spec] = (victim.act(make_attack(spec, threat, seed=0)(victim, x)) != clean).float().mean().item()
        result = agent.evaluate(episodes=2, seed=0, attack=make_attack(spec, threat, seed=0))
        print(f"{spec:12s} actions changed {changed[spec]:4.0%}  return {result.returns.mean():6.1f}")
    assert changed["pgd-margin"] > changed["random"], changed


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        os.environ.setdefault("ACOE_DB", os.path.join(tmp, "acoe.db"))
        main()
