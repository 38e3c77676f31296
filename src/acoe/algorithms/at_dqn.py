"""BCL's adversarial-training inner loss for DQN (Wu & Vorobeychik, ICML 2022; jlwu002/BCL,
``BCL_AT/train.py``): `at-dqn`, and `bcl-dqn --set bcl_inner=at`.

**Perturbation, stored with the transition** (`RIFGSM.after_collect`). For each state s, one
random-start FGSM step: δ₀ ~ U(−ε, ε) per coordinate, g = ∇_δ Σ_a softmax(Q(s + δ₀))_a·Q̄(s)_a
(Q̄ the target network), δ = clip(δ₀ + `at_step`·sign(g), −ε, ε), and the perturbed input is
clip(s − δ) to the ball and the input bounds: a step *down* the expected target value of the
softmax policy. The code computes δ at acting time; Q does not change between two training calls,
so the δ of the transitions stored since the last call are computed here in one batch just before
the next (the target network may have been copied from Q in between: BCL's target is then the
copy). The ε is the one of that call, on RADIAL-DQN's ramp (`radial_*` settings: BCL's code ramps
both inner losses' ε the same way).

**Loss** on every replay batch: κ·L_std + (1 − κ)·L_wc, L_std the natural loss (double-DQN
target, min(d², |d|), dueling: the settings of RADIAL-DQN's natural variant) and
L_wc = mean_s Σ_y h(Q(s + δ, y) − t_y), h(d) = min(d², |d|), t_a = the TD target for the taken
action a (no gradient) and t_y = Q(s, y) for every other action (with its gradient, as the code).
κ is held at `kappa` (the code's default: constant κ = `--kappa-end` 0.8).

δ is kept beside the replay buffer (`TransitionExtras`): float32 for vector inputs, float16 for
pixels (a 200k Atari buffer: 5.6 GB more; ±ε is exact to 5e-4 relative in float16).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..core.errors import AcoeError
from .base import TransitionExtras
from .cacoe.blocks import training_victim
from .radial import RadialDQNParams, _policy_input, _Scheduled
from .registry import method


def ri_fgsm(q_net, q_target, x: torch.Tensor, threat, step: float, sb3_obs, generator: torch.Generator) -> torch.Tensor:
    """BCL-AT's perturbed inputs ``[B, *obs]`` (policy units) for policy inputs `x`: see the module
    docstring. `q_net`/`q_target` take SB3-form observations (`sb3_obs(x)`)."""
    r = torch.as_tensor(threat.radius(x), dtype=x.dtype, device=x.device)
    lo, hi = threat.box(x)
    d0 = (torch.rand(x.shape, generator=generator, dtype=x.dtype).to(x.device) * 2 - 1) * r
    with torch.no_grad():
        target = q_target(sb3_obs(x))
    d = d0.clone().requires_grad_(True)
    with torch.enable_grad():  # the gradient in δ only: the networks' .grad stay untouched
        (g,) = torch.autograd.grad((torch.softmax(q_net(sb3_obs(x + d)), -1) * target).sum(), d)
    delta = torch.minimum(torch.maximum(d0 + step * g.sign(), -r), r)
    return torch.minimum(torch.maximum(x - delta, lo), hi)


def worst_case_loss(q: torch.Tensor, q_pert: torch.Tensor, actions: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """BCL-AT's L_wc: mean over the batch of Σ_y h(Q(s+δ, y) − t_y), h(d) = min(d², |d|), with
    t = Q(s, ·) (`q` ``[B, A]``, its gradient kept) except t_a = `target` ``[B, 1]`` (detached) at the
    taken `actions` ``[B]``."""
    own = torch.zeros_like(q, dtype=torch.bool).scatter_(1, actions.long().view(-1, 1), True)
    diff = (q_pert - torch.where(own, target.detach().expand_as(q), q)).abs()
    return torch.minimum(diff * diff, diff).sum(1).mean()


class RIFGSMWorstCase(_Scheduled):
    """κ·natural loss + (1 − κ)·BCL-AT's worst-case loss on the stored RI-FGSM inputs."""

    prefix = "at"
    seed_offset = 5_303_011
    reads_slots = True

    def setup(self, algo) -> None:
        rb = algo.replay_buffer
        self.victim = training_victim(algo, decision=False)
        dtype = np.float16 if self.victim.pixels else np.float32
        self.extras = TransitionExtras.like(rb, {"delta": tuple(rb.obs_shape)}, dtype=dtype)
        self.gen = self.generator(algo)

    def base_weight(self, algo) -> float:
        return self.hp.kappa

    def after_collect(self, algo) -> None:
        rb = algo.replay_buffer
        pos = self.extras.pending(rb)
        if len(pos) == 0:
            return
        victim = training_victim(algo, decision=False)
        obs = rb._normalize_obs(rb.observations[pos].reshape(-1, *rb.obs_shape), algo._vec_normalize_env)
        x = _policy_input(victim, rb.to_torch(obs))
        eps = self.eps(algo)
        if eps > 0:
            threat = victim.threat(eps, self.hp.radial_eps_units)
            x_adv = ri_fgsm(algo.q_net, algo.q_net_target, x, threat, self.hp.at_step, victim._sb3_obs, self.gen)
            delta = (x_adv - x).detach().cpu().numpy()
        else:  # the code perturbs nothing at ε 0
            delta = np.zeros(x.shape, dtype=np.float32)
        self.extras.arrays["delta"][pos] = delta.reshape(len(pos), rb.n_envs, *rb.obs_shape)
        self.extras.mark_done(rb)

    def loss(self, algo, data, out) -> dict:
        h = self.hp
        self.record(algo, "eps", self.eps(algo))
        if h.kappa >= 1:  # the natural loss alone
            return {}
        pos, envs = out["slots"]
        victim = training_victim(algo, decision=False)
        x = _policy_input(victim, data.observations)
        delta = torch.as_tensor(self.extras.arrays["delta"][pos, envs], device=x.device).to(x.dtype)
        q_pert = algo.q_net(victim._sb3_obs(x + delta))
        return {"worst_case": (1 - h.kappa, worst_case_loss(out["q"], q_pert, data.actions, out["target"]))}


@method(
    "at-dqn",
    base="dqn",
    label="AT-DQN (BCL)",
    summary="κ·double-DQN loss + (1 − κ)·worst-case loss on RI-FGSM inputs stored at acting time (BCL-AT's inner loss)",
    parts=lambda hp: (RIFGSMWorstCase,),
    preset="at-dqn",
    cost=2.7,
    log_prefix="at",
)
@dataclass
class ATDQNParams(RadialDQNParams):
    """RADIAL-DQN's settings (natural variant, κ 0.8, the ε ramp) with BCL-AT's RI-FGSM step."""

    at_step: float = field(
        default=0.375,
        metadata={"help": "RI-FGSM's signed step from its random start (policy-input units; BCL-AT: 0.375)"},
    )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        if not self.at_step > 0:
            raise AcoeError(f"at_step must be positive, got {self.at_step}")
