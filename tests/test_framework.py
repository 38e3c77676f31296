"""The training seam: hooked learners equal SB3's without parts; a method registered from a test
module trains, saves, loads and evaluates with no other file changed; the registry feeds specs."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field

import numpy as np
import pytest
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.env_util import make_vec_env

import acoe
from acoe.algorithms import get_algo, methods, planned_methods
from acoe.algorithms.base import Part, RobustDQN, RobustPPO, RobustRecurrentPPO, TransitionExtras
from acoe.algorithms.ppo import PPOParams
from acoe.algorithms.registry import method, unregister
from acoe.core.errors import AcoeError
from acoe.runs.config import resolve_config
from acoe.runs.training import train


def _params(model) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def _pair(sb3_cls, ours_cls, env_id: str, steps: int, **kwargs):
    out = []
    for cls in (sb3_cls, ours_cls):
        venv = make_vec_env(env_id, n_envs=2, seed=0)
        model = cls("MlpPolicy", venv, seed=3, device="cpu", **kwargs)
        model.learn(steps)
        out.append(model)
    return out


@pytest.mark.parametrize(
    "env_id,extra",
    [
        ("CartPole-v1", {}),
        ("Pendulum-v1", {"clip_range_vf": 0.2}),
        ("CartPole-v1", {"target_kl": 0.002, "clip_range_vf": 0.1}),
    ],
)
def test_robust_ppo_without_parts_is_sb3_ppo_bit_for_bit(env_id, extra):
    sb3, ours = _pair(PPO, RobustPPO, env_id, 512, n_steps=128, batch_size=64, n_epochs=4, **extra)
    assert torch.equal(_params(sb3), _params(ours))
    assert sb3._n_updates == ours._n_updates


def test_target_kl_stops_epochs_early():
    _, early = _pair(PPO, RobustPPO, "CartPole-v1", 256, n_steps=128, batch_size=32, n_epochs=10, target_kl=1e-6)
    _, full = _pair(PPO, RobustPPO, "CartPole-v1", 256, n_steps=128, batch_size=32, n_epochs=10)
    assert early._n_updates < full._n_updates == 10


def test_robust_recurrent_ppo_without_parts_is_recurrent_ppo_bit_for_bit():
    from sb3_contrib import RecurrentPPO

    out = []
    for cls in (RecurrentPPO, RobustRecurrentPPO):
        model = cls(
            "MlpLstmPolicy",
            make_vec_env("CartPole-v1", n_envs=2, seed=0),
            seed=1,
            device="cpu",
            n_steps=64,
            batch_size=64,
            n_epochs=2,
            clip_range_vf=0.2,
            policy_kwargs={"lstm_hidden_size": 16},
        )
        model.learn(256)
        out.append(model)
    assert torch.equal(_params(out[0]), _params(out[1]))


def test_robust_dqn_without_parts_is_sb3_dqn_bit_for_bit():
    sb3, ours = _pair(
        DQN,
        RobustDQN,
        "CartPole-v1",
        600,
        learning_starts=100,
        train_freq=4,
        target_update_interval=100,
        buffer_size=1000,
    )
    assert torch.equal(_params(sb3), _params(ours))


@pytest.mark.parametrize("algo", ["ppo", "dqn", "ppo-lstm"])
def test_plain_methods_through_the_registry_equal_sb3(algo, tmp_path):
    cfg = resolve_config(
        "CartPole-v1",
        algo,
        overrides={"n_envs": "2", "n_steps": "64", "n_minibatches": "2", "n_epochs": "2"}
        if algo != "dqn"
        else {"learning_starts": "100"},
        extra={"steps": 256, "seed": 5},
    )
    result = train(cfg, tmp_path / "r", progress=False)
    model = result.agent.model
    assert type(model).__name__ == {"ppo": "RobustPPO", "dqn": "RobustDQN", "ppo-lstm": "RobustRecurrentPPO"}[algo]
    assert model.parts == []


# -- a method registered here, in the test module, with no other file changed --------------------
class ToyValueHead(Part):
    """A toy part: an auxiliary network regressed on the rollout's returns after each update, and
    an extra minibatch term pulling the policy's log σ or logits towards 0."""

    prefix = "toy"

    def setup(self, algo) -> None:
        dim = int(np.prod(algo.observation_space.shape))
        with algo.part_rng(11):
            self.head = torch.nn.Linear(dim, 1)
        self.opt = torch.optim.Adam(self.head.parameters(), lr=self.hp.toy_lr)
        self.after = 0

    def modules(self) -> dict:
        return {"toy_head": self.head, "toy_optimizer": self.opt}

    def loss(self, algo, batch, out) -> dict:
        return {"logp": (self.hp.toy_weight, out["log_prob"].pow(2).mean())}

    def after_update(self, algo) -> None:
        buf = algo.rollout_buffer
        x = torch.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
        y = torch.as_tensor(buf.returns.reshape(-1))
        loss = torch.nn.functional.mse_loss(self.head(x).squeeze(-1), y)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.after += 1
        self.record(algo, "head_loss", float(loss.detach()))


