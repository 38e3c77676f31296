"""Adding a method: `noise-ppo`, PPO + κ·KL(π(s) ‖ π(s + u)), u uniform in the ε-ball around s.

SA-PPO's regularizer with a random point of the ball in place of its inner maximum: an ablation
that tells how much of SA-PPO's effect comes from the maximization. ε is in policy-input units.

In the package this would be ``src/acoe/algorithms/noise_ppo.py``: every module there is
imported on the registry's first use, so the new module is the whole change. `@method` works the
same from any module once it is imported, so this script registers the method, trains it for a
few hundred CartPole steps, checks that the term trains and is logged, that κ = 0 is plain PPO
bit for bit and that bad settings are refused, then evaluates it. Run:
``python examples/contributing/add_method.py``.
"""

from __future__ import annotations

import csv
import os
import tempfile
from dataclasses import dataclass, field

import torch

from acoe.algorithms.base import Part
from acoe.algorithms.ppo import PPOParams
from acoe.algorithms.registry import method
from acoe.core.errors import AcoeError
from acoe.policy.distributions import kl


class RandomSmoothness(Part):
    """κ·mean KL(π(s) ‖ π(s + u)) over each PPO minibatch ``[B, *obs]``, u ~ U(ball of radius ε)."""

    prefix = "noise"  # logs noise/kl and noise/seconds
    seed_offset = 4_000_037  # its generator: the run's seed + this

    def setup(self, algo) -> None:
        self.gen = self.generator(algo)

    def loss(self, algo, batch, out) -> dict:
        victim = self.update_victim(algo)  # the policy in training, as attacks see it
        x = batch.observations  # policy inputs [B, *obs] (uint8 frames for Atari)
        if x.dtype == torch.uint8:
            x = victim.to_input(x)
        x_noisy = victim.threat(self.hp.noise_eps).sample(x, self.gen)
        with torch.no_grad():
            clean = victim.dist(x)
        return {"kl": (self.hp.noise_coef, kl(clean, victim.dist(x_noisy)).mean())}


def noise_parts(hp) -> tuple:
    return (RandomSmoothness,) if hp.noise_coef > 0 else ()


@method(
    "noise-ppo",
    base="ppo",
    label="Noise-PPO",
    parts=noise_parts,
    cost=1.1,
    summary="PPO + κ·KL(π(s) ‖ π(s+u)), u uniform in the ε-ball",
)
@dataclass
class NoisePPOParams(PPOParams):
    """PPO's settings plus the noise term's."""

    noise_coef: float = field(default=0.1, metadata={"help": "κ, weight of the KL term (0: plain PPO)"})
    noise_eps: float = field(default=0.1, metadata={"help": "radius ε of the ball (policy-input units)"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        if not (self.noise_coef >= 0 and self.noise_eps >= 0):
            raise AcoeError("noise_coef and noise_eps must be non-negative")


SMALL = {"n_envs": "2", "n_steps": "64", "n_minibatches": "2", "n_epochs": "2"}


def run(out: str, algo: str, **overrides: str):
    from acoe.runs.config import resolve_config
    from acoe.runs.training import train

    cfg = resolve_config("CartPole-v1", algo, overrides={**SMALL, **overrides}, extra={"steps": 256, "seed": 0})
    return train(cfg, out, progress=False)


def weights(result) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in result.agent.model.policy.parameters()])


def main() -> None:
    from acoe.algorithms import get_algo
    from acoe.attacks import make_attack
    from acoe.runs.config import resolve_config

    torch.set_num_threads(1)
    spec = get_algo("noise-ppo")
    assert (spec.base, spec.label, spec.preset) == ("ppo", "Noise-PPO", "ppo")
    assert resolve_config("CartPole-v1", "noise-ppo").preset == "ppo-classic"  # its base's presets

    ppo = run("runs/ppo", "ppo")
    noise = run("runs/noise", "noise-ppo", noise_coef="1.0")
    assert [type(p).__name__ for p in noise.agent.model.parts] == ["RandomSmoothness"]
    with open(noise.run.path / "stats.csv") as f:
        rows = list(csv.DictReader(f))
    print("stats.csv kl:", [(r["step"], float(r["kl"])) for r in rows])
    assert len(rows) == 2 and all(float(r["kl"]) > 0 for r in rows)  # one row per update
    assert not torch.equal(weights(noise), weights(ppo))

    # κ = 0: no part at all, so the run is plain PPO bit for bit
    zero = run("runs/zero", "noise-ppo", noise_coef="0")
    assert zero.agent.model.parts == []
    assert torch.equal(weights(zero), weights(ppo))

    try:
        resolve_config("CartPole-v1", "noise-ppo", overrides={"noise_eps": "-0.1"})
    except AcoeError as exc:
        assert "non-negative" in str(exc), exc
    else:
        raise AssertionError("a negative noise_eps was accepted")

    agent = noise.agent
    for attack in (None, make_attack("mad", agent.threat(0.1), seed=0)):
        returns = agent.evaluate(episodes=2, seed=0, attack=attack).returns
        print(f"noise-ppo, attack {attack.name if attack else 'none':4s}: returns {returns.tolist()}")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        os.environ.setdefault("ACOE_DB", os.path.join(tmp, "acoe.db"))
        main()
