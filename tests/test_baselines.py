"""The baselines — RADIAL, CAR-DQN, CARRL, WocaR, the official A3B recipe on WocaR's critic and RAD-PPO
— their schedules, the DQN natural variants they build on (dueling head, double-DQN target,
min(δ², |δ|)), the bounds they use, each end to end, and that each reduces to its natural variant
at robustness weight 0."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import acoe
from acoe import bounds
from acoe.algorithms.base import Part, td_error_loss
from acoe.algorithms.car_dqn import soft_worst
from acoe.algorithms.radial import categorical_logp_bounds, gaussian_logp_bounds, worst_clipped_surrogate
from acoe.algorithms.schedules import progress_weight, ramp
from acoe.core.errors import AcoeError
from acoe.policy.dueling import DuelingHead
from acoe.runs.config import resolve_config
from acoe.runs.training import train

PPO_FAST = {"n_envs": "2", "n_steps": "128", "n_minibatches": "4", "n_epochs": "2"}
WOCAR_FAST = {"q_epochs": "2", "q_minibatches": "4", "sa_warmup": "0.3"}
OFFICIAL_FAST = {
    "profile": "official",
    "delta_epochs": "2",
    "delta_minibatches": "4",
    "q_epochs": "2",
    "q_minibatches": "4",
    "smoothness_steps": "2",
    "pgd_steps": "3",
    "worst_steps": "5",
}
RAD_FAST = {
    "q_epochs": "2",
    "q_minibatches": "4",
    "rad_epochs": "2",
    "rad_minibatches": "4",
    "sa_warmup": "0.3",
    "worst_steps": "5",
}
DQN_FAST = {
    "learning_starts": "200",
    "train_freq": "4",
    "gradient_steps": "1",
    "target_update_interval": "100",
    "buffer_size": "2000",
}


def _params(model) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def _train(tmp_path, name, env, algo, steps, **over):
    cfg = resolve_config(env, algo, overrides={k: str(v) for k, v in over.items()}, extra={"steps": steps, "seed": 3})
    return train(cfg, tmp_path / name, progress=False).agent.model


# -- schedules ------------------------------------------------------------------------------------
def test_ramps_hand_computed():
    assert ramp(0.1, 0.25, 0.5) == 0.0 and ramp(0.5, 0.25, 0.5) == 0.5 and ramp(0.8, 0.25, 0.5) == 1.0
    # smoothed, m 0.25, β 4: at the mid point v = m / ((1 − m)·β + m) = 1/13; before it α·u⁴
    assert ramp(0.25 + 0.5 * 0.25, 0.25, 0.5, "smoothed") == pytest.approx(1 / 13)
    alpha = 1 / (0.25**3 * 3.25)
    assert ramp(0.25 + 0.5 * 0.1, 0.25, 0.5, "smoothed") == pytest.approx(alpha * 0.1**4)
    assert ramp(0.25 + 0.5 * 0.625, 0.25, 0.5, "smoothed") == pytest.approx(1 / 13 + (12 / 13) * 0.5)
    # expo: floor at the start, geometric to the mid point, where r·ln r = m/((1 − m)·floor)
    floor = 1e-10 / 0.075
    assert ramp(0.0, 0.25, 0.5, "expo", floor=floor) == floor
    v_mid = ramp(0.25 + 0.5 * 0.25, 0.25, 0.5, "expo", floor=floor)
    r = v_mid / floor
    assert r * math.log(r) == pytest.approx(0.25 / 0.75 / floor, rel=1e-9)
    for kind in ("linear", "smoothed", "expo"):
        values = [ramp(p, 0.25, 0.5, kind) for p in np.linspace(0, 1, 401)]
        assert all(b >= a for a, b in zip(values, values[1:])) and values[-1] == 1.0
        # continuous at the mid point
        mid = 0.25 + 0.5 * 0.25
        assert abs(ramp(mid - 1e-9, 0.25, 0.5, kind) - ramp(mid, 0.25, 0.5, kind)) < 1e-6
    assert ramp(0.3, 0.3, 0.0) == 1.0 and ramp(0.29, 0.3, 0.0) == 0.0
    with pytest.raises(ValueError, match="unknown schedule"):
        ramp(0.5, 0, 1, "cosine")


# -- dueling heads and their bounds ---------------------------------------------------------------
@pytest.mark.parametrize("arch", [[], [8], [8, 6]])
def test_dueling_head_as_one_mlp_is_exact_and_bounds_contain_samples(arch):
    torch.manual_seed(0)
    head = DuelingHead(5, 3, arch).double()
    x = torch.randn(16, 5, dtype=torch.float64)
    q = head(x)
    torch.testing.assert_close(q, head.advantage(x) - head.advantage(x).mean(1, keepdim=True) + head.value(x))
    torch.testing.assert_close(head.as_sequential()(x), q, rtol=0, atol=1e-12)
    lo, hi = x - 0.1, x + 0.1
    xs = (lo + (hi - lo) * torch.rand(500, 16, 5, dtype=torch.float64)).reshape(-1, 5)
    qs = head(xs).reshape(500, 16, 3)
    for method in ("ibp", "crown-ibp"):
        l, u = bounds.bound(head, lo, hi, method)
        assert bool(((qs >= l - 1e-12) & (qs <= u + 1e-12)).all()), method
        l0, u0 = bounds.bound(head, x, x, method)
        torch.testing.assert_close(l0, q, rtol=0, atol=1e-10)
        torch.testing.assert_close(u0, q, rtol=0, atol=1e-10)
    # as tight as bounding the two streams apart (tighter without hidden layers: one linear map)
    l, u = bounds.bound(head, lo, hi, "ibp")
    lf, uf = bounds.dueling_q_bounds(None, head.value, head.advantage, lo, hi)
    assert bool((u - l <= uf - lf + 1e-12).all())
    # the margin folded into the same layer: at least the difference of separate bounds
    a = q.argmax(1)
    margin = bounds.q_margin_lower(torch.nn.Sequential(head), lo, hi, a)
    assert bool((margin >= l.gather(1, a.view(-1, 1)) - u - 1e-12).all())


def test_dueling_advantage_bounds_contain_the_centred_advantage():
    torch.manual_seed(1)
    head = DuelingHead(4, 3, [6]).double()
    x = torch.randn(8, 4, dtype=torch.float64)
    lo, hi = x - 0.2, x + 0.2
    l, u = bounds.dueling_advantage_bounds(None, head.advantage, lo, hi)
    xs = (lo + (hi - lo) * torch.rand(400, 8, 4, dtype=torch.float64)).reshape(-1, 4)
    adv = head.advantage(xs)
    centred = (adv - adv.mean(1, keepdim=True)).reshape(400, 8, 3)
    assert bool(((centred >= l - 1e-12) & (centred <= u + 1e-12)).all())


def test_dueling_dqn_trains_saves_loads_and_certifies(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "dqn",
        "--steps",
        "400",
        "--out",
        "r",
        "--no-progress",
        "--set",
        "dueling=true",
        *[f"--set={k}={v}" for k, v in DQN_FAST.items()],
    )
    assert code == 0, err
    agent = acoe.load(tmp_path / "r")
    assert type(agent.model.policy.q_net.q_net).__name__ == "DuelingHead"
    for bound in ("ibp", "crown-ibp"):
        code, out, err = cli("certify", "r", "--eps", "0.01", "--episodes", "1", "--bound", bound)
        assert code == 0, err


# -- the DQN natural variants ---------------------------------------------------------------------
class Probe(Part):
    """Records what the learner hands the parts on each replay batch."""

    prefix = "probe"
    seen: list = []

    def loss(self, algo, data, out):
        pol = algo.policy
        with torch.no_grad():
            best = pol.q_net(data.next_observations).argmax(1, keepdim=True)
            double = data.rewards + (1 - data.dones) * algo.gamma * pol.q_net_target(data.next_observations).gather(
                1, best
            )
            err = out["q"].gather(1, data.actions.long()) - out["target"]
        Probe.seen.append((out["target"].clone(), double, out["td_loss"].detach(), err))
        return {}


@pytest.mark.parametrize("td_loss", ["huber", "min-sq-abs"])
def test_double_q_target_and_td_loss_are_what_the_learner_uses(td_loss):
    from stable_baselines3.common.env_util import make_vec_env

    from acoe.algorithms.base import RobustDQN
    from acoe.algorithms.dqn import DQNParams

    Probe.seen = []
    hp = DQNParams(double_q=True, td_loss=td_loss)
    model = RobustDQN(
        "MlpPolicy",
        make_vec_env("CartPole-v1", n_envs=1, seed=0),
        seed=0,
        device="cpu",
        learning_starts=100,
        train_freq=4,
        target_update_interval=50,
        parts=(Probe,),
        hp=hp,
    )
    model.learn(400)
    assert len(Probe.seen) > 50
    for target, double, loss, err in Probe.seen:
        torch.testing.assert_close(target, double)
        torch.testing.assert_close(loss, td_error_loss(err, td_loss).mean())


def test_td_error_losses_hand_computed():
    err = torch.tensor([-3.0, -0.5, 0.0, 0.25, 2.0])
    torch.testing.assert_close(td_error_loss(err, "min-sq-abs"), torch.tensor([3.0, 0.25, 0.0, 0.0625, 2.0]))
    torch.testing.assert_close(td_error_loss(err, "huber"), torch.tensor([2.5, 0.125, 0.0, 0.03125, 1.5]))
    with pytest.raises(AcoeError, match="unknown td_loss"):
        td_error_loss(err, "l2")


# -- RADIAL-PPO's log-likelihood bounds -----------------------------------------------------------
def test_gaussian_logp_bounds_contain_every_mean_in_the_box():
    torch.manual_seed(0)
    n, d = 32, 3
    lo = torch.randn(n, d, dtype=torch.float64)
    hi = lo + torch.rand(n, d, dtype=torch.float64)
    a = torch.randn(n, d, dtype=torch.float64)
    log_std = torch.tensor([-0.3, 0.0, 0.4], dtype=torch.float64)
    low, up = gaussian_logp_bounds(a, lo, hi, log_std)
    mus = lo + (hi - lo) * torch.rand(1000, n, d, dtype=torch.float64)
    dist = torch.distributions.Normal(mus, log_std.exp())
    lp = dist.log_prob(a).sum(-1)
    assert bool(((lp >= low - 1e-9) & (lp <= up + 1e-9)).all())
    # attained: at the box corner farthest from a, and at a's projection onto the box
    far = torch.where((hi - a).abs() > (lo - a).abs(), hi, lo)
    near = torch.minimum(torch.maximum(a, lo), hi)
    torch.testing.assert_close(torch.distributions.Normal(far, log_std.exp()).log_prob(a).sum(-1), low)
    torch.testing.assert_close(torch.distributions.Normal(near, log_std.exp()).log_prob(a).sum(-1), up)


def test_categorical_logp_bounds_contain_every_logit_vector_in_the_box():
    torch.manual_seed(0)
    n, k = 32, 4
    lo = torch.randn(n, k, dtype=torch.float64)
    hi = lo + 2 * torch.rand(n, k, dtype=torch.float64)
    a = torch.randint(0, k, (n,))
    low, up = categorical_logp_bounds(a, lo, hi)
    z = lo + (hi - lo) * torch.rand(2000, n, k, dtype=torch.float64)
    lp = torch.log_softmax(z, -1).gather(2, a.view(1, n, 1).expand(2000, n, 1)).squeeze(-1)
    assert bool(((lp >= low - 1e-12) & (lp <= up + 1e-12)).all())
    # attained at the corners: own logit low and the others high (lower), and the reverse (upper)
    own = torch.nn.functional.one_hot(a, k).bool()
    at = lambda z: torch.log_softmax(z, -1).gather(1, a.view(-1, 1)).squeeze(1)  # noqa: E731
    torch.testing.assert_close(at(torch.where(own, lo, hi)), low)
    torch.testing.assert_close(at(torch.where(own, hi, lo)), up)
    low0, up0 = categorical_logp_bounds(a, lo, lo)
    torch.testing.assert_close(low0, torch.log_softmax(lo, -1).gather(1, a.view(-1, 1)).squeeze(1))
    torch.testing.assert_close(up0, low0)


def test_radial_surrogate_is_the_least_of_six_clip_terms_with_its_bound_terms_own_advantages():
    # ratios 1 (nominal), 2 (upper bound), 0.5 (lower bound); clip 0.2
    d = dict(dtype=torch.float64)
    lp, old = torch.zeros(2, **d), torch.zeros(2, **d)
    up, low = torch.full((2,), math.log(2.0), **d), torch.full((2,), math.log(0.5), **d)
    adv = torch.tensor([1.0, -1.0], **d)
    # A = 1: {1, 1, 2, 1.2, 0.5, 0.8} → 0.5; A = −1: {−1, −1, −2, −1.2, −0.5, −0.8} → −2
    torch.testing.assert_close(worst_clipped_surrogate(lp, up, low, old, adv, adv, 0.2), torch.tensor([0.5, -2.0], **d))
    # the released code's raw advantages in the bound terms only, here 0.1 and 3:
    # {1, 1, 0.2, 0.12, 0.05, 0.08} → 0.05; {−1, −1, 6, 3.6, 1.5, 2.4} → −1
    raw = torch.tensor([0.1, 3.0], **d)
    torch.testing.assert_close(
        worst_clipped_surrogate(lp, up, low, old, adv, raw, 0.2), torch.tensor([0.05, -1.0], **d)
    )


def test_radial_ppo_bound_advantages_setting_reaches_the_update(tmp_path):
    # ε is 0 in the first update and 0.05 in the second (constant lr: the preset's linear one is 0 there)
    kw = dict(radial_start=0, radial_length=0.01, radial_eps=0.05, lr_schedule="constant", **PPO_FAST)
    paper = _train(tmp_path, "paper", "CartPole-v1", "radial-ppo", 512, **kw)
    again = _train(tmp_path, "again", "CartPole-v1", "radial-ppo", 512, radial_bound_advantages="normalized", **kw)
    code = _train(tmp_path, "code", "CartPole-v1", "radial-ppo", 512, radial_bound_advantages="raw", **kw)
    assert torch.equal(_params(paper), _params(again))
    assert not torch.equal(_params(paper), _params(code))


# -- parity with the natural variants ---------------------------------------------------------------
@pytest.mark.parametrize(
    "env,over",
    [
        ("CartPole-v1", {"radial_weight": 0.0}),
        ("Pendulum-v1", {"radial_eps": 0.0}),
    ],
)
def test_radial_ppo_at_weight_or_eps_zero_is_ppo_bit_for_bit(tmp_path, env, over):
    plain = _train(tmp_path, "ppo", env, "ppo", 512, **PPO_FAST)
    radial = _train(tmp_path, "radial", env, "radial-ppo", 512, radial_start=0, radial_length=0.5, **PPO_FAST, **over)
    assert torch.equal(_params(plain), _params(radial))


NATURAL = {"dueling": "true", "double_q": "true", "td_loss": "min-sq-abs"}


@pytest.mark.parametrize(
    "algo,over",
    [
        ("radial-dqn", {"kappa": 1.0}),
        ("car-dqn", {"td_weight": 1.0}),
        ("wocar-dqn", {"kappa_end": 1.0, "worst_ratio": 0.0, "dueling": "false"}),
    ],
)
def test_dqn_baselines_at_weight_zero_are_their_natural_variant_bit_for_bit(tmp_path, algo, over):
    natural = _train(
        tmp_path,
        "dqn",
        "CartPole-v1",
        "dqn",
        500,
        **DQN_FAST,
        **{**NATURAL, **({"dueling": "false"} if algo == "wocar-dqn" else {})},
    )
    robust = _train(tmp_path, algo, "CartPole-v1", algo, 500, **DQN_FAST, **over)
    assert torch.equal(_params(natural), _params(robust))


def test_natural_variant_with_everything_off_is_our_dqn(tmp_path):
    plain = _train(tmp_path, "dqn", "CartPole-v1", "dqn", 500, **DQN_FAST)
    natural = _train(
        tmp_path,
        "radial",
        "CartPole-v1",
        "radial-dqn",
        500,
        **DQN_FAST,
        kappa=1.0,
        dueling="false",
        double_q="false",
        td_loss="huber",
    )
    assert torch.equal(_params(plain), _params(natural))


# -- CAR-DQN's loss -------------------------------------------------------------------------------
def test_soft_worst_lies_between_mean_and_max():
    losses = torch.tensor([0.0, 1.0, 3.0])
    p = torch.softmax(losses, 0)
    assert float(soft_worst(losses, 1.0)) == pytest.approx(float((p * losses).sum()))
    torch.manual_seed(0)
    for lam in (0.1, 1.0, 10.0):
        x = torch.rand(64) * 3
        v = float(soft_worst(x, lam))
        assert float(x.mean()) - 1e-6 <= v <= float(x.max()) + 1e-6
    assert float(soft_worst(torch.tensor([0.0, 5.0]), 0.01)) == pytest.approx(5.0)


def test_car_dqn_weighted_loss_is_at_least_the_mean_td_loss(tmp_path):
    model = _train(
        tmp_path, "car", "CartPole-v1", "car-dqn", 600, **DQN_FAST, car_eps=0.05, car_start=0, car_length=0.5
    )
    rows = (tmp_path / "car" / "stats.csv").read_text().splitlines()
    header = rows[0].split(",")
    table = [dict(zip(header, r.split(","))) for r in rows[1:]]
    assert table and all(float(r["inf_loss"]) >= float(r["mean_loss"]) - 1e-6 for r in table)
    # and the certified per-state loss is at least the nominal one, state by state
    from acoe.algorithms.cacoe.blocks import training_victim
    from acoe.algorithms.radial import q_bounds_over

    data = model.replay_buffer.sample(64)
    with torch.no_grad():
        q = model.q_net(data.observations)
        y = data.rewards.flatten()
        a = data.actions.long().view(-1, 1)
        victim = training_victim(model, decision=False)
        lower, upper = q_bounds_over(model, victim, data.observations, 0.05, "policy")
        worst = torch.maximum((upper.gather(1, a).squeeze(1) - y).abs(), (lower.gather(1, a).squeeze(1) - y).abs())
        nominal = (q.gather(1, a).squeeze(1) - y).abs()
    assert bool((worst >= nominal - 1e-6).all())


# -- end to end -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "algo,env,extra,columns",
    [
        ("radial-ppo", "CartPole-v1", {}, ("adv_surrogate", "logp_gap")),
        ("radial-ppo", "Pendulum-v1", {}, ("adv_surrogate", "logp_gap")),
        ("radial-dqn", "CartPole-v1", {}, ("overlap", "overlap_rate")),
        ("car-dqn", "CartPole-v1", {}, ("inf_loss", "mean_loss")),
        ("car-dqn", "CartPole-v1", {"solver": "pgd", "td_loss": "huber"}, ("inf_loss", "mean_loss")),
        ("wocar-ppo", "Pendulum-v1", WOCAR_FAST, ("q_loss", "worst_q_mean", "weight", "sa/kl")),
        ("wocar-ppo", "CartPole-v1", WOCAR_FAST, ("q_loss", "worst_q_mean", "weight", "sa/kl")),
        ("wocar-dqn", "CartPole-v1", {}, ("td", "radial", "worst_loss", "kappa")),
    ],
)
def test_baselines_train_end_to_end_through_the_cli(cli, tmp_path, algo, env, extra, columns):
    fast = PPO_FAST if algo.endswith("ppo") else DQN_FAST
    prefix = algo.split("-")[0]
    ramp_keys = {} if algo == "wocar-ppo" else {f"{prefix}_start": "0", f"{prefix}_length": "0.5"}
    over = [f"--set={k}={v}" for k, v in {**fast, **ramp_keys, **extra}.items()]
    code, _, err = cli("train", "--env", env, "--algo", algo, "--steps", "512", "--out", "r", "--no-progress", *over)
    assert code == 0, err
    rows = (tmp_path / "r" / "stats.csv").read_text().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(",")))
    assert float(last["sa/eps" if algo == "wocar-ppo" else "eps"]) > 0
    assert all(np.isfinite(float(last[c])) for c in columns), last
    agent = acoe.load(tmp_path / "r")
    assert [p.prefix for p in agent.model.parts] == ([prefix, "sa"] if algo == "wocar-ppo" else [prefix])
    code, out, err = cli("evaluate", "r", "--episodes", "2", "--attack", "pgd", "--eps", "0.05")
    assert code == 0, err
    code, out, err = cli("certify", "r", "--eps", "0.05", "--episodes", "1", "--bound", "ibp")
    assert code == 0, err


@pytest.mark.parametrize(
    "algo,env,prefix,extra",
    [
        ("sa-ppo", "Pendulum-v1", "sa", {}),
        ("sa-dqn", "CartPole-v1", "sa", {}),
        ("radial-ppo", "Pendulum-v1", "radial", {}),
        ("radial-dqn", "CartPole-v1", "radial", {}),
        ("car-dqn", "CartPole-v1", "car", {}),
        ("wocar-ppo", "Pendulum-v1", "wocar", WOCAR_FAST),
        ("wocar-dqn", "CartPole-v1", "wocar", {}),
        ("a3b-ppo", "Pendulum-v1", "wocar", OFFICIAL_FAST),
        ("rad-ppo", "Pendulum-v1", "wocar", RAD_FAST),
        ("rad-dqn", "CartPole-v1", "cacoe", {}),
        ("at-dqn", "CartPole-v1", "at", {}),
    ],
)
def test_baselines_resume_after_an_interrupt(tmp_path, interrupted_then_resumed, algo, env, prefix, extra):
    """Killed at a checkpoint, resumed: the same parts, and the same evaluation as a fresh load."""
    fast = {**(PPO_FAST if algo.endswith("ppo") else DQN_FAST), **extra}
    cfg = resolve_config(env, algo, overrides=fast, extra={"steps": 1024, "seed": 0, "checkpoint_every": 512})
    result = interrupted_then_resumed(cfg, tmp_path / "run")
    assert result.agent.model.num_timesteps >= 1024
    assert [p.prefix for p in result.agent.model.parts][0] == prefix
    loaded = acoe.load(tmp_path / "run")
    np.testing.assert_array_equal(
        loaded.evaluate(episodes=2, seed=0).returns, result.agent.evaluate(episodes=2, seed=0).returns
    )
    # every part network was saved with the run and comes back as the resumed run left it
    networks = [
        n for n in result.agent.model._part_modules if isinstance(getattr(result.agent.model, n), torch.nn.Module)
    ]
    assert bool(networks) == (algo in ("wocar-ppo", "wocar-dqn", "a3b-ppo", "rad-ppo", "rad-dqn"))
    for name in networks:
        torch.testing.assert_close(
            getattr(loaded.model, name).state_dict(), getattr(result.agent.model, name).state_dict(), rtol=0, atol=0
        )


@pytest.mark.parametrize(
    "algo,key,value,match",
    [
        ("radial-ppo", "radial_weight", "1.5", "radial_weight must be in"),
        ("radial-ppo", "radial_schedule", "cosine", "unknown radial_schedule"),
        ("radial-ppo", "radial_bound_advantages", "centered", "radial_bound_advantages must be normalized or raw"),
        ("radial-dqn", "kappa", "-0.1", "kappa must be in"),
        ("radial-dqn", "radial_start", "2", "fractions of the run"),
        ("car-dqn", "solver", "crown", "unknown solver"),
        ("car-dqn", "car_lambda", "0", "car_lambda must be positive"),
        ("dqn", "td_loss", "l2", "unknown td_loss"),
        ("a3b-dqn", "dueling", "true", "not dueling"),
        ("sa-dqn", "sa_schedule", "cosine", "unknown sa_schedule"),
        ("wocar-ppo", "q_schedule", "stage", "unknown q_schedule"),
        ("wocar-ppo", "q_tau", "0", "q_tau must be in"),
        ("wocar-ppo", "worst_eps", "-1", "must be non-negative"),
        ("wocar-dqn", "dueling", "true", "not dueling"),
        ("wocar-dqn", "kappa_end", "2", "kappa_end and worst_ratio"),
        ("wocar-dqn", "wocar_schedule", "cosine", "unknown wocar_schedule"),
    ],
)
def test_bad_baseline_settings_are_refused_before_training(cli, tmp_path, algo, key, value, match):
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", algo, "--steps", "64", "--set", f"{key}={value}", "--out", "r"
    )
    assert code == 2 and match in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


# -- CARRL ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dqn_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("carrl") / "dqn"
    cfg = resolve_config("CartPole-v1", "dqn", overrides=DQN_FAST, extra={"steps": 1500, "seed": 1})
    train(cfg, path, progress=False)
    return path


def _cartpole_states(n: int = 64) -> torch.Tensor:
    torch.manual_seed(0)
    return torch.randn(n, 4) * torch.tensor([0.5, 0.5, 0.1, 0.5])


def test_carrl_from_a_dqn_run_keeps_its_weights_and_at_eps_zero_its_actions(cli, dqn_run, tmp_path):
    code, out, err = cli("train", "--from", str(dqn_run), "--algo", "carrl", "--out", "w0", "--set", "carrl_eps=0")
    assert code == 0, err
    source, wrapped = acoe.load(dqn_run), acoe.load(tmp_path / "w0")
    assert torch.equal(_params(source.model), _params(wrapped.model))
    assert wrapped.run.meta["status"] == "finished" and wrapped.run.meta["steps_done"] == source.run.meta["steps_done"]
    assert wrapped.run.meta["wrapped_uid"] == source.run.meta["uid"]
    np.testing.assert_array_equal(
        source.evaluate(episodes=3, seed=0).returns, wrapped.evaluate(episodes=3, seed=0).returns
    )


def test_carrl_never_acts_on_an_action_whose_certified_lower_bound_is_beaten(cli, dqn_run, tmp_path):
    code, _, err = cli("train", "--from", str(dqn_run), "--algo", "carrl", "--out", "w", "--set", "carrl_eps=0.1")
    assert code == 0, err
    agent = acoe.load(tmp_path / "w")
    x = _cartpole_states()
    actions = torch.as_tensor(agent.act(x.numpy()))
    lower, _ = bounds.q_bounds(agent.model.policy.q_net, x - 0.1, x + 0.1, method="crown-ibp")
    chosen = lower.gather(1, actions.long().view(-1, 1)).squeeze(1)
    assert bool((chosen >= lower.max(1).values - 1e-6).all())
    plain = agent.model.policy.q_net(x).argmax(1)
    assert bool((actions != plain).any()), "at ε_rob 0.1 some decisions should differ from argmax Q"
    # attacks and certify see the same rule
    victim = agent.victim()
    assert torch.equal(victim.act(x).cpu(), actions.long())
    code, _, err = cli("certify", "w", "--eps", "0.01", "--episodes", "1")
    assert code == 0, err


def test_carrl_certificates_hold_on_sampled_perturbations(cli, dqn_run, tmp_path):
    from acoe.evaluation.certify import Certifier

    code, _, err = cli("train", "--from", str(dqn_run), "--algo", "carrl", "--out", "w", "--set", "carrl_eps=0.02")
    assert code == 0, err
    agent = acoe.load(tmp_path / "w")
    victim = agent.victim()
    cert = Certifier(victim, "crown-ibp")
    assert cert.rule == "carrl"
    x = _cartpole_states(128)
    eps = 0.005
    res = cert(x, victim.threat(eps))
    assert 0 < int(res.certified.sum()) and bool((res.actions == victim.act(x)).all())
    xs = x[res.certified]
    for _ in range(20):
        noise = (torch.rand_like(xs) * 2 - 1) * eps
        assert bool((victim.act(xs + noise) == res.actions[res.certified]).all())


def test_carrl_ppo_at_eps_zero_is_ppos_greedy_action(tmp_path):
    plain = _train(tmp_path, "ppo", "CartPole-v1", "ppo", 512, **PPO_FAST)
    carrl = _train(tmp_path, "carrl", "CartPole-v1", "carrl-ppo", 512, carrl_eps=0.0, **PPO_FAST)
    assert torch.equal(_params(plain), _params(carrl))  # training is plain PPO
    x = _cartpole_states().numpy()
    np.testing.assert_array_equal(plain.predict(x, deterministic=True)[0], carrl.predict(x, deterministic=True)[0])


def test_carrl_trains_like_dqn(tmp_path):
    plain = _train(tmp_path, "dqn", "CartPole-v1", "dqn", 500, **DQN_FAST)
    carrl = _train(tmp_path, "carrl", "CartPole-v1", "carrl", 500, **DQN_FAST)
    assert torch.equal(_params(plain), _params(carrl))


@pytest.mark.parametrize(
    "args,match",
    [
        (["--algo", "carrl", "--set", "learning_rate=0.1"], "only carrl's own keys"),
        (["--algo", "radial-dqn"], "trains its own networks"),
        (["--algo", "carrl-ppo"], "wraps runs of ppo"),
        (["--algo", "carrl", "--env", "CartPole-v1"], "--from wraps a trained run"),
    ],
)
def test_bad_from_is_refused_in_one_line(cli, dqn_run, tmp_path, args, match):
    code, _, err = cli("train", "--from", str(dqn_run), "--out", "w", *args)
    assert code == 2 and match in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "w").exists()


# -- behaviour at equal budget (one seed) -----------------------------------------------------------
def _visited(agent, n_episodes: int = 3) -> torch.Tensor:

    venv = agent.make_env(n_envs=1, seed=0)
    obs, xs, episodes = venv.reset(), [], 0
    victim = agent.victim()
    while episodes < n_episodes:
        xs.append(victim.to_input(obs))
        obs, _, done, _ = venv.step(agent.model.predict(obs, deterministic=True)[0])
        episodes += int(done[0])
    return torch.cat(xs)


@pytest.mark.slow
def test_radial_dqn_certifies_more_actions_than_dqn(tmp_path):
    """Same seed and budget (6,000 CartPole steps): RADIAL-DQN's certified-action rate at ε 0.05 on
    the states its own greedy policy visits is higher than DQN's."""
    over = {
        "learning_starts": "500",
        "train_freq": "4",
        "gradient_steps": "1",
        "target_update_interval": "250",
        "exploration_fraction": "0.3",
        "net_arch": "[64, 64]",
    }
    rate = {}
    for algo, extra in (
        ("dqn", {}),
        ("radial-dqn", {"radial_eps": "0.05", "kappa": "0.2", "radial_start": "0.1", "radial_length": "0.4"}),
    ):
        agent = train(
            resolve_config("CartPole-v1", algo, overrides={**over, **extra}, extra={"steps": 6000, "seed": 0}),
            tmp_path / algo,
            progress=False,
        ).agent
        x = _visited(agent)
        lo, hi = agent.victim().threat(0.05).box(x)
        with torch.no_grad():
            greedy = agent.model.policy.q_net(x).argmax(-1)
            rate[algo] = float(bounds.certified(agent.model.policy.q_net, lo, hi, greedy).float().mean())
    print("certified-action rate at ε 0.05 (IBP):", rate)
    assert rate["radial-dqn"] > rate["dqn"] + 0.2, rate


