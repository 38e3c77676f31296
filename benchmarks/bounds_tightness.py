"""How tight and how fast are IBP and CROWN-IBP on the policies this project trains?

Fresh (untrained) SB3 policies at their default sizes: a Hopper-sized PPO actor (11 inputs,
64-64 Tanh, Gaussian mean over 3 actions), a CartPole DQN (64-64 ReLU), and an Atari NatureCNN
DQN (4×84×84 uint8 frames, 6 actions). For each ε (policy-input units; Atari: ε/255 of
intensity, i.e. ε·255 in the 0–255 SB3 inputs) it prints the mean width of the output bounds
under both methods, the mean spread actually reached inside the box (samples plus sign-gradient
ascent/descent: a lower bound on the true width), the fraction of DQN states certified, and the
time per batched call.

    python benchmarks/bounds_tightness.py [--states 1024] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.dqn.policies import CnnPolicy, DQNPolicy

from acoe import bounds as B


def lr(_):
    return 1e-3


def reached_width(f, lo, hi, steps=20):
    """Mean over states and outputs of (max − min) found inside the box: a lower bound on the
    true output range."""
    high, low = B.attained_extremes(f, lo, hi, steps, halve_every=5)
    return float((high - low).mean())


def timed(fn, repeat=3):
    fn()
    t = time.perf_counter()
    for _ in range(repeat):
        out = fn()
    return out, (time.perf_counter() - t) / repeat


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--states", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    n = args.states

    hopper = ActorCriticPolicy(spaces.Box(-np.inf, np.inf, (11,), np.float32), spaces.Box(-1, 1, (3,), np.float32), lr)
    cartpole = DQNPolicy(spaces.Box(-np.inf, np.inf, (4,), np.float32), spaces.Discrete(2), lr)
    atari = CnnPolicy(spaces.Box(0, 255, (4, 84, 84), np.uint8), spaces.Discrete(6), lr)

    def mean_head(obs):
        pol = hopper
        return pol.action_net(pol.mlp_extractor.forward_actor(pol.features_extractor(obs)))

    print(
        f"{'network':<22} {'ε':>6} {'reached':>9} {'IBP width':>10} {'CROWN-IBP':>10} "
        f"{'cert IBP':>9} {'cert CROWN':>10} {'ms IBP':>8} {'ms CROWN':>9}"
    )
    with torch.no_grad():
        x_h = torch.randn(n, 11)
        x_c = torch.randn(n, 4) * 0.5
    for eps in (0.01, 0.03, 0.1):
        lo, hi = B.box(x_h, eps)
        with torch.no_grad():
            (l1, u1), t1 = timed(lambda: B.policy_output_bounds(hopper, lo, hi))
            (l2, u2), t2 = timed(lambda: B.policy_output_bounds(hopper, lo, hi, method="crown-ibp"))
        reach = reached_width(mean_head, lo[:128], hi[:128])
        print(
            f"{'hopper PPO mean μ':<22} {eps:>6} {reach:>9.4f} {float((u1 - l1).mean()):>10.4f} "
            f"{float((u2 - l2).mean()):>10.4f} {'':>9} {'':>10} {t1 * 1e3:>8.2f} {t2 * 1e3:>9.2f}"
        )
    for eps in (0.01, 0.03, 0.1):
        lo, hi = B.box(x_c, eps)
        with torch.no_grad():
            a = cartpole.q_net(x_c).argmax(-1)
            (l1, u1), t1 = timed(lambda: B.q_bounds(cartpole, lo, hi))
            (l2, u2), t2 = timed(lambda: B.q_bounds(cartpole, lo, hi, method="crown-ibp"))
            c1 = float(B.certified(cartpole, lo, hi, a).float().mean())
            c2 = float(B.certified(cartpole, lo, hi, a, method="crown-ibp").float().mean())
        reach = reached_width(cartpole.q_net, lo[:128], hi[:128])
        print(
            f"{'cartpole DQN Q':<22} {eps:>6} {reach:>9.4f} {float((u1 - l1).mean()):>10.4f} "
            f"{float((u2 - l2).mean()):>10.4f} {c1:>9.1%} {c2:>10.1%} {t1 * 1e3:>8.2f} {t2 * 1e3:>9.2f}"
        )
    m = min(n, 32)
    with torch.no_grad():
        x_a = torch.rand(m, 4, 84, 84)
        a = atari.q_net(x_a * 255).argmax(-1)
    for eps in (1 / 255, 4 / 255):
        lo, hi = B.box(x_a, eps, 0.0, 1.0)
        lo, hi = lo * 255, hi * 255
        with torch.no_grad():
            (l1, u1), t1 = timed(lambda: B.q_bounds(atari, lo, hi), repeat=1)
            (l2, u2), t2 = timed(lambda: B.q_bounds(atari, lo, hi, method="crown-ibp"), repeat=1)
            c1 = float(B.certified(atari, lo, hi, a).float().mean())
            c2 = float(B.certified(atari, lo, hi, a, method="crown-ibp").float().mean())
        print(
            f"{'atari CNN DQN Q':<22} {eps * 255:>4.0f}/255 {'':>9} {float((u1 - l1).mean()):>10.4f} "
            f"{float((u2 - l2).mean()):>10.4f} {c1:>9.1%} {c2:>10.1%} {t1 * 1e3:>8.1f} {t2 * 1e3:>9.1f}"
        )
    print(f"({n} states for the MLPs, {m} Atari frames; 'reached' is a lower bound on the true width)")


if __name__ == "__main__":
    main()