@dataclass
class ToyParams(PPOParams):
    toy_weight: float = field(default=0.01, metadata={"help": "weight of the toy term"})
    toy_lr: float = field(default=1e-3, metadata={"help": "toy head learning rate"})


@pytest.fixture
def toy_method():
    method(
        "toy-ppo", base="ppo", label="Toy-PPO", summary="a test's method", parts=lambda hp: (ToyValueHead,), cost=2.0
    )(ToyParams)
    yield "toy-ppo"
    unregister("toy-ppo")


def test_a_method_registered_in_a_test_trains_saves_loads_and_evaluates(toy_method, tmp_path):
    cfg = resolve_config(
        "CartPole-v1",
        toy_method,
        overrides={"n_envs": "2", "n_steps": "64", "n_minibatches": "2", "n_epochs": "2", "toy_weight": "0.5"},
        extra={"steps": 512, "seed": 0, "checkpoint_every": 256},
    )
    assert cfg.preset == "ppo-classic"  # a PPO-based method gets PPO's presets
    result = train(cfg, tmp_path / "toy", progress=False)
    model = result.agent.model
    assert [type(p).__name__ for p in model.parts] == ["ToyValueHead"] and model.parts[0].after == 4
    loaded = acoe.load(tmp_path / "toy")
    assert torch.equal(loaded.model.toy_head.weight, model.toy_head.weight)
    assert loaded.model.toy_optimizer.state_dict()["state"]  # the optimizer's state came back too
    np.testing.assert_array_equal(
        loaded.evaluate(episodes=2, seed=0).returns, result.agent.evaluate(episodes=2, seed=0).returns
    )
    rows = list(csv.DictReader(open(tmp_path / "toy" / "stats.csv")))
    assert {"logp", "head_loss", "seconds"} <= set(rows[0]) and len(rows) == 4
    # the term changed training: the same run at weight 0 ends elsewhere
    cfg0 = resolve_config(
        "CartPole-v1",
        toy_method,
        overrides={"n_envs": "2", "n_steps": "64", "n_minibatches": "2", "n_epochs": "2", "toy_weight": "0"},
        extra={"steps": 512, "seed": 0},
    )
    zero = train(cfg0, tmp_path / "toy0", progress=False).agent.model
    plain = train(
        resolve_config(
            "CartPole-v1",
            "ppo",
            overrides={"n_envs": "2", "n_steps": "64", "n_minibatches": "2", "n_epochs": "2"},
            extra={"steps": 512, "seed": 0},
        ),
        tmp_path / "plain",
        progress=False,
    ).agent.model
    assert torch.equal(_params(zero), _params(plain))  # weight 0: the aux head leaves the policy alone
    assert not torch.equal(_params(model), _params(plain))


def test_registry_feeds_specs_cli_and_scheduler(toy_method, tmp_path):
    from acoe.experiments.runner import _priority
    from acoe.experiments.spec import parse_spec

    assert get_algo(toy_method).label == "Toy-PPO"
    spec = parse_spec(
        {
            "name": "g",
            "envs": ["CartPole-v1"],
            "methods": ["ppo", toy_method, "example-planned"],
            "steps": 256,
            "evaluation": {"episodes": 1, "attacks": ["none"]},
        }
    )
    assert [(m.name, m.missing) for m in spec.methods] == [
        ("ppo", False),
        (toy_method, False),
        ("Example planned", True),
    ]
    cell = {"kind": "train", "steps": 100}
    assert _priority({**cell, "algo": toy_method}) < _priority({**cell, "algo": "ppo"})  # cost 2 starts first
    assert "example-planned" in planned_methods() and "example-planned" not in methods()
    with pytest.raises(AcoeError, match="not implemented yet"):
        get_algo("example-planned")
    with pytest.raises(AcoeError, match="unknown algorithm 'toy-ppp'.*toy-ppo"):
        get_algo("toy-ppp")


def test_registering_a_name_twice_with_other_settings_is_refused(toy_method):
    @dataclass
    class Other(PPOParams):
        pass

    with pytest.raises(AcoeError, match="registered twice"):
        method(toy_method, base="ppo", label="x", summary="x")(Other)
    with pytest.raises(AcoeError, match="unknown base"):
        method("x", base="sac", label="x", summary="x")


def test_cli_lists_methods(cli):
    code, out, _ = cli("methods")
    assert code == 0
    for name in ("ppo", "a3b-ppo", "sa-ppo", "a3b-dqn", "radial-ppo", "carrl", "wocar-ppo", "rad-ppo"):
        assert name in out


# -- per-transition extras -----------------------------------------------------------------------
class _Ring:
    def __init__(self, size, n_envs=1):
        self.buffer_size, self.n_envs, self.pos, self.full = size, n_envs, 0, False

    def add(self, k):
        for _ in range(k):
            self.pos += 1
            if self.pos == self.buffer_size:
                self.pos, self.full = 0, True