@pytest.mark.slow
def test_radial_ppo_narrows_its_certified_action_box(tmp_path):
    """Same seed and budget on Pendulum: the IBP width of μ over the ε 0.05 ball, on the states each
    policy visits, is smaller for RADIAL-PPO than for PPO."""
    over = {"n_envs": "2", "n_steps": "256", "n_minibatches": "8", "n_epochs": "4"}
    width = {}
    for algo, extra in (
        ("ppo", {}),
        (
            "radial-ppo",
            {"radial_eps": "0.05", "radial_start": "0.1", "radial_length": "0.3", "radial_schedule": "linear"},
        ),
    ):
        agent = train(
            resolve_config("Pendulum-v1", algo, overrides={**over, **extra}, extra={"steps": 8192, "seed": 0}),
            tmp_path / algo,
            progress=False,
        ).agent
        x = _visited(agent, 1)
        lo, hi = agent.victim().threat(0.05).box(x)
        with torch.no_grad():
            l, u = bounds.policy_output_bounds(agent.model.policy, lo, hi)
        width[algo] = float((u - l).mean())
    print("IBP width of μ at ε 0.05:", width)
    assert width["radial-ppo"] < 0.7 * width["ppo"], width


# -- WocaR-PPO ------------------------------------------------------------------------------------
def test_undominated_actions_hand_computed():
    from acoe.algorithms.wocar import undominated

    lo = torch.tensor([[0.0, 1.0, -2.0], [0.0, 0.0, 0.0]])
    hi = torch.tensor([[2.0, 1.5, 0.9], [0.0, 0.0, 0.0]])
    # row 0: max lower bound 1.0; action 2's upper bound 0.9 cannot reach it
    assert undominated(lo, hi).tolist() == [[True, True, False], [True, True, True]]


