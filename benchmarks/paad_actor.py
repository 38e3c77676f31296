"""PA-AD's gradient actor by hand (`MLPHead`) against autograd, on a fresh Hopper-v5 PPO policy.

Protected's pre-training realizes the director's direction with PA-AD's actor (10 signed-gradient
steps) at every env step of three rollouts per iteration, one env at a time; there autograd's
per-call overhead, not the arithmetic, is the cost. Prints the median seconds per actor call
over `--repeats` alternating runs of `--calls` calls for each batch size, their ratio
(autograd / by hand) and the largest difference between the two paths' perturbed inputs.

    python benchmarks/paad_actor.py [--batches 1,25] [--calls 300] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from acoe.attacks.learned import paad_actor
from acoe.policy.victim import Victim


def fresh_victim():
    from acoe.algorithms import get_algo
    from acoe.runs.agent import Agent
    from acoe.runs.config import resolve_config
    from acoe.runs.training import prepare

    cfg = resolve_config("Hopper-v5", "ppo")
    venv = prepare(cfg)
    return Agent(get_algo("ppo").build(cfg, venv, "cpu", None), cfg, obs_rms=venv.obs_rms).victim()


def timed(victim, threat, x, d, calls: int, hand: bool) -> tuple[float, torch.Tensor]:
    head = Victim.mlp_head
    if not hand:
        Victim.mlp_head = lambda self: None
    try:
        g = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for _ in range(calls):
            out = paad_actor(victim, threat, x, d, 10, g)
        return (time.perf_counter() - t0) / calls, out
    finally:
        Victim.mlp_head = head


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,25")
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    victim = fresh_victim()
    threat = victim.threat(0.075, "policy")
    assert victim.mlp_head() is not None, "a fresh Hopper PPO policy is a plain MLP"
    for b in (int(s) for s in args.batches.split(",")):
        gen = torch.Generator().manual_seed(b)
        x = torch.randn(b, 11, generator=gen)
        d = torch.nn.functional.normalize(torch.randn(b, 3, generator=gen), dim=-1)
        timed(victim, threat, x, d, 10, True), timed(victim, threat, x, d, 10, False)  # warm-up
        hand, auto = [], []
        for _ in range(args.repeats):
            t, out_h = timed(victim, threat, x, d, args.calls, True)
            hand.append(t)
            t, out_a = timed(victim, threat, x, d, args.calls, False)
            auto.append(t)
        th, ta = statistics.median(hand), statistics.median(auto)
        print(
            f"batch {b:3d}: by hand {th * 1e3:.2f} ms/call, autograd {ta * 1e3:.2f} ms/call, "
            f"ratio {ta / th:.2f}x, max |Δx̃| {(out_h - out_a).abs().max().item():.1e}"
        )


if __name__ == "__main__":
    main()