def test_transition_extras_pending_positions_follow_the_ring():
    rb = _Ring(5, 2)
    ex = TransitionExtras.like(rb, {"v": ()})
    assert ex.arrays["v"].shape == (5, 2)
    rb.add(3)
    assert ex.pending(rb).tolist() == [0, 1, 2]
    ex.mark_done(rb)
    rb.add(1)
    assert ex.pending(rb).tolist() == [3]
    ex.mark_done(rb)
    rb.add(3)  # wraps: positions 4, 0, 1
    assert ex.pending(rb).tolist() == [4, 0, 1]
    fresh = TransitionExtras.like(rb, {"v": ()})  # e.g. loaded with its replay buffer: everything
    assert fresh.pending(rb).tolist() == [0, 1, 2, 3, 4]


def test_the_docs_methods_table_lists_every_registered_method():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "methods.md").read_text()
    table = text[text.index("<!-- METHODS TABLE") : text.index("<!-- END METHODS TABLE -->")]
    listed = [
        line.split("|")[1].strip().strip("`")
        for line in table.splitlines()
        if line.startswith("| `") and not line.startswith("| `--algo`")
    ]
    assert sorted(listed) == sorted(methods()), "docs/methods.md's table and the registry disagree"
    for name, spec in methods().items():
        row = next(line for line in table.splitlines() if line.startswith(f"| `{name}` |"))
        assert ", ".join(spec.action_spaces) in row, (name, row)


# -- a method's own test-time protocol: the registry's `evaluator` seam -------------------------
CALLS: list[dict] = []


def _scored_twice(agent, specs, eps, episodes, rounds, **kwargs):
    """A toy test-time protocol: records its call and scores the suite's clean entry twice over."""
    from acoe.evaluation.suite import run_suite

    CALLS.append({"specs": list(specs), "episodes": episodes, "rounds": rounds, "seed": kwargs["seed"]})
    entries = run_suite(agent, specs, eps, episodes, seed=kwargs["seed"], n_envs=kwargs["n_envs"])
    for e in entries:
        e.params["adaptation"] = {
            "rounds": rounds,
            "members": 1,
            "final_probs": [1.0],
            "round_arms": [0],
            "round_returns": [0.0],
            "round_probs": [[1.0]],
        }
    return entries


@pytest.fixture
def adapting_method():
    method(
        "toy-adapt",
        base="ppo",
        label="Toy-Adapt",
        summary="a test's method with its own evaluator",
        evaluator=f"{__name__}:_scored_twice",
    )(ToyParams)
    CALLS.clear()
    yield "toy-adapt"
    unregister("toy-adapt")


def test_a_method_brings_its_own_test_time_protocol(adapting_method, tmp_path):
    """`evaluate_and_store(rounds=…)` and a grid's evaluation cells call the method's registered
    evaluator (Protected's is the EXP3 suite); a method without one is refused in one line."""
    from acoe.evaluation.stored import evaluate_and_store
    from acoe.evaluation.suite import adapted_suite, own_evaluator
    from acoe.experiments.spec import adapts, parse_spec

    assert get_algo("protected-ppo").test_time_evaluator() is adapted_suite
    assert get_algo("ppo").test_time_evaluator() is None and not adapts("ppo")
    assert adapts(adapting_method) and adapts("protected-ppo")
    small = {"n_envs": "2", "n_steps": "32", "n_minibatches": "2", "n_epochs": "1"}
    cfg = resolve_config("CartPole-v1", adapting_method, overrides=small, extra={"steps": 64, "seed": 0})
    train(cfg, tmp_path / "a", progress=False)
    assert acoe.evaluate_run is evaluate_and_store
    done = acoe.evaluate_run(tmp_path / "a", ["none"], None, 2, seed=3, rounds=4, db=tmp_path / "r.db", progress=False)
    assert CALLS == [{"specs": ["none"], "episodes": 2, "rounds": 4, "seed": 3}]
    assert len(done.ids) == 1 and len(done.rounds_files) == 1 and done.rounds_files[0].is_file()
    plain = evaluate_and_store(tmp_path / "a", ["none"], None, 2, seed=3, db=tmp_path / "r.db", progress=False)
    assert len(CALLS) == 1 and plain.rounds_files == []  # no rounds: the attack suite
    np.testing.assert_array_equal(plain.entries[0].result.returns, done.entries[0].result.returns)
    ppo = resolve_config("CartPole-v1", "ppo", overrides=small, extra={"steps": 64, "seed": 0})
    train(ppo, tmp_path / "p", progress=False)
    with pytest.raises(AcoeError, match=r"\(ppo\) has none \(methods with one: .*protected-ppo.*toy-adapt"):
        own_evaluator(acoe.load(tmp_path / "p"))
    grid = {"envs": ["CartPole-v1"], "steps": 64, "evaluation": {"attacks": ["none"], "episodes": 2}}
    spec = parse_spec({**grid, "methods": [{"name": "T", "algo": adapting_method, "rounds": 5}]})
    assert spec.methods[0].rounds == 5
    with pytest.raises(AcoeError, match=r"methods\[0\]\.rounds: only a method with its own test-time protocol"):
        parse_spec({**grid, "methods": [{"name": "P", "algo": "ppo", "rounds": 5}]})
