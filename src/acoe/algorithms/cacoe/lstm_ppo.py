"""The history variant: LSTM PPO (sb3-contrib's RecurrentPPO) and δ-PPO on it with two-step beliefs.

`ppo-lstm` is RecurrentPPO with the PPO presets' settings and an LSTM of `lstm_hidden_size`
(64, the paper's). `a2b-lstm-ppo` / `a3b-lstm-ppo` add the C-ACoE correction of δ-PPO, with the
appendix's state-history beliefs (`beliefs.history`): pairs (s_1, s_0) over the current
neighbourhood × the previous observation's `history_topk` most believed neighbours, the policy
read through its LSTM from the state before s_0. The reward model, δ-network and C-ACoE-to-go
are δ-PPO's (on single observations). Vector observations only; no smoothness term or
q_proxy estimator on this variant yet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ...core.errors import AcoeError
from ...policy.recurrent import BoundPolicy, LSTMStepper, mask_state
from ..ppo import PPOParams, build_ppo_kwargs
from ..registry import method
from . import beliefs as B
from .delta_ppo import A2BPPOParams, A3BPPOParams, CACoE


@dataclass
class LSTMFields:
    """LSTM settings; mixed in before a PPO parameter class (their `validate` chains to it)."""

    lstm_hidden_size: int = field(default=64, metadata={"help": "LSTM hidden units (actor and critic)"})
    n_lstm_layers: int = field(default=1, metadata={"help": "stacked LSTM layers"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)  # type: ignore[misc]  # a mixin: chains to the params class it precedes
        if self.lstm_hidden_size < 1 or self.n_lstm_layers < 1:
            raise AcoeError("lstm_hidden_size and n_lstm_layers must be positive")
        if self.policy != "mlp":  # type: ignore[attr-defined]  # a field of the PPO params it precedes
            raise AcoeError("the LSTM variants take vector observations (policy=mlp)")


@dataclass
class HistoryFields(LSTMFields):
    history_topk: int = field(default=2, metadata={"help": "previous neighbours kept (top-k) for two-step beliefs"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        if self.history_topk < 1:
            raise AcoeError(f"history_topk must be at least 1, got {self.history_topk}")
        if self.smoothness_coef > 0:  # type: ignore[attr-defined]  # fields of the params it precedes
            raise AcoeError("the smoothness term is not available on the LSTM variants (smoothness_coef=0)")
        if self.reward_estimator != "model":  # type: ignore[attr-defined]
            raise AcoeError("the LSTM variants use the reward model (reward_estimator=model)")


RECURRENT_VICTIM = "acoe.policy.recurrent:RecurrentVictim"


@method(
    "ppo-lstm",
    base="ppo-lstm",
    label="PPO-LSTM",
    summary="PPO with an LSTM policy (sb3-contrib RecurrentPPO)",
    victim=RECURRENT_VICTIM,
)
@dataclass
class LSTMPPOParams(LSTMFields, PPOParams):
    pass


def history_parts(hp) -> tuple:
    return (HistoryCACoE,)


@method(
    "a2b-lstm-ppo",
    base="ppo-lstm",
    label="A2B-LSTM-PPO",
    parts=history_parts,
    cost=1.1,
    log_prefix="cacoe",
    victim=RECURRENT_VICTIM,
    summary="δ-PPO on an LSTM policy, two-step A2B beliefs",
)
@dataclass
class A2BLSTMPPOParams(HistoryFields, A2BPPOParams):
    pass


@method(
    "a3b-lstm-ppo",
    base="ppo-lstm",
    label="A3B-LSTM-PPO",
    parts=history_parts,
    cost=3.5,
    log_prefix="cacoe",
    victim=RECURRENT_VICTIM,
    summary="δ-PPO on an LSTM policy, two-step A3B beliefs",
)
@dataclass
class A3BLSTMPPOParams(HistoryFields, A3BPPOParams):
    pass


def lstm_kwargs(cfg, tensorboard_log: str | None, device: str) -> dict:
    kwargs = build_ppo_kwargs(cfg, tensorboard_log, device)
    kwargs["policy"] = "MlpLstmPolicy"
    kwargs["policy_kwargs"].update(lstm_hidden_size=cfg.hp.lstm_hidden_size, n_lstm_layers=cfg.hp.n_lstm_layers)
    return kwargs


class HistoryCACoE(CACoE):
    """The C-ACoE part with two-step (history) beliefs read through the policy's LSTM."""

    def beliefs(self, algo, victim, x: torch.Tensor):

        d, buf = self.hp, algo.rollout_buffer
        T, E = buf.buffer_size, buf.n_envs
        stepper = LSTMStepper(algo)
        L, H = stepper.layers, stepper.hidden

        def flat(a: np.ndarray) -> torch.Tensor:  # [T, L, E, H] → [L, T·E, H] (t-major rows)
            return torch.as_tensor(a, device=algo.device).permute(1, 0, 2, 3).reshape(L, T * E, H)

        starts = torch.as_tensor(buf.episode_starts, device=algo.device).reshape(T * E)
        state = mask_state((flat(buf.hidden_states_pi), flat(buf.cell_states_pi)), starts)
        rows = torch.arange(T * E, device=algo.device)
        has_prev = (rows >= E) & (starts < 0.5)
        prev_index = (rows - E).clamp_min(0)
        x = x.flatten(1)  # beliefs over flat inputs (highway's [vehicles, features] included)
        vector = victim.input.flat()  # the LSTM reads one vector per step
        low, high = vector.low, vector.high
        threat = vector.threat(d.belief_eps)
        pts = B.neighbourhood(x, threat, d.neighbours, d.neighbourhood, d.include_observed, self.gen)

        def view(idx: torch.Tensor, pair: bool):
            src = prev_index[idx] if pair else idx
            st = tuple(s[:, src] for s in state)
            return BoundPolicy(stepper, st, pair=pair, obs_dim=x.shape[1], low=low, high=high)

        return pts, B.history(
            d.belief,
            view,
            x,
            pts,
            threat,
            prev_index,
            has_prev,
            d.history_topk,
            d.temperature,
            d.pgd_steps,
            d.pgd_step,
            self.gen,
        )
