"""Vanilla PPO on stable-baselines3, configured the way the robust-RL literature does."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch.nn as nn

from ..core.errors import AcoeError
from .registry import method

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


def schedule(value: float, kind: str):
    """A constant, or SB3's progress-remaining schedule annealed linearly from `value` to 0."""
    if kind == "constant":
        return value
    if kind == "linear":
        return _Linear(value)
    raise AcoeError(f"unknown schedule '{kind}' (use constant or linear)")


class _Linear:
    """Picklable linear schedule: f(progress_remaining) = value · progress_remaining."""

    def __init__(self, value: float):
        self.value = value

    def __call__(self, progress_remaining: float) -> float:
        return self.value * progress_remaining


@method("ppo", base="ppo", label="PPO", summary="PPO-clip (stable-baselines3's update)")
@dataclass
class PPOParams:
    """PPO hyperparameters. Batch size is n_steps · n_envs / n_minibatches."""

    learning_rate: float = field(default=3e-4, metadata={"help": "Adam learning rate (start value if annealed)"})
    lr_schedule: str = field(default="linear", metadata={"help": "constant | linear (anneal to 0 over the run)"})
    n_steps: int = field(default=2048, metadata={"help": "rollout length per env"})
    n_minibatches: int = field(default=32, metadata={"help": "minibatches per epoch"})
    n_epochs: int = field(default=10, metadata={"help": "optimization epochs per rollout"})
    gamma: float = field(default=0.99, metadata={"help": "discount factor"})
    gae_lambda: float = field(default=0.95, metadata={"help": "GAE λ"})
    clip_range: float = field(default=0.2, metadata={"help": "PPO clip ε (ratio clipping, not the attack ε)"})
    clip_schedule: str = field(default="constant", metadata={"help": "constant | linear"})
    clip_range_vf: float = field(
        default=0.0, metadata={"help": "clip new values to old ± this (in return units; 0: off)"}
    )
    target_kl: float = field(
        default=0.0, metadata={"help": "stop an update's epochs once the approximate KL passes 1.5·target_kl (0: off)"}
    )
    ent_coef: float = field(default=0.0, metadata={"help": "entropy bonus weight"})
    vf_coef: float = field(default=0.5, metadata={"help": "value loss weight"})
    max_grad_norm: float = field(default=0.5, metadata={"help": "gradient clipping norm"})
    normalize_advantage: bool = field(default=True, metadata={"help": "normalize advantages per minibatch"})
    pi_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "policy MLP hidden sizes"})
    vf_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "value MLP hidden sizes"})
    activation: str = field(default="tanh", metadata={"help": "tanh | relu | elu"})
    ortho_init: bool = field(default=True, metadata={"help": "orthogonal initialization"})
    log_std_init: float = field(default=0.0, metadata={"help": "initial log σ of Gaussian actions"})
    policy: str = field(default="mlp", metadata={"help": "mlp | cnn (Nature CNN features, for pixels)"})

    def validate(self, n_envs: int) -> None:
        rollout = self.n_steps * n_envs
        if self.n_minibatches < 1 or rollout % self.n_minibatches:
            raise AcoeError(f"n_steps·n_envs = {rollout} is not divisible by n_minibatches = {self.n_minibatches}")
        if self.activation not in ACTIVATIONS:
            raise AcoeError(f"unknown activation '{self.activation}' (use {', '.join(ACTIVATIONS)})")
        if self.policy not in ("mlp", "cnn"):
            raise AcoeError(f"unknown policy '{self.policy}' (use mlp or cnn)")
        schedule(self.learning_rate, self.lr_schedule)
        schedule(self.clip_range, self.clip_schedule)
        for key in ("clip_range_vf", "target_kl"):
            if not getattr(self, key) >= 0:
                raise AcoeError(f"{key} must be non-negative (0: off), got {getattr(self, key)}")


def build_ppo_kwargs(cfg, tensorboard_log: str | None, device: str) -> dict:
    """SB3 PPO constructor arguments (policy name first) for the resolved TrainConfig `cfg`."""
    hp: PPOParams = cfg.hp
    policy_kwargs = dict(
        net_arch=dict(pi=list(hp.pi_layers), vf=list(hp.vf_layers)),
        activation_fn=ACTIVATIONS[hp.activation],
        ortho_init=hp.ortho_init,
        log_std_init=hp.log_std_init,
    )
    if hp.policy == "cnn":
        policy_kwargs.pop("log_std_init")
    return dict(
        policy="CnnPolicy" if hp.policy == "cnn" else "MlpPolicy",
        learning_rate=schedule(hp.learning_rate, hp.lr_schedule),
        n_steps=hp.n_steps,
        batch_size=hp.n_steps * cfg.n_envs // hp.n_minibatches,
        n_epochs=hp.n_epochs,
        gamma=hp.gamma,
        gae_lambda=hp.gae_lambda,
        clip_range=schedule(hp.clip_range, hp.clip_schedule),
        clip_range_vf=hp.clip_range_vf or None,
        target_kl=hp.target_kl or None,
        ent_coef=hp.ent_coef,
        vf_coef=hp.vf_coef,
        max_grad_norm=hp.max_grad_norm,
        normalize_advantage=hp.normalize_advantage,
        policy_kwargs=policy_kwargs,
        tensorboard_log=tensorboard_log,
        seed=cfg.seed,
        device=device,
        verbose=0,
    )