@pytest.fixture(scope="module")
def pendulum_wocar(tmp_path_factory):
    cfg = resolve_config(
        "Pendulum-v1", "wocar-ppo", overrides={**PPO_FAST, **WOCAR_FAST}, extra={"steps": 1024, "seed": 0}
    )
    return train(cfg, tmp_path_factory.mktemp("wocar") / "r", progress=False).agent.model


def test_worst_action_search_stays_in_a_sound_ibp_box(pendulum_wocar):
    from acoe.algorithms.cacoe.blocks import training_victim
    from acoe.algorithms.wocar import WorstCaseCritic, worst_gaussian_action

    model = pendulum_wocar
    part = next(p for p in model.parts if isinstance(p, WorstCaseCritic))
    victim = training_victim(model)
    torch.manual_seed(0)
    x = torch.randn(64, 3) * torch.tensor([0.6, 0.6, 2.0])
    threat = victim.threat(0.075)
    lo, hi = victim.network_box(x, threat, torch.float32)
    l, u = bounds.policy_output_bounds(model.policy, lo, hi)
    # the box contains μ(ŝ) for sampled ŝ in the ball
    with torch.no_grad():
        for _ in range(50):
            xs = lo + (hi - lo) * torch.rand_like(x)
            mu = victim.dist(xs).mean
            assert bool(((mu >= l - 1e-6) & (mu <= u + 1e-6)).all())
    with torch.no_grad():
        mu0 = victim.dist(x).mean
    a = worst_gaussian_action(part.worst_q, x, mu0, l, u, 50)
    assert bool(((a >= l) & (a <= u)).all())
    with torch.no_grad():
        assert bool((part.worst_q(x, a) <= part.worst_q(x, mu0) + 1e-6).all())
    a_part = part.worst_actions(model, victim, x)  # searched on the online Q̲, as the released code
    torch.testing.assert_close(a_part, a)


