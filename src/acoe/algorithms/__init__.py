"""Algorithm registry: name → hyperparameter dataclass, builder, SB3 class, action spaces."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..errors import AcoeError, suggest
from .delta_dqn import A2BDQNParams, A3BDQNParams, build_delta_dqn
from .delta_ppo import A2BPPOParams, A3BPPOParams, build_delta_ppo
from .dqn import DQNParams, build_dqn
from .lstm_ppo import A2BLSTMPPOParams, A3BLSTMPPOParams, LSTMPPOParams, build_delta_lstm_ppo, build_lstm_ppo
from .ppo import PPOParams, build_ppo


@dataclass(frozen=True)
class AlgoSpec:
    """One trainable algorithm.

    `preset` names the preset family file (``presets/train/{preset}-{env family}.yaml``);
    `action_spaces` the gymnasium space class names it accepts (``Box``, ``Discrete``).
    """

    name: str
    params: type
    build: Callable
    sb3_class: Callable[[], type]
    action_spaces: tuple[str, ...]
    preset: str
    summary: str


def _ppo_class():
    from stable_baselines3 import PPO

    return PPO


def _delta_ppo_class():
    from .delta_ppo import DeltaPPO

    return DeltaPPO


def _delta_dqn_class():
    from .delta_dqn import DeltaDQN

    return DeltaDQN


def _lstm_class():
    from sb3_contrib import RecurrentPPO

    return RecurrentPPO


def _delta_lstm_class():
    from .lstm_ppo import DeltaLSTMPPO

    return DeltaLSTMPPO


def _dqn_class():
    from stable_baselines3 import DQN

    return DQN


ALGORITHMS: dict[str, AlgoSpec] = {
    "ppo": AlgoSpec("ppo", PPOParams, build_ppo, _ppo_class, ("Box", "Discrete"), "ppo",
                    "PPO-clip (stable-baselines3)"),
    "dqn": AlgoSpec("dqn", DQNParams, build_dqn, _dqn_class, ("Discrete",), "dqn",
                    "DQN (stable-baselines3)"),
    "a2b-ppo": AlgoSpec("a2b-ppo", A2BPPOParams, build_delta_ppo, _delta_ppo_class, ("Box", "Discrete"),
                        "ppo", "δ-PPO with A2B beliefs (C-ACoE)"),
    "a3b-ppo": AlgoSpec("a3b-ppo", A3BPPOParams, build_delta_ppo, _delta_ppo_class, ("Box", "Discrete"),
                        "ppo", "δ-PPO with A3B beliefs (C-ACoE)"),
    "ppo-lstm": AlgoSpec("ppo-lstm", LSTMPPOParams, build_lstm_ppo, _lstm_class, ("Box", "Discrete"), "ppo",
                         "PPO with an LSTM policy (sb3-contrib RecurrentPPO)"),
    "a2b-lstm-ppo": AlgoSpec("a2b-lstm-ppo", A2BLSTMPPOParams, build_delta_lstm_ppo, _delta_lstm_class,
                             ("Box", "Discrete"), "ppo", "δ-PPO on an LSTM policy, two-step A2B beliefs"),
    "a3b-lstm-ppo": AlgoSpec("a3b-lstm-ppo", A3BLSTMPPOParams, build_delta_lstm_ppo, _delta_lstm_class,
                             ("Box", "Discrete"), "ppo", "δ-PPO on an LSTM policy, two-step A3B beliefs"),
    "a2b-dqn": AlgoSpec("a2b-dqn", A2BDQNParams, build_delta_dqn, _delta_dqn_class, ("Discrete",),
                        "delta-dqn", "δ-DQN with A2B beliefs (C-ACoE)"),
    "a3b-dqn": AlgoSpec("a3b-dqn", A3BDQNParams, build_delta_dqn, _delta_dqn_class, ("Discrete",),
                        "delta-dqn", "δ-DQN with A3B beliefs (C-ACoE)"),
}


def get_algo(name: str) -> AlgoSpec:
    if name not in ALGORITHMS:
        raise AcoeError(f"unknown algorithm '{name}'{suggest(name, ALGORITHMS)}; "
                        f"available: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]
