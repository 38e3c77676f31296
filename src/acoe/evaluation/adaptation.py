"""Test-time adaptation over a set of policies (Protected): EXP3 picks the member that plays each
round, one episode per round, against a fixed attacker; then the final distribution is scored.

`adapt(agent, attack, rounds, ...)` plays rounds 1..T: round t draws member i from p_t (p_1
uniform), plays one episode (episode index ``ROUND_BASE + t − 1`` of the evaluation seed, so the
rounds never replay a scored episode) and updates EXP3 with its return. It then scores `episodes`
episodes (indices 0..N−1 of the seed: the episodes `acoe evaluate` plays for every other
method), episode k played by a member drawn from p_T, the distribution round T was played with.
So ``rounds=1`` scores the uniform mixture of the set and never adapts (Protected†), and with
T rounds the scored distribution has seen T − 1 updates; the T-th return is recorded but only
round T+1 would read it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from ..core.errors import AcoeError
from ..core.files import atomic_write_text
from ..envs.episodes import AttackedPolicy, Episode, EvalResult, evaluate
from .exp3 import EXP3

#: episode index of round 1 (far from the scored episodes 0..N−1)
ROUND_BASE = 1_000_000


def policy_set(agent) -> list[dict]:
    """The state dicts of the agent's set ``[K]``: a Protected run's earlier members, then its
    own policy; an error for a run without a set."""
    members = getattr(agent.model, "protected_members", None)
    if members is None:
        raise AcoeError(
            f"--rounds adapts over a set of policies; run {agent.run.path if agent.run else ''} "
            f"({agent.config.algo}) has none (train one with --algo protected-ppo)"
        )
    own = {k: v.clone() for k, v in agent.model.policy.state_dict().items()}
    return [{k: v.clone() for k, v in m.state_dict().items()} for m in members] + [own]


@dataclass
class Adaptation:
    """One adaptation: the distribution before each round ``[T, K]`` (row t: p_{t+1}), the arm
    and return of each round ``[T]``, the scored distribution ``[K]`` and the scored episodes
    (extras: ``member``)."""

    probs: np.ndarray
    arms: np.ndarray
    round_returns: np.ndarray
    final: np.ndarray
    result: EvalResult

    def describe(self) -> dict:
        return {
            "rounds": int(len(self.arms)),
            "members": int(self.probs.shape[1]),
            "final_probs": [round(float(p), 6) for p in self.final],
            "round_arms": [int(a) for a in self.arms],
            "round_returns": [round(float(r), 4) for r in self.round_returns],
            "round_probs": [[round(float(p), 6) for p in row] for row in self.probs],
        }


def write_rounds(run, attack: str, eps: float, seed: int, params: dict):
    """Write an adaptation's rounds as ``adaptation/{attack}-eps{ε}-T{T}-seed{seed}.csv`` in the run
    directory (round, member, return, then p_i before the round: the convergence of the weights)
    and its plot beside it (`.png`); returns the CSV's path."""
    import csv
    import io

    a = params["adaptation"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["round", "member", "return", *[f"p{i}" for i in range(a["members"])]])
    for t, (arm, ret, probs) in enumerate(zip(a["round_arms"], a["round_returns"], a["round_probs"]), 1):
        w.writerow([t, arm, ret, *probs])
    path = run.path / "adaptation" / f"{attack}-eps{eps:g}-T{a['rounds']}-seed{seed}.csv"
    path.parent.mkdir(exist_ok=True)
    atomic_write_text(path, buf.getvalue())
    plot_rounds(np.asarray(a["round_probs"]), path.with_suffix(".png"), f"EXP3 weights, {attack} ε {eps:g}")
    return path


def plot_rounds(probs: np.ndarray, path, title: str = "") -> None:
    """The convergence of the weights: p_i before each round ``[T, K]`` against the round, a line
    per member, as a PNG at `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    rounds = np.arange(1, len(probs) + 1)
    for i in range(probs.shape[1]):
        ax.plot(rounds, probs[:, i], label=f"member {i}", drawstyle="steps-post")
    ax.set_xlabel("round")
    ax.set_ylabel("probability before the round")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend(fontsize="small", ncol=2)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def _play(agent, attack, episode_indices: list[int], seed: int, n_envs: int) -> list[Episode]:
    """The episodes with these indices (of evaluation seed `seed`) by the agent's current policy,
    in the order given; attacked when `attack` is given."""
    if not episode_indices:
        return []
    n = min(n_envs, len(episode_indices))
    venv = agent.make_env(n_envs=n, seed=seed, indices=list(episode_indices))
    try:
        if attack is not None:
            attack.bind(venv)
            policy: Callable[[np.ndarray], np.ndarray] = AttackedPolicy(agent.victim(), attack)
        else:
            policy = agent.actor(True)
            agent.reset(n)
        return evaluate(policy, venv, len(episode_indices)).episodes
    finally:
        venv.close()


def adapt(
    agent,
    attack,
    rounds: int,
    episodes: int = 50,
    seed: int = 0,
    lr: float = 5.0,
    normalizer: float = 6000.0,
    n_envs: int = 1,
    progress=None,
) -> Adaptation:
    """EXP3 over the agent's set for `rounds` rounds against `attack` (None: clean), then
    `episodes` scored episodes from the final distribution (see the module docstring). The draws
    come from generators seeded by `seed`; the agent's own policy is restored afterwards."""
    if rounds < 1:
        raise AcoeError(f"--rounds must be at least 1, got {rounds}")
    if episodes < 1:
        raise AcoeError(f"episodes must be positive, got {episodes}")
    members = policy_set(agent)
    if attack is not None:
        attack.check(agent.victim())
    k = len(members)
    bandit = EXP3(k, rounds, lr=lr, normalizer=normalizer, seed=seed)
    policy = agent.model.policy
    probs, arms, rets = [], [], []
    try:
        for t in range(rounds):
            probs.append(bandit.probs())
            arm = bandit.sample()
            policy.load_state_dict(members[arm])
            ep = _play(agent, attack, [ROUND_BASE + t], seed, 1)[0]
            arms.append(arm)
            rets.append(ep.ret)
            if t < rounds - 1:  # the last return would only move the distribution of a round T + 1
                bandit.update(arm, ep.ret)
            if progress is not None:
                progress(t + 1)
        final = probs[-1]
        draw = np.random.default_rng([seed, 1]).choice(k, size=episodes, p=final)
        scored: dict[int, Episode] = {}
        for arm in np.unique(draw):
            idx = [int(i) for i in np.flatnonzero(draw == arm)]
            policy.load_state_dict(members[int(arm)])
            for i, ep in zip(idx, _play(agent, attack, idx, seed, n_envs)):
                ep.extras = {**ep.extras, "member": int(arm)}
                scored[i] = ep
    finally:
        with torch.no_grad():
            policy.load_state_dict(members[-1])
    return Adaptation(
        np.array(probs),
        np.array(arms),
        np.array(rets),
        np.asarray(final),
        EvalResult([scored[i] for i in range(episodes)]),
    )
