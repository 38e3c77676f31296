"""A policy's action head as a plain Linear/activation stack, run forward and back by hand.

The attacks inside a training rollout (Protected's PA-AD actor: ten signed-gradient steps per
env step, on a batch of one env) spend most of their time in autograd's per-call overhead, not
in arithmetic. `MLPHead` holds the head's weights and computes its output and the gradient of an
objective of that output with respect to the input with a few matrix products, no graph:
the same numbers as autograd up to float rounding (`input_grad`), or bit for bit the numbers
autograd gives (`autograd_input_grad`: the very backward kernels autograd runs, in its order).

Only plain vector policies qualify (`MLPHead.of` returns None otherwise): an SB3 actor-critic
whose actor is a flatten extractor, a `Sequential` of Linear/Tanh/ReLU layers and a Linear head.
Depends on torch only.
"""

from __future__ import annotations

import torch
import torch.nn as nn

ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu"}


class MLPHead:
    """x ``[B, n_in]`` → Linear → act → … → Linear → out ``[B, n_out]``, in the weights' dtype."""

    def __init__(self, layers: list[tuple[torch.Tensor, torch.Tensor, str | None]]):
        self.layers = layers  # (weight [out, in], bias [out], activation after it or None)

    @classmethod
    def of(cls, policy: nn.Module) -> MLPHead | None:
        """The action head of an SB3 `ActorCriticPolicy` (mean of a Gaussian, or logits), or None
        where the actor is anything but flatten → Linear/Tanh/ReLU stack → Linear."""
        from stable_baselines3.common.torch_layers import FlattenExtractor

        extractor = getattr(policy, "pi_features_extractor", None)
        mlp = getattr(getattr(policy, "mlp_extractor", None), "policy_net", None)
        head = getattr(policy, "action_net", None)
        if getattr(policy, "lstm_actor", None) is not None:  # recurrent: an LSTM before the stack
            return None
        if not (
            isinstance(extractor, FlattenExtractor) and isinstance(mlp, nn.Sequential) and isinstance(head, nn.Linear)
        ):
            return None
        layers = _stack(list(mlp) + [head])
        return None if layers is None else cls(layers)

    @classmethod
    def of_stack(cls, stack: nn.Module) -> MLPHead | None:
        """A `Sequential` of Linear/Tanh/ReLU layers ending in a Linear (e.g. a critic's net), or None."""
        if type(stack) is not nn.Sequential or not len(stack) or not isinstance(stack[-1], nn.Linear):
            return None
        layers = _stack(list(stack))
        return None if layers is None else cls(layers)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """(out ``[B, n_out]``, the activations kept for `input_grad`)."""
        h = x.flatten(1).to(self.layers[0][0])  # the weights' device and dtype
        kept = []
        for w, b, act in self.layers:
            h = torch.addmm(b, h, w.t())
            if act == "tanh":
                h = torch.tanh(h)
            elif act == "relu":
                h = torch.relu(h)
            kept.append(h)
        return h, kept

    def input_grad(self, kept: list[torch.Tensor], grad_out: torch.Tensor) -> torch.Tensor:
        """∂(Σ_b grad_out[b]·out[b])/∂x ``[B, n_in]`` for the activations `kept` of one `forward`."""
        g = grad_out
        for (w, _, act), h in zip(reversed(self.layers), reversed(kept)):
            if act == "tanh":
                g = g * (1 - h * h)
            elif act == "relu":
                g = g * (h > 0)
            g = g @ w
        return g

    def autograd_input_grad(self, kept: list[torch.Tensor], grad_out: torch.Tensor) -> torch.Tensor:
        """`input_grad` as autograd computes it, bit for bit: `torch.autograd.grad` of the same
        forward (Linear = addmm, then Tanh/ReLU) runs ``tanh_backward`` / ``threshold_backward``
        on each activation's output and ``grad.mm(W)`` for each Linear's input, as here."""
        g = grad_out
        for (w, _, act), h in zip(reversed(self.layers), reversed(kept)):
            if act == "tanh":
                g = torch.ops.aten.tanh_backward(g, h)
            elif act == "relu":
                g = torch.ops.aten.threshold_backward(g, h, 0)
            g = g.mm(w)
        return g


def _stack(modules: list[nn.Module]) -> list[tuple[torch.Tensor, torch.Tensor, str | None]] | None:
    """(weight, bias, activation after it) per Linear of `modules` (Linear layers with biases, each
    followed by at most one Tanh/ReLU), as detached views of the parameters — no graph, and the
    optimizer's in-place updates show; None for anything else."""
    layers: list[tuple[torch.Tensor, torch.Tensor, str | None]] = []
    for m in modules:
        if isinstance(m, nn.Linear):
            if m.bias is None:
                return None
            layers.append((m.weight.detach(), m.bias.detach(), None))
        elif type(m) in ACTIVATIONS and layers and layers[-1][2] is None:
            layers[-1] = (*layers[-1][:2], ACTIVATIONS[type(m)])
        else:
            return None
    return layers
