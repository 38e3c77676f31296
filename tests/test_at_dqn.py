"""BCL-AT's inner loss (`at-dqn`, `bcl-dqn --set bcl_inner=at`): the RI-FGSM step, the worst-case
loss, the replay slots it reads its stored perturbations from, and the CLI end to end."""

import numpy as np
import pytest
import torch

import acoe
from acoe.algorithms.at_dqn import ri_fgsm, worst_case_loss
from acoe.policy.threat import ThreatModel
from acoe.runs.config import resolve_config
from acoe.runs.training import train

FAST = {
    "learning_starts": "100",
    "train_freq": "4",
    "gradient_steps": "1",
    "target_update_interval": "100",
    "batch_size": "16",
    "net_arch": "[32, 32]",
    "buffer_size": "2000",
}


def _cfg(algo="at-dqn", steps=300, **over):
    return resolve_config(
        "CartPole-v1",
        algo,
        overrides={**FAST, **{k: str(v) for k, v in over.items()}},
        extra={"steps": steps, "seed": 0},
    )


def test_ri_fgsm_steps_down_the_target_value_of_the_softmax_policy():
    q_net = lambda x: torch.cat([x, -x], dim=1)  # noqa: E731  Q(x) = [x, −x]
    q_target = lambda x: torch.tensor([[1.0, 0.0]]).expand(len(x), 2)  # noqa: E731  only action 0 is worth anything
    x = torch.tensor([[0.3], [-0.95]])
    threat = ThreatModel(0.1, low=-1.0, high=1.0)
    x_adv = ri_fgsm(q_net, q_target, x, threat, 0.375, lambda v: v, torch.Generator().manual_seed(0))
    # Σ softmax·Q̄ = σ(2(x + δ)) grows with δ: δ = clip(δ₀ + 0.375, ±0.1) = 0.1, and x̃ = x − δ,
    # clipped to the input bounds for the second state
    assert torch.allclose(x_adv, torch.tensor([[0.2], [-1.0]]))
    small = ri_fgsm(q_net, q_target, x, threat, 0.01, lambda v: v, torch.Generator().manual_seed(0))
    d0 = (torch.rand(x.shape, generator=torch.Generator().manual_seed(0)) * 2 - 1) * 0.1
    assert torch.allclose(small, torch.clamp(x - torch.clamp(d0 + 0.01, -0.1, 0.1), -1.0, 1.0))


def test_worst_case_loss_hand_computed():
    q = torch.tensor([[1.0, 2.0, 0.0]], requires_grad=True)
    q_pert = torch.tensor([[0.5, 4.0, 0.25]])
    target = torch.tensor([[3.0]])
    loss = worst_case_loss(q, q_pert, torch.tensor([1]), target)
    # y=0: |0.5 − 1| = 0.5 → 0.25; y=1 (taken): |4 − 3| = 1 → 1; y=2: |0.25 − 0| → 0.0625
    assert loss.item() == pytest.approx(0.25 + 1.0 + 0.0625)
    loss.backward()
    assert q.grad[0, 1] == 0 and q.grad[0, 0] != 0  # the TD target carries no gradient; Q(s, y≠a) does


@pytest.fixture(scope="module")
def at_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("at") / "run"
    train(_cfg(radial_eps=0.1, radial_start=0.0, radial_length=0.5), path, progress=False)
    return path


def test_replay_slots_are_the_ones_sb3_drew_and_cost_it_no_draw(at_run):
    model = _with_buffer(at_run)
    rb = model.replay_buffer
    np.random.seed(3)
    plain = rb.sample(16)
    after_plain = np.random.get_state()[1].copy()
    np.random.seed(3)
    data, (pos, envs) = model._replay_sample(16, True)
    assert np.array_equal(np.random.get_state()[1], after_plain)  # the same draws as SB3's
    assert torch.equal(data.observations, plain.observations) and torch.equal(data.actions, plain.actions)
    assert torch.equal(data.observations, torch.as_tensor(rb.observations[pos, envs]))


def _with_buffer(run):
    model = acoe.load(run, device="cpu").model
    last = sorted(p.name for p in (run / "checkpoints").iterdir())[-1]
    model.load_replay_buffer(str(run / "checkpoints" / last / "replay_buffer.pkl"))
    return model


def test_stored_perturbations_stay_in_the_ball(at_run):
    # a loaded learner keeps no perturbations: its next training call computes them for every
    # stored transition with the Q it has then (as δ-DQN's δ_R)
    model = _with_buffer(at_run)
    part = next(p for p in model.parts if type(p).__name__ == "RIFGSMWorstCase")
    assert not part.extras.arrays["delta"].any()
    part.after_collect(model)
    delta = part.extras.arrays["delta"][: model.replay_buffer.pos]
    assert delta.shape[2:] == (4,) and np.abs(delta).max() <= 0.1 + 1e-6
    assert (np.abs(delta) > 0).any()


def test_at_dqn_at_kappa_one_trains_like_radial_dqn_bit_for_bit(tmp_path):
    train(_cfg("at-dqn", steps=250, kappa=1.0, radial_eps=0.1), tmp_path / "a", progress=False)
    train(_cfg("radial-dqn", steps=250, kappa=1.0, radial_eps=0.1), tmp_path / "r", progress=False)
    a, r = acoe.load(tmp_path / "a").model.policy.state_dict(), acoe.load(tmp_path / "r").model.policy.state_dict()
    assert a.keys() == r.keys() and all(torch.equal(a[k], r[k]) for k in a)


def test_at_dqn_and_bcl_at_through_the_cli(cli, tmp_path):
    over = [f"--set={k}={v}" for k, v in FAST.items()]
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "at-dqn", "--steps", "300", "--out", "a", "--no-progress", *over
    )
    assert code == 0, err
    assert {"eps", "worst_case"} <= set((tmp_path / "a" / "stats.csv").read_text().splitlines()[0].split(","))
    code, out, err = cli("evaluate", "a", "--attack", "pgd", "--episodes", "2", "--no-progress", "--db", "a.db")
    assert code == 0, err
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "bcl-dqn",
        "--steps",
        "200",
        "--out",
        "b",
        "--no-progress",
        *over,
        "--set",
        "bcl_inner=at",
        "--set",
        "bcl_phases=2",
        "--set",
        "bcl_runs=1",
        "--set",
        "bcl_attack=none",
        "--set",
        "bcl_skip=none",
    )
    assert code == 0, err
    runs = sorted((tmp_path / "b" / "phases").iterdir())
    assert [p.name for p in runs] == ["p1-r0", "p2-r0"]
    assert all(acoe.load(p).config.algo == "at-dqn" for p in runs)
    assert acoe.load(tmp_path / "b").config.hp.bcl_inner == "at"


@pytest.mark.parametrize(
    "key,value,match", [("bcl_inner", "fgsm", "unknown bcl_inner 'fgsm'"), ("at_step", "0", "at_step must be positive")]
)
def test_bad_at_settings_are_refused_before_training(cli, tmp_path, key, value, match):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "bcl-dqn",
        "--steps",
        "64",
        "--out",
        "x",
        "--no-progress",
        "--set",
        f"{key}={value}",
    )
    assert code != 0 and match in err and not (tmp_path / "x").exists(), err
