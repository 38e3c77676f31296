"""Learned adversaries, trained against one victim: `optimal` (SA-RL), `paad` (PA-AD), `rs`.

* ``optimal`` — an SB3 PPO policy that sees the policy input x and outputs a ∈ [−1, 1]^d; the
  perturbed input is Π(x + ε·a). Trained on the victim-in-the-loop env with reward = −(victim
  reward): the "optimal attack" of SA-RL / ATLA.
* ``paad`` — PA-AD: an RL *director* outputs a policy-perturbation direction (a unit vector in
  the victim's action space for Gaussian policies; a target action distribution for discrete
  ones) and a gradient *actor* finds the input in the ball that moves the victim's action
  that way (`actor_steps` signed-gradient steps).
* ``rs`` — Robust Sarsa: Q^π(s, a) of the victim learned by on-policy TD on its own
  trajectories, with a smoothness penalty on random points of the ε-ball (a sampling
  stand-in for the peers' bound-based regularizer); the attack then minimizes
  Q(s, π(s̃)) by PGD.

`train_adversary` writes an adversary directory: ``adversary.json`` (kind, victim uid and
path — relative to the adversary's directory, see `acoe.core.paths` —, observation and action shapes, ε and its units, steps), ``model.zip`` (the final model)
and ``levels/level-K/model.zip`` for K = 1..5, saved at 20%, 40%, ... of training (the paper's
levels of attacker optimality); ``optimal`` and ``paad`` also write ``curve.csv``, the victim's
return in each episode of the adversary's training (rewritten at each level). Loading one
against another victim, against inputs of another shape, or in other ε units than it was
trained in, is refused with the reason.

ε is in the adversary's units (``policy`` or ``raw``, see `acoe.policy.threat`): the ball is the
per-dimension box of `ThreatModel.radius_like`.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ..core.errors import AcoeError
from ..core.files import atomic_write_text
from ..core.paths import resolve, stored
from ..policy.ascent import signed_ascent
from ..policy.threat import check_eps, check_units
from .base import ATTACKS, Attack, build_params, register

LEVELS = 5
META = "adversary.json"
CURVE = "curve.csv"


# -- the victim-in-the-loop environment ----------------------------------------------------
class AdversaryEnv(gym.Env):
    """One victim episode seen by an adversary: obs = policy input x, reward = −victim reward.

    `kind` ``optimal``: action a ∈ [−1, 1]^obs, input Π(x + r⊙a) with r the per-coordinate
    radius. ``paad``: action = director output (see module docstring), realized by `paad_actor`.
    """

    metadata: dict = {}

    def __init__(self, agent, eps: float, kind: str, seed: int, actor_steps: int = 10, units: str = "policy"):
        super().__init__()
        self.agent, self.kind, self.actor_steps = agent, kind, actor_steps
        self.victim = agent.victim()
        self.threat = agent.threat(eps, units)
        self.venv = agent.make_env(n_envs=1, seed=seed)
        shape = self.venv.observation_space.shape
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
        self.action_space = gym.spaces.Box(
            -1.0, 1.0, director_shape(self.victim) if kind == "paad" else shape, np.float32
        )
        self._x = None
        self._return, self._length = 0.0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._x = self.victim.to_input(self.venv.reset())
        self._return, self._length = 0.0, 0
        return self._x[0].cpu().numpy(), {}

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float32), device=self._x.device).unsqueeze(0)
        x_adv = perturb(self.kind, self.victim, self.threat, self._x, a, self.actor_steps)
        obs, rew, done, infos = self.venv.step(self.victim.env_actions(self.victim.act(x_adv)))
        self._x = self.victim.to_input(obs)
        self._return += float(rew[0])
        self._length += 1
        truncated = bool(infos[0].get("TimeLimit.truncated", False))
        info = {"victim_episode": (self._return, self._length)} if done[0] else {}
        return self._x[0].cpu().numpy(), -float(rew[0]), bool(done[0]) and not truncated, truncated, info

    def close(self):
        self.venv.close()


def director_shape(victim) -> tuple[int, ...]:
    n = victim.action_space.shape[0] if victim.kind == "gaussian" else victim.action_space.n
    return (int(n),)


def paad_actor(
    victim, threat, x: torch.Tensor, direction: torch.Tensor, steps: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Find x̃ in the ball moving the victim's action along the director's `direction` ``[B, A]``.

    Gaussian: maximize cos(μ(x̃) − μ(x), d) + ‖μ(x̃) − μ(x)‖ / σ̄. Discrete: maximize
    −CE(softmax(d), π(x̃)), pulling π towards the director's target distribution.
    """
    with torch.no_grad():
        clean = victim.dist(x)
    value_and_grad = None
    if clean.is_gaussian:
        scale = clean.log_std.exp().mean(-1, keepdim=True)

        def f(xa):
            delta = victim.dist(xa).mean - clean.mean
            return F.cosine_similarity(delta, direction, dim=-1, eps=1e-8) + (delta / scale).norm(dim=-1)

        head = victim.mlp_head()
        if head is not None:  # the same objective differentiated by hand: no autograd per step
            value_and_grad = _paad_gaussian_value_and_grad(head, clean.mean, direction, scale)
    else:
        target = torch.softmax(direction * 5.0, -1)

        def f(xa):
            return (target * F.log_softmax(victim.dist(xa).logits, -1)).sum(-1)

    g = generator if generator is not None else torch.Generator().manual_seed(0)
    return signed_ascent(
        f, x, threat, steps, threat.radius(x) / max(steps, 1) * 2, g, random_start=True, value_and_grad=value_and_grad
    )


