"""C-ACoE building blocks and δ-PPO end to end."""

import numpy as np
import pytest
import torch

import acoe
from acoe.algorithms.cacoe.blocks import RewardModel, delta_r, delta_to_go, regress, td_targets
from acoe.runs.config import resolve_config
from acoe.runs.training import resume, train


def test_delta_to_go_with_termination_and_truncation():
    # one env, 6 steps: episode A ends by termination after t=1, episode B is truncated after
    # t=3 (bootstrap 10), episode C runs past the rollout's end (bootstrap 20)
    delta = torch.tensor([[1.0], [2.0], [3.0], [4.0], [5.0], [6.0]], dtype=torch.float64)
    dones = torch.tensor([[0.0], [1.0], [0.0], [1.0], [0.0], [0.0]], dtype=torch.float64)
    boot = torch.tensor([[0.0], [0.0], [0.0], [10.0], [0.0], [20.0]], dtype=torch.float64)
    g = 0.5
    out = delta_to_go(delta, dones, boot, g)[:, 0].tolist()
    expect_c5 = 6 + g * 20
    expect_c4 = 5 + g * expect_c5
    expect_b3 = 4 + g * 10
    expect_b2 = 3 + g * expect_b3
    expect_a1 = 2.0
    expect_a0 = 1 + g * 2
    assert out == pytest.approx([expect_a0, expect_a1, expect_b2, expect_b3, expect_c4, expect_c5], abs=1e-12)


def test_delta_to_go_is_batched_over_envs():
    torch.manual_seed(0)
    delta = torch.randn(7, 3, dtype=torch.float64)
    dones = (torch.rand(7, 3) < 0.3).double()
    boot = torch.rand(7, 3, dtype=torch.float64) * dones
    full = delta_to_go(delta, dones, boot, 0.9)
    for e in range(3):
        torch.testing.assert_close(
            delta_to_go(delta[:, e : e + 1], dones[:, e : e + 1], boot[:, e : e + 1], 0.9), full[:, e : e + 1]
        )


def test_reward_model_recovers_a_known_reward():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4000, 3, generator=g) * 2 - 1
    a = torch.randint(0, 2, (4000,), generator=g)
    r = 2 * x[:, 0] - x[:, 1] + 0.5 * a.float() + 0.3 * x[:, 2] ** 2
    torch.manual_seed(0)
    model = RewardModel(3, 2, 2)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    regress(model, opt, (x, a), r, 3000, 128, g)
    xt = torch.rand(500, 3, generator=g) * 2 - 1
    at = torch.randint(0, 2, (500,), generator=g)
    rt = 2 * xt[:, 0] - xt[:, 1] + 0.5 * at.float() + 0.3 * xt[:, 2] ** 2
    with torch.no_grad():
        mse = torch.mean((model(xt, at) - rt) ** 2).item()
    assert mse < 0.01 * rt.var().item(), mse


class LinearReward(torch.nn.Module):
    def forward(self, x, a):
        return x.sum(-1) + 10 * a.float().view(-1)


def test_delta_r_exact():
    x_obs = torch.tensor([[1.0, 1.0]])
    acts = torch.tensor([1.0])
    pts = torch.tensor([[[0.0, 0.0], [1.0, 2.0], [2.0, 2.0]]])
    w = torch.tensor([[0.5, 0.25, 0.25]], dtype=torch.float64)
    # r(s_o, a) = 2 + 10; neighbours: 10, 13, 14 → Σ b r = 5 + 3.25 + 3.5 = 11.75
    assert delta_r(LinearReward(), x_obs, acts, pts, w).tolist() == pytest.approx([0.25])


def test_td_targets_exact():
    x_next = torch.tensor([[1.0, 2.0], [0.5, 0.5]])
    r = torch.tensor([1.0, -1.0])
    alive = torch.tensor([1.0, 0.0])
    # continuous: Q(s', μ) = 3 + 10·μ with μ = 0.5 → 8; the second step is terminal
    mu = torch.tensor([[0.5], [2.0]])
    assert td_targets(LinearReward(), r, x_next, mu, None, alive, 0.5).tolist() == pytest.approx([5.0, -1.0])
    # discrete: E_a' Q = 3 + 10·(0.25·0 + 0.75·1) = 10.5
    probs = torch.tensor([[0.25, 0.75], [0.5, 0.5]])
    out = td_targets(LinearReward(), r, x_next, None, probs, torch.ones(2), 0.5)
    assert out.tolist() == pytest.approx([1 + 0.5 * 10.5, -1 + 0.5 * (1 + 5)])


