"""A3B belief throughput: the library's batch against plain batched torch and a per-state loop.

Plain torch: the same A3B written directly on the actor's layers (μ = action_net(policy_net(x)),
its log σ): signed-gradient PGD of KL(π(ν) ‖ π(s)) from the library's start (uniform in the
ball, same generator), clipped to the ball and the input bounds, keeping each row's best
iterate; then z = KL(π(s_o) ‖ π(s)) / KL(π(ν) ‖ π(s)) with the library's relative denominator
floor, and softmax(z / T). The library also drops rows that reach a fixed point of the PGD
step, which leaves ν as it is; the reference runs every row for every step. Prints the median
times over `--repeats` alternating runs (one warm-up each, not counted), their ratio (target
≤ 1.1) and the largest weight difference (float32 rounding).

Against the loop: same inputs, same random draws (the generator is consumed in the same order),
so the weights must agree; prints both times, the speed-up (target ≥ 50×) and the largest
weight difference (target ≤ 1e-5). The timing uses the policy as it trains (float32). In float32 a different batch
size changes the order of the matmul sums, a gradient coordinate near 0 can flip the sign of a
PGD step, and T = 0.01 scales score differences by 100; so the agreement is also checked on a
float64 copy of the actor, where rounding cannot hide a batching bug. Uses a trained run's
policy if given, else a fresh Hopper-v5 PPO policy.

    python benchmarks/belief_throughput.py [--run runs/hopper-ppo-s0] [--states 2048] [--repeats 5] [--no-loop]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch

from acoe.algorithms.cacoe.beliefs import a3b, neighbourhood
from acoe.policy.threat import ThreatModel
from acoe.policy.victim import ActionDist


class Float64Actor:
    """A float64 copy of an MLP actor, with the `dist` the beliefs call."""

    def __init__(self, victim):
        self.kind = victim.kind
        self.policy = copy.deepcopy(victim.policy).double()

    def dist(self, x: torch.Tensor) -> ActionDist:
        pol = self.policy
        out = pol.action_net(pol.mlp_extractor.forward_actor(x.flatten(1).double()))
        if self.kind == "gaussian":
            return ActionDist(mean=out, log_std=pol.log_std.expand_as(out))
        return ActionDist(logits=out)


def victim_and_states(run: str | None, states: int, seed: int):
    import acoe
    from acoe.algorithms import get_algo
    from acoe.runs.agent import Agent
    from acoe.runs.config import resolve_config
    from acoe.runs.training import prepare

    if run:
        agent = acoe.load(run, device="cpu")
    else:
        cfg = resolve_config("Hopper-v5", "ppo")
        venv = prepare(cfg)
        agent = Agent(get_algo("ppo").build(cfg, venv, "cpu", None), cfg, obs_rms=venv.obs_rms)
    victim = agent.victim()
    venv = agent.make_env(n_envs=8, seed=seed)
    obs, xs = venv.reset(), []
    while sum(len(x) for x in xs) < states:
        xs.append(victim.to_input(obs))
        obs, *_ = venv.step(agent.act(obs))
    return victim, torch.cat(xs)[:states]


def batched_and_loop(victim, x: torch.Tensor, pts: torch.Tensor, threat, steps: int):
    """A3B over `pts` ``[B, n, *obs]`` batched and one state at a time, from the same draws:
    (batched Belief, batched seconds, loop seconds, max |Δweight|)."""
    t0 = time.perf_counter()
    batched = a3b(victim, x, pts, threat, steps=steps, generator=torch.Generator().manual_seed(1))
    t_batched = time.perf_counter() - t0
    g = torch.Generator().manual_seed(1)
    t0 = time.perf_counter()
    rows = [a3b(victim, x[i : i + 1], pts[i : i + 1], threat, steps=steps, generator=g).weights for i in range(len(x))]
    t_loop = time.perf_counter() - t0
    return batched, t_batched, t_loop, (torch.cat(rows) - batched.weights).abs().max().item()


def plain_a3b(
    policy,
    x_obs: torch.Tensor,
    pts: torch.Tensor,
    eps: float,
    low,
    high,
    steps: int,
    generator: torch.Generator,
    step: float = 0.05,
    temperature: float = 0.01,
    min_denominator: float = 1e-8,
) -> torch.Tensor:
    """A3B weights ``[B, n]`` for an SB3 Gaussian MLP actor, in plain batched torch."""
    net, head, log_std = policy.mlp_extractor.policy_net, policy.action_net, policy.log_std

    def dist(v):
        mean = head(net(v))
        return mean, log_std.expand_as(mean)

    def kl(pm, pl, qm, ql):  # KL(p ‖ q) of diagonal Gaussians, summed over actions
        d = pl - ql
        return (-d + 0.5 * torch.expm1(2 * d) + 0.5 * ((pm - qm) / ql.exp()) ** 2).sum(-1)

    B, n = pts.shape[:2]
    s = pts.flatten(0, 1)
    lo, hi = s - eps, s + eps
    if low is not None:
        lo = torch.maximum(lo, torch.as_tensor(low, dtype=s.dtype))
    if high is not None:
        hi = torch.minimum(hi, torch.as_tensor(high, dtype=s.dtype))
    lo, hi = torch.minimum(lo, s), torch.maximum(hi, s)
    with torch.no_grad():
        clean = dist(s)
        nu = lo + torch.rand(s.shape, generator=generator, dtype=s.dtype) * (hi - lo)
        nu = torch.minimum(torch.maximum(nu, lo), hi)
    best, best_val = nu, torch.full((len(s),), -float("inf"))
    for i in range(steps + 1):
        nu.requires_grad_(True)
        val = kl(*dist(nu), *clean)
        with torch.no_grad():
            better = val > best_val
            best, best_val = torch.where(better[:, None], nu, best), torch.where(better, val, best_val)
        if i == steps:
            break
        (grad,) = torch.autograd.grad(val.sum(), nu)
        with torch.no_grad():
            nu = torch.minimum(torch.maximum(nu + step * eps * grad.sign(), lo), hi)
    with torch.no_grad():
        at_s = [t.double() for t in dist(s)]
        num = kl(*[t.double().repeat_interleave(n, 0) for t in dist(x_obs)], *at_s).view(B, n)
        den = kl(*[t.double() for t in dist(best)], *at_s).view(B, n)
        top = torch.where(torch.isfinite(den), den, 0).max(-1, keepdim=True).values
        floor = torch.where(top > 0, min_denominator * top, min_denominator)
        z = (num / torch.maximum(den, floor)).clamp_min(0)
        return torch.softmax(z / temperature, -1)


def library_and_plain(victim, x: torch.Tensor, pts: torch.Tensor, threat, steps: int, repeats: int):
    """Median seconds of the library's A3B and of `plain_a3b`, alternating, after one warm-up each:
    (library s, plain s, max |Δweight|)."""

    def library():
        return a3b(victim, x, pts, threat, steps=steps, generator=torch.Generator().manual_seed(1)).weights

    def plain():
        return plain_a3b(
            victim.policy, x, pts, threat.eps, victim.low, victim.high, steps, torch.Generator().manual_seed(1)
        )

    diff = (library() - plain()).abs().max().item()
    times: dict = {library: [], plain: []}
    for _ in range(repeats):
        for fn in times:
            t0 = time.perf_counter()
            fn()
            times[fn].append(time.perf_counter() - t0)
    return statistics.median(times[library]), statistics.median(times[plain]), diff


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run")
    ap.add_argument("--states", type=int, default=2048)
    ap.add_argument("--neighbours", type=int, default=10)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--eps", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of library and plain torch each")
    ap.add_argument("--no-loop", action="store_true", help="skip the per-state loop")
    args = ap.parse_args()
    victim, x = victim_and_states(args.run, args.states, args.seed)
    if victim.kind != "gaussian":
        raise SystemExit("the plain-torch reference is written for Gaussian MLP actors")
    threat = ThreatModel(args.eps, low=victim.low, high=victim.high)
    pts = neighbourhood(x, threat, args.neighbours, generator=torch.Generator().manual_seed(args.seed))
    t_lib, t_plain, diff_plain = library_and_plain(victim, x, pts, threat, args.steps, args.repeats)
    print(
        f"A3B, {args.states} states × {args.neighbours} neighbours × {args.steps} PGD steps "
        f"({'trained ' + args.run if args.run else 'fresh Hopper-v5 PPO policy'}, "
        f"{torch.get_num_threads()} threads):"
    )
    print(
        f"  library {t_lib:.3f} s, plain torch {t_plain:.3f} s (medians of {args.repeats}), "
        f"ratio {t_lib / t_plain:.2f} (target ≤ 1.1); max |Δweight| {diff_plain:.2e}"
    )
    if args.no_loop:
        return
    batched, t_batched, t_loop, diff = batched_and_loop(victim, x, pts, threat, args.steps)
    *_, diff64 = batched_and_loop(Float64Actor(victim), x.double(), pts.double(), threat, args.steps)
    print(
        f"  batched {t_batched:.3f} s, per-state loop {t_loop:.2f} s, speed-up ×{t_loop / t_batched:.0f} (target ≥ 50)"
    )
    print(f"  max |Δweight| batched vs loop: float32 {diff:.2e}, float64 {diff64:.2e} (target ≤ 1e-5)")
    print(f"  belief stats: {batched.stats()}")


if __name__ == "__main__":
    main()