def _paad_gaussian_value_and_grad(head, clean_mean: torch.Tensor, direction: torch.Tensor, scale: torch.Tensor):
    """x̃ → (f, ∇f) of PA-AD's Gaussian objective f = cos(Δ, d) + ‖Δ‖/σ̄, Δ = μ(x̃) − μ(x), through
    the policy's `MLPHead` by hand (cos with autograd's ε 1e-8 on both norms)."""
    d = direction.to(clean_mean)
    d_norm = d.norm(dim=-1, keepdim=True).clamp_min(1e-8)

    def value_and_grad(xa: torch.Tensor):
        mean, kept = head.forward(xa)
        delta = mean - clean_mean
        n = delta.norm(dim=-1, keepdim=True)
        n_safe = n.clamp_min(1e-8)
        dot = (delta * d).sum(-1, keepdim=True)
        value = dot / (n_safe * d_norm) + n / scale
        grad_cos = d / (n_safe * d_norm) - torch.where(n > 1e-8, dot * delta / (n_safe**3 * d_norm), 0.0)
        grad_mean = grad_cos + delta / (scale * n_safe) * (n > 0)
        return value.squeeze(-1).to(xa.device), head.input_grad(kept, grad_mean).view_as(xa).to(xa)

    return value_and_grad


def perturb(kind: str, victim, threat, x: torch.Tensor, a: torch.Tensor, actor_steps: int) -> torch.Tensor:
    """The perturbed input for adversary output `a` (already in [−1, 1])."""
    if kind == "optimal":
        return threat.project(x + threat.radius(x) * a.clamp(-1, 1).view_as(x), x)
    return threat.project(paad_actor(victim, threat, x, a, actor_steps), x)