def _worst_action_reference():
    """The search written plainly (step, then score the new iterate), from its benchmark."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "worst_action_search.py"
    spec = importlib.util.spec_from_file_location("worst_action_search", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.two_forward_search


def test_worst_action_search_is_the_plain_search_bit_for_bit_and_exact_on_a_linear_critic():
    from acoe.algorithms.cacoe.blocks import with_target
    from acoe.algorithms.worst_q import worst_gaussian_action

    torch.manual_seed(0)
    q, _ = with_target(5, 3, None, [16, 16])
    x, mu = torch.randn(256, 5), torch.randn(256, 3) * 0.5
    lo, hi = mu - 0.3 * torch.rand(256, 3), mu + 0.3 * torch.rand(256, 3)
    plain = _worst_action_reference()
    for steps in (1, 7, 50):
        reference = plain(q, x, mu, lo, hi, steps)
        assert torch.equal(worst_gaussian_action(q, x, mu, lo, hi, steps), reference)
        with torch.no_grad():  # as RAD's reward proxy calls it
            assert torch.equal(worst_gaussian_action(q, x, mu, lo, hi, steps), reference)
    # Q̲(x, a) = a₀ − 2·a₁: from μ = 0, four steps of (u − l)/4 = 0.5 reach a = (l₀, u₁) = (−1, 1)
    linear = lambda x, a: a[:, 0] - 2 * a[:, 1]  # noqa: E731
    lo, hi = torch.full((2, 2), -1.0), torch.full((2, 2), 1.0)
    out = worst_gaussian_action(linear, torch.zeros(2, 1), torch.zeros(2, 2), lo, hi, 4)
    assert torch.equal(out, torch.tensor([[-1.0, 1.0], [-1.0, 1.0]]))
    # zero steps: the start, μ clipped to the box
    assert torch.equal(
        worst_gaussian_action(linear, torch.zeros(1, 1), torch.tensor([[3.0, -0.5]]), lo[:1], hi[:1], 0),
        torch.tensor([[1.0, -0.5]]),
    )


@pytest.mark.parametrize("activation,n,hidden", [(torch.nn.Tanh, 2048, [64, 64]), (torch.nn.ReLU, 300, [32, 16, 8])])
def test_graph_free_worst_action_search_is_autograds_bit_for_bit(activation, n, hidden):
    from acoe.algorithms.cacoe.blocks import RewardModel, mlp
    from acoe.algorithms.worst_q import (
        _worst_gaussian_action_autograd,
        critic_value_and_action_grad,
        worst_gaussian_action,
    )

    torch.manual_seed(1)
    q = RewardModel(11, 3, None, hidden)
    q.net = mlp(14, 1, hidden, activation)
    x, mu = torch.randn(n, 11), torch.randn(n, 3) * 0.5
    lo, hi = mu - 0.3 * torch.rand(n, 3), mu + 0.3 * torch.rand(n, 3)
    vg = critic_value_and_action_grad(q, x)
    a = (lo + hi) / 2
    value, grad = vg(a, True)
    a_ = a.clone().requires_grad_(True)
    ref = q(x, a_)
    (ref_grad,) = torch.autograd.grad(ref.sum(), a_)
    assert torch.equal(value, ref.detach()) and torch.equal(grad, ref_grad)
    assert torch.equal(
        worst_gaussian_action(q, x, mu, lo, hi, 20), _worst_gaussian_action_autograd(q, x, mu, lo, hi, 20)
    )
    assert critic_value_and_action_grad(RewardModel(11, 4, 4), x) is None  # discrete actions: autograd


@pytest.mark.parametrize(
    "algo,over", [("wocar-ppo", {"q_epochs": 2, "q_minibatches": 4, "worst_steps": 8}), ("rad-ppo", RAD_FAST)]
)
def test_graph_free_worst_action_search_trains_the_autograd_searchs_networks(tmp_path, monkeypatch, algo, over):
    import acoe.algorithms.worst_q as wq

    def nets(model):
        return torch.cat(
            [
                p.detach().flatten()
                for name in ("policy", "worst_q", "regret_net")
                if hasattr(model, name)
                for p in getattr(model, name).parameters()
            ]
        )

    fast = nets(_train(tmp_path, "fast", "Hopper-v5", algo, 512, **PPO_FAST, **over))
    monkeypatch.setattr(wq, "critic_value_and_action_grad", lambda q, x: None)  # autograd's search
    assert torch.equal(nets(_train(tmp_path, "ref", "Hopper-v5", algo, 512, **PPO_FAST, **over)), fast)


def test_radial_ppo_with_its_victim_built_per_epoch_trains_as_per_minibatch(tmp_path, monkeypatch):
    from acoe.algorithms.base import Part
    from acoe.algorithms.cacoe.blocks import training_victim

    over = {**PPO_FAST, "radial_start": 0, "radial_length": 0}
    fast = _params(_train(tmp_path, "fast", "Hopper-v5", "radial-ppo", 512, **over))
    monkeypatch.setattr(Part, "update_victim", lambda self, algo: training_victim(algo))
    assert torch.equal(_params(_train(tmp_path, "ref", "Hopper-v5", "radial-ppo", 512, **over)), fast)


def test_wocar_ppo_without_its_terms_is_ppo_bit_for_bit(tmp_path):
    plain = _train(tmp_path, "ppo", "Pendulum-v1", "ppo", 512, **PPO_FAST)
    wocar = _train(
        tmp_path, "wocar", "Pendulum-v1", "wocar-ppo", 512, q_weight=0.0, kappa=0.0, **PPO_FAST, **WOCAR_FAST
    )
    assert torch.equal(_params(plain), _params(wocar))


def test_worst_case_critic_reads_highways_vehicle_arrays_and_refuses_pixels(cli, tmp_path):
    """highway's Kinematics observation is a [vehicles, features] array, not an image: Q̲ reads it flat."""
    code, _, err = cli(
        "train",
        "--env",
        "highway-fast-v0",
        "--algo",
        "wocar-ppo",
        "--steps",
        "32",
        "--out",
        "h",
        "--no-progress",
        "--set",
        "n_steps=16",
        "--set",
        "n_minibatches=2",
        "--set",
        "n_epochs=1",
        *(f"--set={k}={v}" for k, v in WOCAR_FAST.items()),
    )
    assert code == 0, err
    model = acoe.load(tmp_path / "h").model
    critic = next(p for p in model.parts if p.prefix == "wocar")
    assert model.observation_space.shape == (5, 5) and critic.obs_dim == 25
    rows = (tmp_path / "h" / "stats.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(",")))
    assert np.isfinite(float(last["q_loss"])) and np.isfinite(float(last["worst_q_mean"])), last
    from acoe.algorithms.cacoe.blocks import training_victim

    a_minus = critic.worst_actions(model, training_victim(model), torch.zeros(3, 5, 5))
    assert a_minus.shape == (3,) and bool(((0 <= a_minus) & (a_minus < 5)).all())
    code, _, err = cli("train", "--env", "ALE/Pong-v5", "--algo", "wocar-ppo", "--steps", "64", "--out", "p")
    assert code == 2 and "not pixels" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.slow
def test_worst_case_critic_is_below_the_policy_critic_on_the_same_states(tmp_path, pendulum_wocar):
    """The worst action's value Q̲(s', a⁻) is never above Q̲(s', μ(s')) on the network the search
    minimizes (the online Q̲, as the released code; its target then reads Q̲_target(s', a⁻)), since the
    box holds μ(s') and the search keeps its lowest iterate; and trained on the same
    rollouts (the policy as plain PPO: q_weight 0, κ 0) from the same initial critic, Q̲ with an
    attacker set of radius 0.2 lies below the critic of the unattacked mean action (radius 0)."""
    from acoe.algorithms.cacoe.blocks import training_victim
    from acoe.algorithms.wocar import WorstCaseCritic

    model = pendulum_wocar
    part = next(p for p in model.parts if isinstance(p, WorstCaseCritic))
    victim = training_victim(model)
    torch.manual_seed(1)
    x_next = torch.randn(256, 3) * torch.tensor([0.6, 0.6, 2.0])
    with torch.no_grad():
        nominal = part.worst_q(x_next, victim.dist(x_next).mean)
        worst = part.worst_q(x_next, part.worst_actions(model, victim, x_next))
    assert bool((worst <= nominal + 1e-6).all()) and bool((worst < nominal - 1e-4).any())

    over = {
        **PPO_FAST,
        "q_weight": 0.0,
        "kappa": 0.0,
        "q_epochs": "8",
        "q_minibatches": "8",
        "q_tau": "0.1",
        "q_lr": "1e-3",
    }
    q = {}
    for name, eps in (("plain", 0.0), ("worst", 0.2)):
        trained = _train(tmp_path, name, "Pendulum-v1", "wocar-ppo", 2048, worst_eps=eps, **over)
        q[name] = next(p for p in trained.parts if isinstance(p, WorstCaseCritic)).q_taken
    print("mean Q̲, mean Q on the last rollout:", float(q["worst"].mean()), float(q["plain"].mean()))
    assert float(q["worst"].mean()) < float(q["plain"].mean())


# -- WocaR-DQN ------------------------------------------------------------------------------------
def test_bounded_td_loss_on_a_hand_computed_case():
    """Row 0 (bounds over a ball): the taken action's far bound from the target (|1 − 3| = 2) and
    the other's far bound from its own Q (|7 − 5| = 2), each min(d², d) = 2. Row 1 (bounds = Q, ε 0):
    min(δ², |δ|) of the taken action, 0.2² = 0.04, and 0 for the other."""
    from acoe.algorithms.radial import bounded_td_loss

    q = torch.tensor([[2.0, 5.0], [0.0, 1.0]], requires_grad=True)
    lower = torch.stack([torch.tensor([1.0, 4.5]), q[1].detach()])
    upper = torch.stack([torch.tensor([2.5, 7.0]), q[1].detach()])
    target = torch.tensor([[3.0], [0.8]], requires_grad=True)
    loss = bounded_td_loss(q, lower, upper, torch.tensor([0, 1]), target)
    assert torch.allclose(loss, torch.tensor([4.0, 0.04]))
    loss.sum().backward()
    # the other action's Q is its own target, with gradient (d = 7 − Q: slope −1); the taken one's
    # Q enters only through the bounds, and the TD target takes no gradient
    assert torch.allclose(q.grad, torch.tensor([[0.0, -1.0], [0.0, 0.0]])) and target.grad is None


def test_wocar_dqn_worst_target_is_never_above_the_greedy_one(tmp_path):
    """min of Q̲(s') over the attacker-reachable actions (IBP at ε_w) ≤ Q̲(s', argmax Q(s')): the
    greedy action is always reachable, and a larger radius can only lower the minimum."""
    from acoe.algorithms.cacoe.blocks import training_victim
    from acoe.algorithms.radial import q_bounds_over
    from acoe.algorithms.wocar import undominated
    from acoe.algorithms.wocar_dqn import WorstAttackQ

    model = _train(tmp_path, "w", "CartPole-v1", "wocar-dqn", 600, **DQN_FAST, wocar_length=0.5)
    part = next(p for p in model.parts if isinstance(p, WorstAttackQ))
    victim = training_victim(model, decision=False)
    x = _cartpole_states(256)
    with torch.no_grad():
        w, greedy = part.worst_q(x), model.q_net(x).argmax(1, keepdim=True)
        at_greedy = w.gather(1, greedy).squeeze(1)
        mins = []
        for eps in (0.0, 0.05, 0.2):
            lo, hi = q_bounds_over(model, victim, x, eps, "policy")
            reach = undominated(lo, hi)
            assert bool(reach.gather(1, greedy).all())
            mins.append(w.masked_fill(~reach, float("inf")).min(-1).values)
    assert bool((mins[0] <= at_greedy + 1e-6).all())
    assert bool((mins[1] <= mins[0] + 1e-6).all()) and bool((mins[2] <= mins[1] + 1e-6).all())
    assert bool((mins[2] < at_greedy - 1e-6).any())


# -- the official A3B recipe (a3b-ppo profile=official) ----------------------------------------------


def test_official_profile_fills_what_the_user_did_not_set():
    from acoe.algorithms.cacoe.delta_ppo import CACoE, cacoe_parts
    from acoe.algorithms.sa_ppo import Smoothness
    from acoe.algorithms.worst_q import WorstAttackCritic

    hp = resolve_config("Hopper-v5", "a3b-ppo", overrides={"profile": "official", "q_lr": "1e-4"}).hp
    assert (hp.reward_estimator, hp.delta_estimator, hp.denominator) == ("worst_q", "td", "worst_action")
    assert (hp.worst_eps, hp.delta_lr, hp.q_lr, hp.delta_tau) == (0.01, 4e-5, 1e-4, 0.001)
    assert (hp.neighbourhood, hp.normalize_terms, hp.lambda_warmup, hp.smoothness_coef) == ("reference", True, 1.0, 0.1)
    assert cacoe_parts(hp) == (WorstAttackCritic, CACoE, Smoothness)
    reference = resolve_config("Hopper-v5", "a3b-ppo", overrides={"profile": "reference"}).hp
    assert (reference.reward_estimator, reference.delta_estimator, reference.denominator) == (
        "model",
        "to_go",
        "surrogate",
    )
    assert cacoe_parts(reference) == (CACoE, Smoothness)
    # A2B has no A3B denominator: the critic stays only for the reward proxy
    a2b = resolve_config("Hopper-v5", "a2b-ppo", overrides={"profile": "official", "reward_estimator": "model"}).hp
    assert cacoe_parts(a2b) == (CACoE, Smoothness)


class _LinearGaussian:
    """A victim stub: π(·|x) = N(2·x, 1) on 1-d inputs."""

    def dist(self, x):
        from acoe.policy.distributions import ActionDist

        return ActionDist(mean=2 * x[:, :1], log_std=torch.zeros_like(x[:, :1]))


def test_worst_action_denominator_hand_computed():
    """z_k = KL(π(s_o) ‖ π(s_k)) / max_j KL(N(a⁻_j, 1) ‖ π(s_j)), KL of unit Gaussians = Δμ²/2."""
    from acoe.algorithms.cacoe.beliefs import a3b_worst_action

    x = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    pts = torch.tensor([[[0.05], [0.15]], [[1.0], [1.0]]], dtype=torch.float64)  # μ = 0.1, 0.3 | 2, 2
    worst = torch.tensor([[0.5], [1.3], [2.0], [2.0]], dtype=torch.float64)  # row 2: nothing forced
    b = a3b_worst_action(_LinearGaussian(), x, pts, worst, temperature=0.01)
    den = max(0.4**2, 1.0**2) / 2  # 0.5
    z = torch.tensor([0.1**2 / 2, 0.3**2 / 2], dtype=torch.float64) / den  # 0.01, 0.09
    torch.testing.assert_close(b.scores[0], z)
    torch.testing.assert_close(b.weights[0], torch.softmax(z / 0.01, -1))
    assert b.clamped.tolist() == [[False, False], [True, True]]
    torch.testing.assert_close(b.weights[1], torch.full((2,), 0.5, dtype=torch.float64))


def test_official_reward_proxy_hand_computed():
    """δ_R = r − Σ_k b_k (Q̲(s_k, a) − Q̲(s', μ(s'))) with Q̲(x, a) = x + a and μ(s') = 2·s'."""
    from acoe.algorithms.cacoe.delta_ppo import CACoE
    from acoe.algorithms.worst_q import WorstAttackCritic

    class Sum(torch.nn.Module):
        def forward(self, x, a):
            return (x + a).sum(-1)

    critic = WorstAttackCritic.__new__(WorstAttackCritic)
    critic.worst_q = Sum()
    algo = type("Algo", (), {"parts": [critic]})()
    part = CACoE.__new__(CACoE)
    dr = part.worst_q_delta_r(
        algo,
        _LinearGaussian(),
        torch.tensor([[1.0]]),
        torch.tensor([[0.5]]),
        torch.tensor([[[1.2], [0.8]]]),
        torch.tensor([[0.25, 0.75]], dtype=torch.float64),
        torch.tensor([2.0]),
        torch.tensor([[3.0]]),
    )
    # Q̲(s', μ(s')) = 3 + 6 = 9; Q̲(s_k, a) = 1.7, 1.3; δ_R = 2 − (0.25·(−7.3) + 0.75·(−7.7)) = 9.6
    torch.testing.assert_close(dr, torch.tensor([9.6], dtype=torch.float64))


def test_official_delta_td_step_hand_computed():
    """One TD step of δ(s, a) is toward δ_R + γ·(1 − terminal)·δ⁻(s', μ(s')): with δ(x, a) = x + 2a + 0.5,
    μ(s') = 2s', γ 0.9, the loss of the step is ((2.5 − 10.45)² + (2.5 + 1)²) / 2."""
    from types import SimpleNamespace

    from acoe.algorithms.cacoe.blocks import with_target
    from acoe.algorithms.cacoe.delta_ppo import CACoE

    part = CACoE.__new__(CACoE)
    part.hp = SimpleNamespace(delta_epochs=1, delta_minibatches=1, delta_tau=0.5)
    part.pixels = False
    part.delta_net, part.delta_target = with_target(1, 1, None, [])
    for net in (part.delta_net, part.delta_target):
        with torch.no_grad():
            net.net[0].weight.copy_(torch.tensor([[1.0, 2.0]]))
            net.net[0].bias.fill_(0.5)
    part.delta_optimizer = torch.optim.SGD(part.delta_net.parameters(), lr=0.0)
    part.gen = torch.Generator().manual_seed(0)
    loss = part.fit_delta_td(
        SimpleNamespace(device="cpu", gamma=0.9),
        _LinearGaussian(),
        torch.tensor([[1.0], [0.0]]),
        torch.tensor([[0.5], [1.0]]),
        torch.tensor([1.0, -1.0]),
        torch.tensor([[2.0], [3.0]]),
        torch.tensor([1.0, 0.0]),
    )
    assert loss == pytest.approx(((2.5 - 10.45) ** 2 + 3.5**2) / 2)


def test_official_recipe_without_its_terms_is_ppo_bit_for_bit(tmp_path):
    """λ 0, no smoothing, unnormalized: Q̲, δ(s, a) and the worst-action beliefs train beside PPO
    on their own RNG and leave its policy exactly as plain PPO's."""
    plain = _train(tmp_path, "ppo", "Pendulum-v1", "ppo", 512, **PPO_FAST)
    official = _train(
        tmp_path,
        "a3b",
        "Pendulum-v1",
        "a3b-ppo",
        512,
        **PPO_FAST,
        **OFFICIAL_FAST,
        robust_lambda=0.0,
        smoothness_coef=0.0,
        normalize_terms="false",
    )
    assert [type(p).__name__ for p in official.parts] == ["WorstAttackCritic", "CACoE"]
    assert torch.equal(_params(plain), _params(official))


def test_official_a3b_trains_end_to_end(cli, tmp_path):
    over = [f"--set={k}={v}" for k, v in {**PPO_FAST, **OFFICIAL_FAST}.items()]
    code, _, err = cli(
        "train", "--env", "Pendulum-v1", "--algo", "a3b-ppo", "--steps", "512", "--out", "r", "--no-progress", *over
    )
    assert code == 0, err
    rows = (tmp_path / "r" / "stats.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(",")))
    for column in ("delta_loss", "delta_hat_std", "belief_ess", "belief_clamped", "wocar/q_loss", "smooth/kl"):
        assert np.isfinite(float(last[column])), (column, last)
    assert "reward_loss" not in last  # no r_φ: the reward proxy is Q̲
    agent = acoe.load(tmp_path / "r")
    assert [p.prefix for p in agent.model.parts] == ["wocar", "cacoe", "smooth"]
    assert hasattr(agent.model, "delta_target") and not hasattr(agent.model, "reward_model")
    code, _, err = cli("evaluate", "r", "--episodes", "2", "--attack", "pgd", "--eps", "0.05")
    assert code == 0, err


@pytest.mark.parametrize(
    "algo,env,match",
    [
        ("a3b-ppo", "CartPole-v1", "needs a Box action space"),
        ("a3b-lstm-ppo", "Pendulum-v1", "for the MLP policy"),
    ],
)
def test_official_recipe_refuses_what_it_does_not_cover(cli, tmp_path, algo, env, match):
    code, _, err = cli(
        "train", "--env", env, "--algo", algo, "--steps", "64", "--set", "profile=official", "--out", "r"
    )
    assert code == 2 and match in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


# -- RAD-PPO ----------------------------------------------------------------------------------------


def test_progress_weights_hand_computed():
    assert progress_weight("linear", 0.8, 0.5) == pytest.approx(0.4)
    assert progress_weight("linear", 0.8, 1.0) == pytest.approx(0.8)
    assert progress_weight("linear", 3.0, 0.5) == 1.0
    assert progress_weight("exp", 0.8, 0.5) == pytest.approx(0.064)
    assert progress_weight("constant", 0.3, 0.0) == 0.3
    with pytest.raises(ValueError, match="unknown weight schedule"):
        progress_weight("stage", 0.8, 0.5)


class _Sum(torch.nn.Module):
    """Q(x, a) = Σ x + Σ a (a stub critic)."""

    def forward(self, x, a):
        return x.sum(-1) + a.float().view(len(a), -1).sum(-1)


def test_worst_reward_reads_the_critic_at_the_regret_minimizing_actions():
    """Q̲(s, a⁻) − Q̲(s', a'⁻) with a⁻, a'⁻ from the critic's search on the regret network."""
    from acoe.algorithms.rad import RegretCritic
    from acoe.algorithms.worst_q import WorstAttackCritic

    seen = []

    class Critic(WorstAttackCritic):
        def __init__(self):
            self.worst_q = _Sum()

        def worst_actions(self, algo, victim, x, threat=None, q=None):
            seen.append(q)
            return -x[:, :1]  # a⁻ = −s₁

    algo = type("Algo", (), {"parts": [Critic()]})()
    part = RegretCritic.__new__(RegretCritic)
    part.regret_net = torch.nn.Identity()
    x = torch.tensor([[1.0, 2.0]])
    x_next = torch.tensor([[0.5, 4.0]])
    low = part.worst_reward(algo, None, x, x_next)
    # Q̲(s, a⁻) = 3 − 1 = 2, Q̲(s', a'⁻) = 4.5 − 0.5 = 4
    torch.testing.assert_close(low, torch.tensor([-2.0]))
    assert seen == [part.regret_net, part.regret_net]
    # rad_attack_reward=bellman: Q̲(s, a⁻) − γ(1 − d)·Q̲(s', a'⁻), per transition
    two = part.worst_reward(algo, None, x.repeat(2, 1), x_next.repeat(2, 1), torch.tensor([0.5, 0.0]))
    torch.testing.assert_close(two, torch.tensor([2.0 - 0.5 * 4.0, 2.0]))


def test_rad_advantage_subtracts_the_weighted_regret():
    """Â − w_t·δ⁻(s, a) (unnormalized), w_t on its schedule: a larger regret, a smaller advantage."""
    from types import SimpleNamespace

    from acoe.algorithms.rad import RegretCritic

    part = RegretCritic.__new__(RegretCritic)
    part.hp = SimpleNamespace(rad_schedule="linear", rad_weight=0.8, normalize_terms=False)
    part.regret = torch.tensor([[1.0], [3.0]], dtype=torch.float64)
    logged = {}
    algo = SimpleNamespace(_current_progress_remaining=0.5, logger=SimpleNamespace(record=logged.__setitem__))
    out = part.advantages(algo, torch.tensor([[2.0], [2.0]], dtype=torch.float64))
    torch.testing.assert_close(out, torch.tensor([[2.0 - 0.4], [2.0 - 1.2]], dtype=torch.float64))
    assert logged == {"rad/weight": pytest.approx(0.4)}


def test_rad_ppo_at_weight_zero_without_smoothing_is_ppo_bit_for_bit(tmp_path):
    plain = _train(tmp_path, "ppo", "Pendulum-v1", "ppo", 512, **PPO_FAST)
    rad = _train(tmp_path, "rad", "Pendulum-v1", "rad-ppo", 512, rad_weight=0.0, kappa=0.0, **PPO_FAST, **RAD_FAST)
    assert [p.prefix for p in rad.parts] == ["wocar", "rad"]
    assert torch.equal(_params(plain), _params(rad))


def test_rad_attack_reward_setting_reaches_the_regret_update(tmp_path):
    """bellman's R̲ discounts Q̲(s', a'⁻): the regret network learns another target (same seed)."""
    regret = lambda m: torch.cat([p.detach().flatten() for p in m.parts[1].regret_net.parameters()])  # noqa: E731
    code = _train(tmp_path, "code", "CartPole-v1", "rad-ppo", 256, **PPO_FAST, **RAD_FAST)
    again = _train(tmp_path, "again", "CartPole-v1", "rad-ppo", 256, **PPO_FAST, **RAD_FAST)
    bellman = _train(
        tmp_path, "bellman", "CartPole-v1", "rad-ppo", 256, rad_attack_reward="bellman", **PPO_FAST, **RAD_FAST
    )
    assert torch.equal(regret(code), regret(again))
    assert not torch.allclose(regret(code), regret(bellman))


@pytest.mark.parametrize("env", ["CartPole-v1", "Pendulum-v1"])
def test_rad_ppo_trains_end_to_end_through_the_cli(cli, tmp_path, env):
    over = [f"--set={k}={v}" for k, v in {**PPO_FAST, **RAD_FAST}.items()]
    code, _, err = cli(
        "train", "--env", env, "--algo", "rad-ppo", "--steps", "512", "--out", "r", "--no-progress", *over
    )
    assert code == 0, err
    rows = (tmp_path / "r" / "stats.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(",")))
    for column in ("regret_loss", "regret_reward", "regret_mean", "weight", "wocar/q_loss", "sa/kl"):
        assert np.isfinite(float(last[column])), (column, last)
    assert float(last["weight"]) > 0
    agent = acoe.load(tmp_path / "r")
    assert [p.prefix for p in agent.model.parts] == ["wocar", "rad", "sa"]
    code, _, err = cli("evaluate", "r", "--episodes", "2", "--attack", "pgd", "--eps", "0.05")
    assert code == 0, err
    code, _, err = cli("certify", "r", "--eps", "0.05", "--episodes", "1", "--bound", "ibp")
    assert code == 0, err


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("rad_schedule", "stage", "unknown rad_schedule"),
        ("rad_tau", "0", "rad_tau must be in"),
        ("rad_weight", "-1", "rad_weight must be non-negative"),
        ("rad_attack_reward", "model", "unknown rad_attack_reward"),
        ("worst_eps", "-1", "must be non-negative"),
    ],
)
def test_bad_rad_settings_are_refused_before_training(cli, tmp_path, key, value, match):
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "rad-ppo", "--steps", "64", "--set", f"{key}={value}", "--out", "r"
    )
    assert code == 2 and match in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