def test_q_proxy_iteration_recovers_a_known_q():
    """Expected-SARSA sweeps with r = 1 + a, γ = 0.5, uniform π over two actions:
    Q(s, a) = 1 + a + 0.5·E[Q] with E[Q] = 1.5 / 0.5 = 3 → Q(s, a) = 2.5 + a."""
    g = torch.Generator().manual_seed(0)
    x, x_next = torch.rand(2000, 2, generator=g), torch.rand(2000, 2, generator=g)
    a = torch.randint(0, 2, (2000,), generator=g)
    torch.manual_seed(0)
    q = RewardModel(2, 2, 2)
    opt = torch.optim.Adam(q.parameters(), lr=3e-3)
    probs = torch.full((2000, 2), 0.5)
    for _ in range(60):
        target = td_targets(q, 1.0 + a.float(), x_next, None, probs, torch.ones(2000), 0.5)
        regress(q, opt, (x, a), target, 20, 256, g)
    with torch.no_grad():
        got = q(x[:100], a[:100])
    assert torch.allclose(got, 2.5 + a[:100].float(), atol=0.1), got[:5]


def test_q_proxy_estimator_trains_and_logs_stats(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "a3b-ppo",
        "--steps",
        "1024",
        "--out",
        "q",
        "--no-progress",
        "--set",
        "reward_estimator=q_proxy",
        "--set",
        "n_steps=128",
        "--set",
        "n_envs=2",
        "--set",
        "neighbours=3",
        "--set",
        "pgd_steps=3",
    )
    assert code == 0, err
    import csv

    rows = list(csv.DictReader(open(tmp_path / "q" / "stats.csv")))
    assert [int(r["step"]) for r in rows] == [256, 512, 768, 1024]
    for key in (
        "belief_ess",
        "delta_r_mean",
        "delta_hat_mean",
        "reward_loss",
        "delta_loss",
        "belief_clamped",
        "delta_hat_std",
        "advantage_std",
        "correction_scale",
        "seconds",
    ):
        assert all(np.isfinite(float(r[key])) for r in rows), key
    for r in rows:  # the spread of λ·δ̂ over that of Â, as logged separately
        want = 0.2 * float(r["delta_hat_std"]) / float(r["advantage_std"])
        assert float(r["correction_scale"]) == pytest.approx(want, rel=1e-6)
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "a3b-ppo", "--set", "reward_estimator=wocar", "--out", "x"
    )
    assert code == 2 and "unknown reward_estimator 'wocar'" in err


def test_delta_ppo_on_pixels_uses_cnn_features(tmp_path):
    cfg = resolve_config(
        "ALE/Pong-v5",
        "a3b-ppo",
        overrides={
            "n_envs": "2",
            "n_steps": "32",
            "n_minibatches": "2",
            "n_epochs": "1",
            "neighbours": "2",
            "pgd_steps": "2",
            "reward_buffer": "128",
        },
        extra={"steps": 128},
    )
    result = train(cfg, tmp_path / "pong", progress=False)
    model = result.agent.model
    assert model.reward_model.net[0].in_features == model.policy.features_dim + 6  # 512 features + 6 actions
    assert model.delta_net.net[0].in_features == model.policy.features_dim
    assert model.parts[0].reward_data[0][0].dtype == torch.uint8
    rows = (tmp_path / "pong" / "stats.csv").read_text().splitlines()
    assert len(rows) == 3 and "belief_ess" in rows[0]
    loaded = acoe.load(tmp_path / "pong")
    a = torch.cat([p.flatten() for p in model.reward_model.parameters()])
    b = torch.cat([p.flatten() for p in loaded.model.reward_model.parameters()])
    assert torch.equal(a, b)


def _policy_params(model):
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


@pytest.mark.parametrize("algo", ["a2b-ppo", "a3b-ppo"])
def test_lambda_zero_is_plain_ppo(tmp_path, algo):
    common = {"steps": 1024, "seed": 1}
    ppo = train(resolve_config("CartPole-v1", "ppo", extra=common), tmp_path / "ppo", progress=False)
    over = {"robust_lambda": "0", "pgd_steps": "3"}
    delta = train(resolve_config("CartPole-v1", algo, overrides=over, extra=common), tmp_path / "delta", progress=False)
    assert torch.equal(_policy_params(ppo.agent.model), _policy_params(delta.agent.model))
    with_lambda = train(
        resolve_config("CartPole-v1", algo, overrides={"pgd_steps": "3"}, extra=common),
        tmp_path / "lam",
        progress=False,
    )
    assert not torch.equal(_policy_params(ppo.agent.model), _policy_params(with_lambda.agent.model))


