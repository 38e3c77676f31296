"""What Critical-Point's look-ahead predicts along a run's clean trajectories, per search depth.

For each depth the attack runs with a threshold no step meets, so the episodes stay clean while
its look-ahead (`Critical.damage`: the return of `depth` simulated steps clean, less the same
with the inner attack on the first `window` of them) is recorded at every step. It prints, per
depth, how often the predicted loss is positive and above 1 and 5 reward units, and its
quantiles: where they are near 0 the trigger (loss > threshold) cannot pick critical steps, and
the depth knob does not turn. Nothing is written.

    MUJOCO_GL=egl python benchmarks/critical_damage.py RUN --depth 1,3,5 --episodes 2 [--inner mad --eps 0.075]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

import acoe
from acoe.attacks import make_attack
from acoe.attacks.critical import Critical

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9, 0.95)


def predicted_damage(run: str, depth: int, episodes: int, inner: str, eps: float, window: int) -> np.ndarray:
    """The look-ahead's predicted return loss at every step of `episodes` clean episodes (seed 0)."""
    agent = acoe.load(run)
    attack = make_attack(
        f"critical:depth={depth},window={window},inner={inner},threshold=1e12", agent.threat(eps), seed=0
    )
    assert isinstance(attack, Critical)
    seen: list[np.ndarray] = []
    look = attack.damage

    def recording(victim, x, rows):
        d = look(victim, x, rows)
        seen.append(d)
        return d

    attack.damage = recording  # type: ignore[method-assign]
    agent.evaluate(episodes=episodes, seed=0, n_envs=1, attack=attack)  # one env: no step past its episodes
    return np.concatenate(seen)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--depth", default="1,3,5", help="comma-separated search depths")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--inner", default="mad")
    ap.add_argument("--eps", type=float, default=0.075, help="ε, policy-input units")
    ap.add_argument("--window", type=int, default=3, help="attacked steps once triggered (the attack's default)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"{'depth':>5} {'steps':>6} {'P(>0)':>6} {'P(>1)':>6} {'P(>5)':>6}  quantiles {QUANTILES}")
    for depth in (int(d) for d in args.depth.split(",")):
        d = predicted_damage(args.run, depth, args.episodes, args.inner, args.eps, args.window)
        q = " ".join(f"{v:7.3f}" for v in np.quantile(d, QUANTILES))
        print(
            f"{depth:5d} {len(d):6d} {np.mean(d > 0):6.3f} {np.mean(d > 1):6.3f} {np.mean(d > 5):6.3f}  {q}", flush=True
        )


if __name__ == "__main__":
    main()
