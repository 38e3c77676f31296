"""Vanilla DQN on stable-baselines3: an MLP for vector inputs, the Nature CNN for Atari."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..core.errors import AcoeError
from .ppo import schedule
from .registry import method


@method("dqn", base="dqn", label="DQN", summary="DQN (stable-baselines3's update)")
@dataclass
class DQNParams:
    """DQN hyperparameters (SB3 names). ε-greedy exploration anneals over a fraction of the run."""

    learning_rate: float = field(default=1e-4, metadata={"help": "Adam learning rate"})
    lr_schedule: str = field(default="constant", metadata={"help": "constant | linear"})
    buffer_size: int = field(default=100_000, metadata={"help": "replay buffer capacity (transitions)"})
    learning_starts: int = field(default=1000, metadata={"help": "steps before the first update"})
    batch_size: int = field(default=32, metadata={"help": "minibatch size"})
    tau: float = field(default=1.0, metadata={"help": "target update coefficient (1 = hard copy)"})
    gamma: float = field(default=0.99, metadata={"help": "discount factor"})
    train_freq: int = field(default=4, metadata={"help": "env steps between updates"})
    gradient_steps: int = field(default=1, metadata={"help": "gradient steps per update"})
    target_update_interval: int = field(default=1000, metadata={"help": "env steps between target updates"})
    exploration_fraction: float = field(
        default=0.1, metadata={"help": "fraction of the run over which ε-greedy anneals"}
    )
    exploration_initial_eps: float = field(default=1.0, metadata={"help": "initial ε-greedy rate"})
    exploration_final_eps: float = field(default=0.05, metadata={"help": "final ε-greedy rate"})
    max_grad_norm: float = field(default=10.0, metadata={"help": "gradient clipping norm"})
    net_arch: list[int] = field(
        default_factory=lambda: [64, 64], metadata={"help": "Q-network hidden sizes (after the CNN for pixels)"}
    )
    policy: str = field(default="mlp", metadata={"help": "mlp | cnn (Nature CNN, for pixels)"})
    dueling: bool = field(default=False, metadata={"help": "dueling Q-network: V + A − mean(A), each stream net_arch"})
    double_q: bool = field(
        default=False, metadata={"help": "double-DQN target: a' by the online net, valued by the target net"}
    )
    td_loss: str = field(default="huber", metadata={"help": "huber (SB3) | min-sq-abs: min(δ², |δ|) (RADIAL, CAR-DQN)"})

    def validate(self, n_envs: int) -> None:
        from .base import TD_LOSSES

        if self.policy not in ("mlp", "cnn"):
            raise AcoeError(f"unknown policy '{self.policy}' (use mlp or cnn)")
        if self.td_loss not in TD_LOSSES:
            raise AcoeError(f"unknown td_loss '{self.td_loss}' (use {', '.join(TD_LOSSES)})")
        if not 0.0 <= self.exploration_final_eps <= self.exploration_initial_eps <= 1.0:
            raise AcoeError("need 0 ≤ exploration_final_eps ≤ exploration_initial_eps ≤ 1")
        schedule(self.learning_rate, self.lr_schedule)


@dataclass
class NaturalDQNParams(DQNParams):
    """DQN settings with the natural variant the certified DQN baselines train on: dueling head,
    double-DQN target, min(δ², |δ|) (RADIAL-DQN's and CAR-DQN's)."""

    dueling: bool = field(default=True, metadata={"help": "dueling Q-network (the baseline's)"})
    double_q: bool = field(default=True, metadata={"help": "double-DQN target (the baseline's)"})
    td_loss: str = field(
        default="min-sq-abs", metadata={"help": "natural TD loss: min-sq-abs (the baseline's) | huber"}
    )


def dqn_kwargs(cfg, tensorboard_log: str | None, device: str) -> dict:
    """SB3 DQN constructor arguments (policy name first) for the resolved TrainConfig `cfg`."""
    hp: DQNParams = cfg.hp
    policy: object = "CnnPolicy" if hp.policy == "cnn" else "MlpPolicy"
    if hp.dueling:
        from ..policy.dueling import DuelingCnnPolicy, DuelingDQNPolicy

        policy = DuelingCnnPolicy if hp.policy == "cnn" else DuelingDQNPolicy
    return dict(
        policy=policy,
        learning_rate=schedule(hp.learning_rate, hp.lr_schedule),
        buffer_size=hp.buffer_size,
        learning_starts=hp.learning_starts,
        batch_size=hp.batch_size,
        tau=hp.tau,
        gamma=hp.gamma,
        train_freq=hp.train_freq,
        gradient_steps=hp.gradient_steps,
        target_update_interval=hp.target_update_interval,
        exploration_fraction=hp.exploration_fraction,
        exploration_initial_eps=hp.exploration_initial_eps,
        exploration_final_eps=hp.exploration_final_eps,
        max_grad_norm=hp.max_grad_norm,
        policy_kwargs=dict(net_arch=list(hp.net_arch)),
        tensorboard_log=tensorboard_log,
        seed=cfg.seed,
        device=device,
        verbose=0,
    )
