"""Certified bounds on network outputs over L∞ boxes of inputs, by interval bound propagation.

What is bounded: the outputs of torch networks (Linear, Conv2d, ReLU, Tanh, Sigmoid, LeakyReLU,
ELU, Flatten, Identity, Sequential) and of SB3 policies built from them (FlattenExtractor,
NatureCNN, MlpExtractor): an ActorCriticPolicy's Gaussian mean or logits and its value, a DQN
QNetwork's Q-values, the Q-margins ``Q(a*) − Q(y)``, and a dueling ``V + A − mean(A)``. How: an
input box ``[lo, hi]`` ``[N, *obs]`` is pushed through the layers by interval arithmetic (IBP;
centre–radius form for affine layers, ends mapped through monotone activations); linear
functions of the last layer (margins, the dueling mean) are folded into its weights before
bounding, which is tighter than combining separate bounds. ``method="crown-ibp"`` adds a linear
backward pass for the output over the network's last Linear/ReLU/Tanh/Sigmoid layers
(`acoe.bounds.crown`). All of it is batched over N, runs in float32 or float64 and is
differentiable w.r.t. the network parameters, so training losses can use the bounds.

Units. `box` builds the box in the units of its `x`: with a `ThreatModel`, policy-input units
(the ε-ball of `acoe.policy.threat`). The policy entry points (`policy_output_bounds`, `value_bounds`,
`q_bounds`, `q_margin_lower`, `certified`) take boxes of **SB3 network inputs**, what the SB3
network itself receives and then preprocesses with `preprocess_obs`: for vector observations
that is the policy input unchanged; for uint8 image spaces (when the policy normalizes images)
it is 0–255 intensities, which SB3 divides by 255 inside the network and so do these bounds.
Our pixel policy inputs are in [0, 1], so a box built in policy-input units is converted the
way `Victim._sb3_obs` converts inputs: pass ``(255·lo, 255·hi)``. `interval` on a bare module
takes whatever that module takes (a NatureCNN on its own gets no division by 255).

Bounds are sound up to floating-point rounding. An unsupported layer is a one-line AcoeError
naming its type.
"""

from .crown import crown_ibp_layers, relaxation
from .ibp import (
    PixelScale,
    attained_extremes,
    box,
    check_box,
    ibp_layer,
    ibp_layers,
    interval,
    layers_of,
    linear_box,
    margin_linear_lower,
    split_last_linear,
)
from .policies import (
    METHODS,
    actor_layers,
    bound,
    certified,
    critic_layers,
    dueling_advantage_bounds,
    dueling_margin_lower,
    dueling_q_bounds,
    dueling_streams,
    margin_spec,
    policy_output_bounds,
    q_bounds,
    q_layers,
    q_margin_lower,
    value_bounds,
)

__all__ = [
    "METHODS",
    "PixelScale",
    "actor_layers",
    "attained_extremes",
    "bound",
    "box",
    "certified",
    "check_box",
    "critic_layers",
    "crown_ibp_layers",
    "dueling_advantage_bounds",
    "dueling_margin_lower",
    "dueling_q_bounds",
    "dueling_streams",
    "ibp_layer",
    "ibp_layers",
    "interval",
    "layers_of",
    "linear_box",
    "margin_linear_lower",
    "margin_spec",
    "policy_output_bounds",
    "q_bounds",
    "q_layers",
    "q_margin_lower",
    "relaxation",
    "split_last_linear",
    "value_bounds",
]
