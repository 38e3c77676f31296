"""WocaR's worst-action search (`worst_q.worst_gaussian_action`): one forward per step against the
plain form's two (a forward for the gradient, another to score the new iterate), side by side in
one run, on Hopper-shaped inputs (11-dim states, 3-dim actions, a 64-64 Q̲) — the same actions bit
for bit, checked here too.

    python benchmarks/worst_action_search.py [--states 2048 --steps 50 --repeats 5 --threads 1]
"""

from __future__ import annotations

import argparse
import time

import torch

from acoe.algorithms.cacoe.blocks import with_target
from acoe.algorithms.worst_q import worst_gaussian_action


def two_forward_search(q, x, mu, lo, hi, steps):
    """The search as first written: step on one forward's gradient, score the step with another."""
    a = torch.minimum(torch.maximum(mu, lo), hi)
    size = (hi - lo) / max(steps, 1)
    with torch.no_grad():
        best, best_q = a.clone(), q(x, a)
    for _ in range(steps):
        a = a.detach().requires_grad_(True)
        with torch.enable_grad():
            (grad,) = torch.autograd.grad(q(x, a).sum(), a)
        a = torch.minimum(torch.maximum(a - size * grad.sign(), lo), hi).detach()
        with torch.no_grad():
            value = q(x, a)
        best = torch.where((value < best_q).unsqueeze(-1), a, best)
        best_q = torch.minimum(value, best_q)
    return best


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=2048)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    q, _ = with_target(11, 3, None, [64, 64])
    x, mu = torch.randn(args.states, 11), 0.5 * torch.randn(args.states, 3)
    lo, hi = mu - 0.3 * torch.rand(args.states, 3), mu + 0.3 * torch.rand(args.states, 3)
    same = torch.equal(
        worst_gaussian_action(q, x, mu, lo, hi, args.steps), two_forward_search(q, x, mu, lo, hi, args.steps)
    )
    t_two = best_time(lambda: two_forward_search(q, x, mu, lo, hi, args.steps), args.repeats)
    t_one = best_time(lambda: worst_gaussian_action(q, x, mu, lo, hi, args.steps), args.repeats)
    print(
        f"{args.states} states × {args.steps} steps, {args.threads} thread(s), best of {args.repeats}: "
        f"two forwards {t_two:.3f} s, one forward {t_one:.3f} s, ratio {t_two / t_one:.2f}×; "
        f"same actions bit for bit: {same}"
    )


if __name__ == "__main__":
    main()
