"""The worst-case critic Q̲'s attacker radius ε_w (WocaR-PPO, RAD-PPO; A3B official reads the same
`WorstAttackCritic`): the MuJoCo presets' 0.01 (version 2) against the paper's training ε 0.075.

Q̲(s, a) is the value under an attacker who picks, at every later state, the worst action the
policy can be pushed to within the ε_w ball, so on the states the clean policy visits it must not
exceed the clean policy's value Q^π(s, μ(s)) — estimated here by the discounted return-to-go of a
held-out clean episode (evaluation seed 1000, no training seed), on the training reward scale
(the return normalizer's σ). Informative (docs/results.md): the box of μ narrower than the action
range and Q̲ tracking the return (Pearson r ≥ 0.5).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from acoe.runs.config import resolve_config

BENCH = Path(__file__).resolve().parents[1] / "results" / "bench" / "baselines-hopper"


def _run(prefix: str) -> Path:
    (path,) = sorted(BENCH.glob(f"{prefix}_*"))
    return path


def _clean_episode(agent, seed: int = 1000, limit: int | None = None):
    """(policy inputs ``[T, obs]``, raw rewards ``[T]``) of one deterministic clean episode."""
    victim = agent.victim()
    venv = agent.make_env(n_envs=1, seed=seed, episodes=1)
    xs, rewards = [], []
    obs = venv.reset()
    try:
        while limit is None or len(xs) < limit:
            x = victim.to_input(obs)
            xs.append(x)
            obs, reward, done, _ = venv.step(victim.act(x).cpu().numpy())
            rewards.append(float(reward[0]))
            if done[0]:
                break
    finally:
        venv.close()
    return victim, torch.cat(xs), np.asarray(rewards)


def _normalized_returns_to_go(rewards: np.ndarray, gamma: float, run: Path) -> np.ndarray:
    """Σ_k γ^k r_{t+k} to the episode's end ``[T]``, over the run's return normalizer's σ (the
    scale Q̲ learns on: SB3's VecNormalize reward scaling)."""
    (stats,) = sorted(run.glob("checkpoints/*/vecnormalize.pkl"))[-1:]
    with open(stats, "rb") as f:
        ret_var = float(pickle.load(f).ret_rms.var)
    discounts = gamma ** np.arange(len(rewards))
    tails = np.cumsum((rewards * discounts)[::-1])[::-1]  # Σ_{k ≥ t} γ^k r_k
    return tails / discounts / np.sqrt(ret_var + 1e-8)


def _critic_on_clean_states(run: Path):
    from acoe.algorithms.worst_q import WorstAttackCritic
    from acoe.runs.agent import load

    torch.set_num_threads(1)
    agent = load(run, device="cpu")
    victim, x, rewards = _clean_episode(agent)
    with torch.no_grad():
        mu = victim.dist(x).mean
        q = WorstAttackCritic.of(agent.model).worst_q(x.float(), mu.float()).reshape(-1).double().numpy()
    return agent, victim, x, q, _normalized_returns_to_go(rewards, float(agent.model.gamma), run)


@pytest.mark.parametrize("algo", ["wocar-ppo", "rad-ppo"])
@pytest.mark.parametrize("env", ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5"])
def test_the_mujoco_presets_bound_the_attacker_set_at_eps_w_0_01(algo, env):
    cfg = resolve_config(env, algo)
    assert (cfg.hp.worst_eps, cfg.preset_version) == (0.01, 2)
    # the SGLD term keeps the training ε (the released configs')
    big = {"wocar-ppo": 0.15, "rad-ppo": 0.1}[algo]
    assert cfg.hp.sa_eps == {"Hopper-v5": 0.075, "Walker2d-v5": 0.05, "HalfCheetah-v5": big, "Ant-v5": big}[env]
    # the paper's literal setting stays one --set away
    assert resolve_config(env, algo, overrides={"worst_eps": "0.075"}).hp.worst_eps == 0.075


def test_at_eps_w_0_01_the_box_of_mu_is_inside_the_action_range_and_at_0_075_it_is_not():
    """The committed A3B (official) seed-0 Hopper run (trained at ε_w 0.01), 200 clean states:
    the IBP box of μ per action dimension against the range [−1, 1]."""
    from acoe import bounds
    from acoe.runs.agent import load

    torch.set_num_threads(1)
    agent = load(_run("hopper-v5_a3b-official_s0"), device="cpu")
    victim, x, _ = _clean_episode(agent, limit=200)
    space = agent.model.action_space
    span = float(np.mean(space.high - space.low))
    dtype = next(agent.model.policy.parameters()).dtype
    share = {}
    for eps in (0.01, 0.075):
        lo, hi = victim.network_box(x, victim.threat(eps, "policy"), dtype)
        with torch.no_grad():
            lb, ub = bounds.policy_output_bounds(agent.model.policy, lo, hi, method="ibp")
        share[eps] = float((ub - lb).mean()) / span
    assert share[0.01] < 0.5 < 1.0 < share[0.075], share


def test_at_eps_w_0_01_the_worst_case_critic_stays_below_the_clean_value_and_tracks_it():
    """A3B (official) seed 0, 1M steps at ε_w 0.01, one held-out clean episode (750 states here:
    Q̲ ≤ the return-to-go on every one, r 0.83)."""
    _, _, x, q, g = _critic_on_clean_states(_run("hopper-v5_a3b-official_s0"))
    assert len(q) >= 200
    assert np.mean(q <= g) >= 0.99, np.mean(q <= g)
    assert q.mean() < g.mean()
    assert np.corrcoef(q, g)[0, 1] >= 0.5


def test_at_the_papers_eps_w_the_critic_is_a_bound_that_does_not_track_the_return():
    """The finding behind the default: WocaR-PPO seed 0 trained at ε_w 0.075 (preset version 1).
    Q̲ still stays below the clean value, but far below it (−1.27 against 2.82 on 1,000 states
    here) and uncorrelated with it (r 0.09)."""
    agent, _, _, q, g = _critic_on_clean_states(_run("hopper-v5_wocar-ppo_s0"))
    assert agent.config.hp.worst_eps == 0.075 and agent.config.preset_version == 1
    assert np.mean(q <= g) >= 0.99
    assert q.mean() < 0 < g.mean()
    assert np.corrcoef(q, g)[0, 1] < 0.5


@pytest.mark.slow
def test_a_short_wocar_run_at_the_default_eps_w_keeps_its_critic_below_the_clean_value(tmp_path):
    """8,192 steps of WocaR-PPO on Hopper-v5 at the MuJoCo preset (ε_w 0.01), a held-out episode
    (43 states here: Q̲ ≤ the return-to-go on 40, mean 0.28 against 1.55). This young critic is
    still nearly flat, so the states it overestimates are the last three before the fall, where
    the return-to-go goes to 0; the trained run's test above is the bound on every state."""
    from acoe.runs.training import train

    cfg = resolve_config("Hopper-v5", "wocar-ppo", extra={"steps": 8192, "seed": 0})
    assert cfg.hp.worst_eps == 0.01
    train(cfg, tmp_path / "run", progress=False)
    _, _, _, q, g = _critic_on_clean_states(tmp_path / "run")
    assert np.mean(q <= g) >= 0.9, (np.mean(q <= g), q.mean(), g.mean())
    assert q.mean() < g.mean()
    assert np.all((q <= g)[: len(q) - 5])  # only where the episode is about to end
