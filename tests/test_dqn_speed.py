"""The DQN-family speed-ups train bit for bit as the paths they replace (kept here as references)."""

from __future__ import annotations

import pytest
import torch

from acoe.algorithms import car_dqn, radial
from acoe.algorithms.cacoe.blocks import training_victim
from acoe.runs.config import resolve_config
from acoe.runs.training import train

#: gradient steps over three collections, ε at full strength from the start
FAST = {
    "learning_starts": "64",
    "train_freq": "64",
    "gradient_steps": "4",
    "target_update_interval": "10",
    "buffer_size": "1000",
    "batch_size": "32",
}
FULL = {
    "radial-dqn": {"radial_start": "0", "radial_length": "0", "radial_eps": "0.05"},
    "car-dqn": {"car_start": "0", "car_length": "0"},
}


def _params(model) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def _train(tmp_path, name, algo, **over):
    cfg = resolve_config(
        "CartPole-v1", algo, overrides={**FAST, **FULL.get(algo, {}), **over}, extra={"steps": 256, "seed": 5}
    )
    return train(cfg, tmp_path / name, progress=False).agent.model


def _victim_per_step(part, algo):
    """Reference: a fresh training victim on every gradient step."""
    return training_victim(algo, decision=False)


@pytest.mark.parametrize(
    "algo,over", [("radial-dqn", {}), ("car-dqn", {}), ("car-dqn", {"solver": "pgd", "td_loss": "huber"})]
)
def test_victim_built_once_per_collection_trains_bit_for_bit(tmp_path, monkeypatch, algo, over):
    new = _train(tmp_path, "new", algo, **over)
    with monkeypatch.context() as m:
        m.setattr(radial, "collection_victim", _victim_per_step)
        m.setattr(car_dqn, "collection_victim", _victim_per_step)
        old = _train(tmp_path, "old", algo, **over)
    assert torch.equal(_params(new), _params(old))


def test_car_streams_head_gives_the_folded_bounds_up_to_rounding(tmp_path):
    from acoe.algorithms.radial import q_bounds_over

    model = _train(tmp_path, "car", "car-dqn")
    victim = training_victim(model, decision=False)
    x = model.replay_buffer.sample(64).observations
    with torch.no_grad():
        folded = q_bounds_over(model, victim, x, 0.05, "policy")
        streams = q_bounds_over(model, victim, x, 0.05, "policy", head="streams")
        q = model.q_net(x)
    for a, b in zip(folded, streams):
        assert torch.allclose(a, b, rtol=0, atol=1e-5)
    lower, upper = streams
    assert bool((lower <= q + 1e-5).all() and (q <= upper + 1e-5).all() and (upper - lower > 0).all())


def test_car_ibp_head_is_checked():
    from acoe.core.errors import AcoeError

    with pytest.raises(AcoeError, match="unknown car_ibp_head"):
        resolve_config("CartPole-v1", "car-dqn", overrides={"car_ibp_head": "split"})