def test_rad_ppo_presets_cite_the_released_configs():
    hp = resolve_config("Hopper-v5", "rad-ppo").hp
    assert (hp.sa_eps, hp.worst_eps, hp.rad_weight, hp.kappa, hp.rad_lr, hp.q_lr) == (
        0.075,
        0.01,  # the code's, preset version 2 (tests/test_worst_case_critic.py)
        0.8,
        0.1,
        4e-4,
        4e-4,
    )
    for env in ("Ant-v5", "HalfCheetah-v5"):
        hp = resolve_config(env, "rad-ppo").hp
        assert (hp.sa_eps, hp.rad_weight, hp.learning_rate) == (0.1, 0.5, 1e-4)
        assert hp.log_std_init == pytest.approx(np.log(0.5), abs=1e-6)


# -- RAD-DQN (ours) ---------------------------------------------------------------------------------
def test_rad_dqn_is_delta_dqn_with_rads_regret_and_at_weight_zero_dqn(tmp_path):
    hp = resolve_config("CartPole-v1", "rad-dqn").hp
    assert (hp.belief, hp.delta_target, hp.robust_lambda) == ("uniform", "policy", 0.2)
    plain = _train(tmp_path, "dqn", "CartPole-v1", "dqn", 500, **DQN_FAST)
    rad = _train(tmp_path, "rad", "CartPole-v1", "rad-dqn", 500, robust_lambda=0.0, **DQN_FAST)
    q = lambda m: torch.cat([p.detach().flatten() for p in m.policy.q_net.parameters()])  # noqa: E731
    assert torch.equal(q(plain), q(rad))


def test_rad_dqn_trains_end_to_end_through_the_cli(cli, tmp_path):
    over = [f"--set={k}={v}" for k, v in DQN_FAST.items()]
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "rad-dqn", "--steps", "600", "--out", "r", "--no-progress", *over
    )
    assert code == 0, err
    rows = (tmp_path / "r" / "stats.csv").read_text().splitlines()
    last = dict(zip(rows[0].split(","), rows[-1].split(",")))
    for column in ("delta_loss", "delta_r_mean", "reward_loss", "decision_changed", "belief_ess"):
        assert np.isfinite(float(last[column])), (column, last)
    assert float(last["belief_ess"]) == pytest.approx(1.0)  # uniform weights: RAD's expectation over N(s)
    code, _, err = cli("evaluate", "r", "--episodes", "2", "--attack", "pgd", "--eps", "0.05")
    assert code == 0, err
