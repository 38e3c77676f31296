"""Dueling Q-networks (Wang et al., 2016) for SB3's DQN: Q(s, ·) = V(s) + A(s, ·) − mean_a A(s, a).

The features extractor (Flatten for vectors, the Nature CNN for pixels) feeds two streams, each
an MLP with the run's `net_arch` hidden sizes: the value stream ends in ``Linear(·, 1)``, the
advantage stream in ``Linear(·, A)`` (RADIAL-DQN's and CAR-DQN's Atari network: NatureCNN, then
512 → 1 and 512 → |A|). `acoe.bounds` sees the head as one equivalent MLP (`as_sequential`: the
streams side by side, the mean subtraction folded into the last layer), so IBP and CROWN-IBP
bound it as tightly as the two streams apart.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.torch_layers import NatureCNN, create_mlp
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn


class TensorLinear(nn.Linear):
    """A Linear layer over given weight ``[out, in]`` and bias ``[out]`` tensors (not parameters of
    its own: gradients flow to whatever they were computed from)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None):
        nn.Module.__init__(self)
        self.out_features, self.in_features = weight.shape
        # plain tensors where nn.Linear declares Parameters (bias None as with bias=False)
        self.weight, self.bias = weight, bias  # type: ignore[assignment]


def _linears(stream: nn.Sequential) -> tuple[list[nn.Linear], list[nn.Module]]:
    linears = [m for m in stream if isinstance(m, nn.Linear)]
    acts = [m for m in stream if not isinstance(m, nn.Linear)]
    return linears, acts


def _bias(layer: nn.Linear) -> torch.Tensor:
    return (
        layer.bias
        if layer.bias is not None
        else torch.zeros(layer.out_features, dtype=layer.weight.dtype, device=layer.weight.device)
    )


class DuelingHead(nn.Module):
    """Features ``[N, F]`` → Q ``[N, A]`` as V + A − mean(A)."""

    def __init__(self, features_dim: int, n_actions: int, net_arch: list[int], activation_fn=nn.ReLU):
        super().__init__()
        self.value = nn.Sequential(*create_mlp(features_dim, 1, list(net_arch), activation_fn))
        self.advantage = nn.Sequential(*create_mlp(features_dim, n_actions, list(net_arch), activation_fn))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        adv = self.advantage(features)
        return self.value(features) + adv - adv.mean(dim=1, keepdim=True)

    def as_sequential(self) -> nn.Sequential:
        """The same function as one MLP (for `acoe.bounds`): the streams side by side — stacked
        first layer, block-diagonal hidden layers — and a last layer with V's weights and A's
        mean-centred weights folded together, so Q = V + A − mean(A) exactly. Differentiable in
        the head's parameters; bounds through it equal bounds of the two streams apart."""
        lv, acts = _linears(self.value)
        la, _ = _linears(self.advantage)
        n = la[-1].out_features
        last_a_w = la[-1].weight - la[-1].weight.mean(0, keepdim=True)
        last_b = _bias(lv[-1]) + _bias(la[-1]) - _bias(la[-1]).mean()
        if len(lv) == 1:  # no hidden layers: both streams read the features
            return nn.Sequential(TensorLinear(lv[0].weight.expand(n, -1) + last_a_w, last_b))
        layers: list[nn.Module] = [
            TensorLinear(torch.cat([lv[0].weight, la[0].weight]), torch.cat([_bias(lv[0]), _bias(la[0])])),
            acts[0],
        ]
        for i in range(1, len(lv) - 1):
            layers += [
                TensorLinear(torch.block_diag(lv[i].weight, la[i].weight), torch.cat([_bias(lv[i]), _bias(la[i])])),
                acts[i],
            ]
        layers.append(TensorLinear(torch.cat([lv[-1].weight.expand(n, -1), last_a_w], dim=1), last_b))
        return nn.Sequential(*layers)


class DuelingQNetwork(QNetwork):
    """SB3's QNetwork with a `DuelingHead` as its `q_net`."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.q_net = DuelingHead(self.features_dim, int(self.action_space.n), self.net_arch, self.activation_fn)


class DuelingDQNPolicy(DQNPolicy):
    """DQN policy (online and target networks) with dueling Q-networks."""

    def make_q_net(self) -> DuelingQNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return DuelingQNetwork(**net_args).to(self.device)


class DuelingCnnPolicy(DuelingDQNPolicy):
    """`DuelingDQNPolicy` on the Nature CNN (pixels)."""

    def __init__(self, *args, features_extractor_class=NatureCNN, **kwargs):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