def test_a3b_ppo_continuous_trains_logs_saves_resumes(tmp_path):
    cfg = resolve_config(
        "InvertedPendulum-v5",
        "a3b-ppo",
        overrides={"n_steps": "512", "n_minibatches": "8", "pgd_steps": "5", "checkpoint_every": "512"},
        extra={"steps": 1536},
    )

    def stop(run):
        if run.meta["steps_done"] >= 1024 and run.meta["status"] == "running":
            raise KeyboardInterrupt

    with pytest.raises(acoe.core.errors.AcoeError, match="interrupted"):
        train(cfg, tmp_path / "run", progress=False, on_checkpoint=stop)
    result = resume(tmp_path / "run", progress=False)
    assert result.agent.model.num_timesteps == 1536
    model = result.agent.model
    loaded = acoe.load(tmp_path / "run")
    assert type(loaded.model).__name__ == "RobustPPO" and [type(p).__name__ for p in loaded.model.parts] == ["CACoE"]
    for name in ("reward_model", "delta_net"):
        a = torch.cat([p.flatten() for p in getattr(model, name).parameters()])
        b = torch.cat([p.flatten() for p in getattr(loaded.model, name).parameters()])
        assert torch.equal(a, b)
    np.testing.assert_array_equal(
        result.agent.evaluate(episodes=2, seed=0).returns, loaded.evaluate(episodes=2, seed=0).returns
    )
    events = list((tmp_path / "run" / "tb").rglob("events.out.tfevents*"))
    assert events and any(b"cacoe/belief_ess" in e.read_bytes() for e in events)


def test_delta_ppo_cli_end_to_end(cli, tmp_path):
    code, out, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "a2b-ppo",
        "--steps",
        "512",
        "--out",
        "r",
        "--no-progress",
        "--set",
        "neighbours=4",
    )
    assert code == 0, err
    code, out, err = cli("evaluate", "r", "--episodes", "2", "--attack", "none", "--attack", "mad")
    assert code == 0, err
    assert "a2b-ppo" in out
    code, _, err = cli("train", "--env", "CartPole-v1", "--algo", "a3b-ppo", "--set", "belief=nope", "--out", "x")
    assert code == 2 and "unknown belief 'nope'" in err
    code, _, err = cli("train", "--env", "CartPole-v1", "--algo", "a3b-ppo", "--set", "temperature=0", "--out", "x")
    assert code == 2 and "temperature must be positive" in err


def test_reference_profile_fills_what_the_user_did_not_set():
    hp = resolve_config("Hopper-v5", "a3b-ppo", overrides={"profile": "reference", "smoothness_coef": "0.3"}).hp
    assert (hp.neighbourhood, hp.temperature, hp.normalize_terms, hp.lambda_warmup) == ("reference", 0.01, True, 1.0)
    assert hp.smoothness_coef == 0.3 and hp.smoothness_eps == 0.075
    paper = resolve_config("Hopper-v5", "a3b-ppo").hp
    assert (paper.neighbourhood, paper.normalize_terms, paper.smoothness_coef) == ("uniform", False, 0.0)
    assert resolve_config("Hopper-v5", "a2b-ppo").hp.temperature == 1.0
    with pytest.raises(acoe.core.errors.AcoeError, match="unknown profile"):
        resolve_config("Hopper-v5", "a3b-ppo", overrides={"profile": "nonsense"})


def test_smoothness_term_trains_and_makes_the_policy_smoother(tmp_path):
    from acoe.attacks import make_attack
    from acoe.attacks.gradient import objective
    from acoe.policy.threat import ThreatModel

    common = {"steps": 2048, "seed": 0}
    over = {
        "n_steps": "1024",
        "n_minibatches": "8",
        "pgd_steps": "3",
        "robust_lambda": "0",
        "smoothness_warmup": "0",
        "smoothness_steps": "3",
        "smoothness_eps": "0.3",
    }
    plain = train(
        resolve_config("InvertedPendulum-v5", "a3b-ppo", overrides=over, extra=common), tmp_path / "a", progress=False
    ).agent
    smooth = train(
        resolve_config("InvertedPendulum-v5", "a3b-ppo", overrides={**over, "smoothness_coef": "1.0"}, extra=common),
        tmp_path / "b",
        progress=False,
    ).agent
    kls = []
    for agent in (plain, smooth):
        victim = agent.victim()
        venv = agent.make_env(n_envs=4, seed=0)
        x = victim.to_input(venv.reset())
        for _ in range(30):
            x = torch.cat([x, victim.to_input(venv.step(agent.act(x[-4:].numpy()))[0])])
        low, high = agent.input_bounds()
        out = make_attack("mad:steps=50", ThreatModel(0.3, low=low, high=high))(victim, x)  # close to the max
        with torch.no_grad():
            kls.append(objective(victim, "kl", x)(out).mean().item())
    assert kls[1] < kls[0], kls


