"""LSTM policies (sb3-contrib's RecurrentPPO): one-step stepping and state-bound policy views.

* `LSTMStepper.step(x, state)`: π at inputs `x` ``[N, obs]`` from LSTM state ``(h, c)`` each
  ``[layers, N, hidden]``, and the state after reading `x`.
* `BoundPolicy`: π of a recurrent policy with the state fixed per row — the `Victim`-like view the
  belief functions and attacks use (``dist(x)``). An input of B·m rows is matched to state row
  ⌊i/m⌋ (m points per state, row-major), so a neighbourhood ``[B, n, obs]`` flattened to B·n
  rows sees its own state. With `pair=True` an input row is the concatenation (s_0, s_1) of two
  consecutive observations and π(s_1, s_0) is the policy after reading both.
* `RecurrentVictim`: the `victim.Victim` of an LSTM policy, registered as the adapter for policies
  with an ``lstm_actor`` (so `Agent.victim` picks it once this module is imported, as
  `acoe.runs.agent` does).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from .distributions import ActionDist
from .victim import Victim, register_adapter


class LSTMStepper:
    """The actor side of a RecurrentActorCriticPolicy, one step at a time."""

    def __init__(self, model):
        self.policy = model.policy
        self.gaussian = not isinstance(model.action_space, gym.spaces.Discrete)
        lstm = self.policy.lstm_actor
        self.layers, self.hidden = lstm.num_layers, lstm.hidden_size
        self.device = self.policy.device

    def zero_state(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(self.layers, n, self.hidden, device=self.device)
        return z, z.clone()

    def step(self, x: torch.Tensor, state) -> tuple[ActionDist, tuple[torch.Tensor, torch.Tensor]]:
        pol = self.policy
        feats = pol.extract_features(x.to(self.device), pol.pi_features_extractor)
        out, new_state = pol.lstm_actor(feats.unsqueeze(0), state)
        o = pol.action_net(pol.mlp_extractor.forward_actor(out.squeeze(0)))
        if self.gaussian:
            return ActionDist(mean=o, log_std=pol.log_std.expand_as(o)), new_state
        return ActionDist(logits=o), new_state


def repeat_state(state, m: int):
    """Each state row repeated m times (row-major) ``[L, N·m, H]``."""
    return tuple(s.repeat_interleave(m, dim=1) for s in state)


def mask_state(state, starts: torch.Tensor):
    """Zero the state rows whose episode starts (``starts`` ``[N]`` in {0, 1}), as SB3 does."""
    keep = (1.0 - starts.float()).view(1, -1, 1).to(state[0].device)
    return tuple(s * keep for s in state)


class BoundPolicy:
    """π(x | fixed state) per row; see the module docstring. `low`/`high` bound one input."""

    stateful = True  # dist needs the whole batch (rows are matched to states by position)

    def __init__(
        self, stepper: LSTMStepper, state, pair: bool = False, obs_dim: int | None = None, low=None, high=None
    ):
        self.stepper, self.state, self.pair, self.obs_dim = stepper, state, pair, obs_dim
        self.rows = state[0].shape[1]
        if pair and low is not None and np.ndim(low) > 0:
            low, high = np.concatenate([low, low]), np.concatenate([high, high])
        self.low, self.high = low, high

    def dist(self, x: torch.Tensor) -> ActionDist:
        m = len(x) // self.rows
        if m * self.rows != len(x):
            raise ValueError(f"{len(x)} inputs do not split over {self.rows} state rows")
        st = repeat_state(self.state, m) if m > 1 else self.state
        if self.pair:
            d = self.obs_dim
            _, st = self.stepper.step(x[:, :d], st)
            x = x[:, d:]
        return self.stepper.step(x, st)[0]


@register_adapter
class RecurrentVictim(Victim):
    """`victim.Victim` over an LSTM policy: the LSTM states of the envs being played (actor and
    critic, ``[layers, n_envs, hidden]``) are held here; `dist`/`value` read inputs from them
    (B·m inputs ↔ state row ⌊i/m⌋), `advance` moves them past the inputs the policy acted on, and
    `reset_row` starts env i's next episode from zeros."""

    recurrent = True
    stateful = True  # dist needs the whole batch (rows are matched to states by position)

    @staticmethod
    def handles(policy) -> bool:
        return hasattr(policy, "lstm_actor")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if getattr(self.policy, "lstm_critic", None) is None:
            raise ValueError("only LSTM policies with their own critic LSTM are supported")
        self.stepper = LSTMStepper(self.model)
        self.state = self.vstate = None

    def begin(self, n: int) -> None:
        if self.state is None or self.state[0].shape[1] != n:
            self.state, self.vstate = self.stepper.zero_state(n), self.stepper.zero_state(n)

    @staticmethod
    def _rows(state, x: torch.Tensor):
        """`state` matched to the rows of `x` (B·m inputs ↔ state row ⌊i/m⌋)."""
        m = max(len(x) // state[0].shape[1], 1)
        return repeat_state(state, m) if m > 1 else state

    def dist(self, x: torch.Tensor) -> ActionDist:
        if self.state is None:
            self.begin(len(x))
        return self.stepper.step(self._sb3_obs(x.to(self.device)), self._rows(self.state, x))[0]

    def value(self, x: torch.Tensor) -> torch.Tensor:
        if self.state is None:
            self.begin(len(x))
        pol = self.policy
        feats = pol.extract_features(self._sb3_obs(x.to(self.device)), pol.vf_features_extractor)
        out, _ = pol.lstm_critic(feats.unsqueeze(0), self._rows(self.vstate, x))
        return pol.value_net(pol.mlp_extractor.forward_critic(out.squeeze(0))).squeeze(-1)

    @torch.no_grad()
    def advance(self, x: torch.Tensor) -> None:
        pol = self.policy
        obs = self._sb3_obs(x.to(self.device))
        _, self.state = self.stepper.step(obs, self.state)
        feats = pol.extract_features(obs, pol.vf_features_extractor)
        _, self.vstate = pol.lstm_critic(feats.unsqueeze(0), self.vstate)

    def reset_row(self, i: int) -> None:
        for st in (self.state, self.vstate):
            if st is not None:
                for s in st:
                    s[:, i] = 0.0