# -- Robust Sarsa --------------------------------------------------------------------------
class SarsaQ(nn.Module):
    """Q^π(x, a): MLP 64-64 tanh over [flattened policy input, action (one-hot if discrete)]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 64):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim + act_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1)
        )

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x.flatten(1), a], -1)).squeeze(-1)


def _action_features(victim, actions: torch.Tensor) -> torch.Tensor:
    if victim.kind == "gaussian":
        return actions.float()
    return F.one_hot(actions.long(), victim.action_space.n).float()


def train_sarsa(
    agent,
    eps: float,
    steps: int,
    seed: int,
    gamma: float | None = None,
    reg: float = 0.1,
    lr: float = 3e-4,
    on_level=None,
    units: str = "policy",
) -> SarsaQ:
    """Fit Q^π of the victim on `steps` of its own (deterministic) transitions (the smoothness
    penalty on the ball of radius `eps` in `units`)."""
    victim = agent.victim()
    threat = agent.threat(eps, units)
    config = getattr(agent, "config", None)  # a run's Agent; a policy given as a Victim has none
    gamma = gamma if gamma is not None else getattr(getattr(config, "hp", None), "gamma", 0.99)
    venv = agent.make_env(n_envs=1, seed=seed)
    obs_dim = int(np.prod(venv.observation_space.shape))
    act_dim = director_shape(victim)[0]
    torch.manual_seed(seed)
    q = SarsaQ(obs_dim, act_dim)
    opt = torch.optim.Adam(q.parameters(), lr=lr, eps=1e-5)
    g = torch.Generator().manual_seed(seed)
    batch, done_steps, level = 2048, 0, 0
    x = victim.to_input(venv.reset())
    while done_steps < steps:
        xs, acts, rews, dones = [], [], [], []
        for _ in range(min(batch, steps - done_steps)):
            a = victim.act(x)
            obs, r, d, infos = venv.step(victim.env_actions(a))
            xs.append(x)
            acts.append(a)
            rews.append(float(r[0]))
            # a time-limit truncation is not a terminal state: bootstrap through it
            dones.append(bool(d[0]) and not infos[0].get("TimeLimit.truncated", False))
            x = victim.to_input(obs)
        done_steps += len(xs)
        X = torch.cat(xs)
        A = _action_features(victim, torch.cat(acts))
        R = torch.tensor(rews, dtype=torch.float32)
        D = torch.tensor(dones, dtype=torch.float32)
        # next state-action of each transition (the last one bootstraps from the current x)
        X1 = torch.cat([X[1:], x])
        A1 = torch.cat([A[1:], _action_features(victim, victim.act(x))])
        n = len(X)
        for _ in range(10):
            perm = torch.randperm(n, generator=g)
            for idx in perm.split(max(n // 32, 1)):
                with torch.no_grad():
                    target = R[idx] + gamma * (1 - D[idx]) * q(X1[idx], A1[idx])
                pred = q(X[idx], A[idx])
                loss = F.smooth_l1_loss(pred, target)
                if reg > 0:
                    xr = threat.sample(X[idx], g)
                    loss = loss + reg * ((q(xr, A[idx]) - pred) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        while on_level is not None and level < LEVELS and done_steps >= steps * (level + 1) / LEVELS:
            level += 1
            on_level(level, q)
    venv.close()
    return q


# -- training and saving -------------------------------------------------------------------
@dataclass
class AdversaryTraining:
    """How an ``optimal`` or ``paad`` adversary's PPO is trained (`acoe attack train --set`). The
    defaults are SB3's PPO defaults; the SA-PPO/ATLA lineage tunes these per victim (its attacker
    scans: lr 1e-3…1e-2, clip 0.2/0.4, entropy 0…1e-3, rewards normalized by their return)."""

    lr: float = 3e-4  # Adam learning rate of the adversary's policy and value
    lr_schedule: str = "constant"  # constant | linear (annealed to 0 over training)
    n_steps: int = 2048  # rollout length (capped at max(64, steps/4))
    batch_size: int = 64  # minibatch size (at most the rollout)
    n_epochs: int = 10  # PPO epochs per rollout
    clip_range: float = 0.2  # PPO clip
    ent_coef: float = 0.0  # entropy bonus
    gamma: float = 0.99  # the adversary's discount
    gae_lambda: float = 0.95  # GAE λ
    normalize_reward: bool = False  # scale −r by a running std of the discounted return (clip ±10)

    def validate(self) -> None:
        if self.lr_schedule not in ("constant", "linear"):
            raise AcoeError(f"lr_schedule must be constant or linear, got '{self.lr_schedule}'")
        if not self.lr > 0 or self.n_steps < 1 or self.batch_size < 1 or self.n_epochs < 1:
            raise AcoeError("lr must be positive and n_steps, batch_size, n_epochs at least 1")
        if (
            not 0 < self.clip_range
            or not 0 <= self.gamma <= 1
            or not 0 <= self.gae_lambda <= 1
            or not self.ent_coef >= 0
        ):
            raise AcoeError("clip_range must be positive, gamma and gae_lambda in [0, 1], ent_coef ≥ 0")

    def ppo_kwargs(self, steps: int) -> dict:
        """SB3 PPO's arguments for a `steps`-step training."""
        n_steps = int(min(self.n_steps, max(64, steps // 4)))
        lr = self.lr if self.lr_schedule == "constant" else (lambda left, lr=self.lr: lr * left)
        return {
            "n_steps": n_steps,
            "batch_size": min(self.batch_size, n_steps),
            "learning_rate": lr,
            "n_epochs": self.n_epochs,
            "clip_range": self.clip_range,
            "ent_coef": self.ent_coef,
            "gamma": self.gamma,
            "gae_lambda": self.gae_lambda,
        }


def adversary_training(kind: str, given: dict | None) -> AdversaryTraining:
    """The settings for a `kind` adversary from ``--set`` strings `given` (refused for ``rs``, whose
    Q is fit by TD, not by PPO)."""

    if kind == "rs" and given:
        raise AcoeError("rs adversaries take no training settings (--set is for optimal and paad)")
    return build_params(AdversaryTraining, dict(given or {}), f"{kind} training")


def train_adversary(
    agent,
    kind: str,
    steps: int,
    out: Path,
    eps: float,
    seed: int = 0,
    progress: bool = True,
    units: str = "policy",
    training: dict | None = None,
) -> Path:
    """Train a `kind` adversary against `agent` for `steps` victim steps into directory `out`,
    at radius `eps` in `units` (``policy`` | ``raw``; recorded, and required wherever it is used),
    its PPO set by `training` (``AdversaryTraining`` fields as strings or values)."""
    if kind not in KINDS:
        raise AcoeError(f"unknown adversary kind '{kind}' (use {', '.join(KINDS)})")
    settings = adversary_training(kind, training)
    if steps <= 0:
        raise AcoeError(f"steps must be positive, got {steps}")
    check_units(units)
    check_eps(eps)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise AcoeError(f"output directory {out} exists and is not empty")
    victim = agent.victim()
    meta = {
        "kind": kind,
        "victim_uid": agent.run.uid if getattr(agent, "run", None) else getattr(victim, "uid", None),
        "victim_path": stored(agent.run.path, out, inside_only=False) if getattr(agent, "run", None) else None,
        "victim_env": agent.env_id,
        "obs_shape": list(victim.input.shape),
        "action_shape": list(director_shape(victim)),
        "eps": eps,
        "eps_units": units,
        "steps": steps,
        "seed": seed,
        "created_at": time.time(),
    }
    if kind != "rs":
        meta["training"] = dataclasses.asdict(settings)
    (out / "levels").mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if kind == "rs":

        def save_level(level, q):
            d = out / "levels" / f"level-{level}"
            d.mkdir(parents=True, exist_ok=True)
            torch.save(q.state_dict(), d / "q.pt")

        q = train_sarsa(agent, eps, steps, seed, on_level=save_level, units=units)
        torch.save(q.state_dict(), out / "q.pt")
        meta["obs_dim"] = int(np.prod(victim.input.shape))
    else:
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.vec_env import VecEnv

        from ..core.lean import check_finite, lean_learning
        from ..envs.vec_fast import vec_classes

        dummy_cls, normalize_cls = vec_classes()
        env: VecEnv = dummy_cls([lambda: AdversaryEnv(agent, eps, kind, seed, units=units)])
        if settings.normalize_reward:
            env = normalize_cls(env, norm_obs=False, norm_reward=True, clip_reward=10.0, gamma=settings.gamma)

        class Levels(BaseCallback):
            """Saves the levels; records each victim episode's return for `CURVE`."""

            def __init__(self):
                super().__init__()
                self.level = 0
                self.curve: list[tuple[int, float, int]] = []

            def _on_step(self):
                for info in self.locals.get("infos", ()):
                    if "victim_episode" in info:
                        self.curve.append((self.num_timesteps, *info["victim_episode"]))
                while self.level < LEVELS and self.num_timesteps >= steps * (self.level + 1) / LEVELS:
                    self.level += 1
                    (out / "levels" / f"level-{self.level}").mkdir(parents=True, exist_ok=True)
                    self.model.save(out / "levels" / f"level-{self.level}" / "model.zip")
                    _write_curve(out, self.curve)
                return True

        model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **settings.ppo_kwargs(steps))
        levels = Levels()
        with lean_learning(model):
            model.learn(steps, callback=levels, progress_bar=progress)
        check_finite(model.policy, f"(the {kind} adversary trained into {out})")
        model.save(out / "model.zip")
        _write_curve(out, levels.curve)
        env.close()
    meta["train_seconds"] = round(time.time() - t0, 1)
    atomic_write_text(out / META, json.dumps(meta, indent=2) + "\n")
    return out


def _write_curve(out: Path, rows: list[tuple[int, float, int]]) -> None:
    """`CURVE`: one row per finished victim episode of adversary training (the step it ended at,
    the victim's return under the adversary in env reward units, its length)."""
    lines = ["step,victim_return,length"] + [f"{t},{r!r},{n}" for t, r, n in rows]
    atomic_write_text(out / CURVE, "\n".join(lines) + "\n")


def load_adversary_meta(path: str | Path, kind: str) -> dict:
    p = Path(path)
    if not (p / META).is_file():
        raise AcoeError(
            f"{p} is not a trained adversary (no {META}); train one with acoe attack train --victim RUN --kind {kind}"
        )
    try:
        meta = json.loads((p / META).read_text())
    except json.JSONDecodeError:
        raise AcoeError(f"{p / META} is corrupt (not valid JSON)") from None
    if meta.get("kind") != kind:
        raise AcoeError(f"{p} holds a '{meta.get('kind')}' adversary, not '{kind}'")
    if meta.get("victim_path"):  # stored relative to the adversary's directory: resolved here
        meta["victim_path"] = str(resolve(meta["victim_path"], p, search_up=True))
    return meta


@dataclass
class LearnedParams:
    path: str = ""  # adversary directory (from `acoe attack train`)
    level: int = LEVELS  # attacker optimality level 1..5 (5 = final)
    transfer: bool = False  # allow use against a victim other than the one it was trained on
    steps: int = 10  # paad actor / rs PGD steps
    sample: bool = False  # optimal/paad: draw the adversary's output from its policy (default: its mean)

    def validate(self) -> None:
        if not self.path:
            raise AcoeError("learned attacks need path=DIR (train one with `acoe attack train`)")
        if not 1 <= self.level <= LEVELS:
            raise AcoeError(f"level must be in 1..{LEVELS}, got {self.level}")


class LearnedAttack(Attack):
    kind = "learned"
    Params = LearnedParams
    needs_model = "model.zip"

    def __init__(self, threat, seed: int = 0, **params):
        super().__init__(threat, seed=seed, **params)
        self.meta = load_adversary_meta(self.params.path, self.name)
        base = Path(self.params.path)
        self.file = (
            base / self.needs_model
            if self.params.level == LEVELS
            else base / "levels" / f"level-{self.params.level}" / self.needs_model
        )
        if not self.file.is_file():
            raise AcoeError(f"adversary {base} has no level {self.params.level} ({self.file} missing)")
        trained_units = self.meta.get("eps_units", "policy")  # adversaries from before units: policy
        if threat.units != trained_units:
            raise AcoeError(
                f"adversary {base} was trained with ε in {trained_units} units; "
                f"use it with --eps-units {trained_units}, not {threat.units}"
            )

    def check(self, victim) -> None:
        super().check(victim)
        shape = list(victim.input.shape)
        if shape != self.meta["obs_shape"]:
            raise AcoeError(
                f"adversary {self.params.path} was trained on inputs of shape "
                f"{tuple(self.meta['obs_shape'])}, but this victim's are {tuple(shape)}"
            )
        uid = getattr(victim, "uid", None)
        if not self.params.transfer and uid != self.meta.get("victim_uid"):
            raise AcoeError(
                f"adversary {self.params.path} was trained against run "
                f"{self.meta.get('victim_path')}, not this victim; pass transfer=true "
                "to use it as a transfer attack"
            )
        trained_eps = self.meta.get("eps")
        if (
            not self.params.transfer
            and trained_eps is not None
            and abs(self.threat.eps - float(trained_eps)) > 1e-5 * max(abs(float(trained_eps)), 1e-8)
        ):
            raise AcoeError(
                f"adversary {self.params.path} was trained at ε {float(trained_eps):g}, not "
                f"{self.threat.eps:g}; use it at ε {float(trained_eps):g}, or pass transfer=true "
                "to use it as a transfer attack"
            )

    def describe(self):
        return {**super().describe(), "adversary": self.meta}


class PolicyAdversary(LearnedAttack):
    """A learned attack whose model is an SB3 PPO policy over the policy input."""

    def __init__(self, threat, seed: int = 0, **params):
        super().__init__(threat, seed=seed, **params)
        from stable_baselines3 import PPO

        self.model = PPO.load(self.file, device="cpu")

    def output(self, x: torch.Tensor) -> torch.Tensor:
        """The adversary policy's output ``[B, *action]`` in [−1, 1] for inputs `x`: its mean (the
        lineage's test-time attack), or with ``sample=true`` a draw from its Gaussian (the policy
        it was trained as), with this attack's generator."""
        if not self.params.sample:
            a, _ = self.model.predict(x.cpu().numpy(), deterministic=True)
            return torch.as_tensor(a, device=x.device)
        with torch.no_grad():
            obs, _ = self.model.policy.obs_to_tensor(x.cpu().numpy())
            # a Box-action PPO policy: one diagonal Gaussian (SB3 types it as possibly a list)
            dist = cast(torch.distributions.Normal, self.model.policy.get_distribution(obs).distribution)
            noise = torch.randn(dist.mean.shape, generator=self.generator)
            drawn = (dist.mean + dist.stddev * noise).clamp(-1.0, 1.0)
        return drawn.to(x.device)


@register
class Optimal(PolicyAdversary):
    name = "optimal"
    label = "Optimal"
    summary = "learned optimal adversary (SA-RL): a PPO policy that outputs the perturbation"

    def run(self, victim, x):
        return perturb("optimal", victim, self.threat, x, self.output(x), 0)


@register
class PAAD(PolicyAdversary):
    name = "paad"
    label = "PA-AD"
    summary = "PA-AD: a learned director picks the policy-perturbation direction, a gradient actor realizes it"

    def run(self, victim, x):
        return paad_actor(victim, self.threat, x, self.output(x), self.params.steps, self.generator)


@register
class RobustSarsa(LearnedAttack):
    name = "rs"
    label = "RS"
    needs_model = "q.pt"
    summary = "Robust-Sarsa: PGD minimizing the learned Q^π(s, π(s̃)) of the victim"

    def __init__(self, threat, seed: int = 0, **params):
        super().__init__(threat, seed=seed, **params)
        self.q = SarsaQ(self.meta["obs_dim"], self.meta["action_shape"][0])
        try:
            self.q.load_state_dict(torch.load(self.file, map_location="cpu", weights_only=True))
        except Exception as exc:
            raise AcoeError(f"Robust-Sarsa model {self.file} cannot be loaded: {exc}") from None
        self.q.eval()

    def run(self, victim, x):
        def f(xa):  # −Q(s, π(s̃)); expected over π(s̃) for discrete actions
            d = victim.dist(xa)
            if d.is_gaussian:
                return -self.q(x, d.mean)
            probs = torch.softmax(d.logits, -1)
            eye = torch.eye(probs.shape[-1], device=x.device)
            qs = torch.stack([self.q(x, eye[k].expand(len(x), -1)) for k in range(probs.shape[-1])], -1)
            return -(probs * qs).sum(-1)

        return signed_ascent(f, x, self.threat, self.params.steps, self.threat.radius(x) / 10, self.generator)


#: The adversaries `train_adversary` trains (the learned attacks), in registration order.
KINDS = tuple(name for name, cls in ATTACKS.items() if cls.kind == "learned")