DQN_FAST = {
    "learning_starts": "300",
    "gradient_steps": "4",
    "train_freq": "16",
    "belief_fraction": "0.25",
    "pgd_steps": "3",
    "neighbours": "4",
}


def test_delta_dqn_lambda_zero_is_plain_dqn(tmp_path):
    common = {"steps": 1200, "seed": 2}
    plain = {k: v for k, v in DQN_FAST.items() if k in ("learning_starts", "gradient_steps", "train_freq")}
    dqn = train(resolve_config("CartPole-v1", "dqn", overrides=plain, extra=common), tmp_path / "dqn", progress=False)
    delta = train(
        resolve_config("CartPole-v1", "a3b-dqn", overrides={**DQN_FAST, "robust_lambda": "0"}, extra=common),
        tmp_path / "delta",
        progress=False,
    )
    q = lambda m: torch.cat([p.detach().flatten() for p in m.policy.q_net.parameters()])  # noqa: E731
    assert torch.equal(q(dqn.agent.model), q(delta.agent.model))
    logged = delta.agent.model.logger.name_to_value  # δ statistics were recorded
    assert logged and logged["cacoe/decision_changed"] == 0.0  # λ = 0 changes no decision


@pytest.mark.parametrize("target", ["min", "policy"])
def test_delta_dqn_acts_on_q_minus_lambda_delta_and_round_trips(cli, tmp_path, target):
    over = [f"--set={k}={v}" for k, v in {**DQN_FAST, "delta_target": target, "belief": "a2b"}.items()]
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "a2b-dqn", "--steps", "800", "--out", "r", "--no-progress", *over
    )
    assert code == 0, err
    agent = acoe.load("r")
    pol = agent.model.policy
    assert (
        type(agent.model).__name__ == "RobustDQN"
        and type(pol).__name__ == "DeltaDQNPolicy"
        and pol.robust_lambda == 0.2
    )
    assert any(p.abs().sum() > 0 for p in pol.delta_net.parameters())
    venv = agent.make_env(n_envs=3, seed=0)
    obs = venv.reset()
    with torch.no_grad():
        scores = pol.action_scores(torch.as_tensor(obs))
    np.testing.assert_array_equal(agent.act(obs), scores.argmax(-1).numpy())
    victim = agent.victim()
    torch.testing.assert_close(victim.dist(victim.to_input(obs)).logits, scores)
    code, out, err = cli("evaluate", "r", "--episodes", "1", "--attack", "none", "--attack", "pgd")
    assert code == 0, err
    code, _, err = cli("train", "--env", "Pendulum-v1", "--algo", "a3b-dqn", "--out", "x")
    assert code == 2 and "a3b-dqn needs a Discrete action space" in err


@pytest.mark.parametrize("profile", ["paper", "reference", "official"])
def test_graph_free_gradients_train_a3b_ppo_as_autograd_bit_for_bit(tmp_path, monkeypatch, profile):
    """The surrogate's, the smoothness term's and the worst-action search's hand gradients give the
    networks autograd's paths train, bit for bit (Hopper: float64 inputs, float32 networks)."""
    import acoe.algorithms.worst_q as wq
    from acoe.algorithms import sa_ppo
    from acoe.algorithms.cacoe.beliefs import _RowsKL

    over = {
        "n_envs": "2",
        "n_steps": "128",
        "n_minibatches": "4",
        "n_epochs": "2",
        "neighbours": "3",
        "pgd_steps": "6",
        "smoothness_steps": "3",
        "worst_steps": "4",
        "q_epochs": "2",
        "q_minibatches": "4",
        "delta_epochs": "2",
        "delta_minibatches": "4",
        "smoothness_warmup": "0",
        "lambda_warmup": "0",
        "profile": profile,
    }

    def nets(name):
        cfg = resolve_config("Hopper-v5", "a3b-ppo", overrides=over, extra={"steps": 512, "seed": 3})
        model = train(cfg, tmp_path / name, progress=False).agent.model
        return torch.cat(
            [
                p.detach().flatten()
                for n in ("policy", "worst_q", "delta_net", "reward_model")
                if hasattr(model, n)
                for p in getattr(model, n).parameters()
            ]
        )

    fast = nets("fast")
    monkeypatch.setattr(_RowsKL, "value_and_grad", lambda self: None)
    monkeypatch.setattr(wq, "critic_value_and_action_grad", lambda q, x: None)
    monkeypatch.setattr(sa_ppo, "gaussian_divergence_grad", lambda head, clean, with_value=True: None)
    assert torch.equal(nets("ref"), fast)
