"""Protected (Liu et al., ICLR 2024): pre-training of a set of non-dominated policies; at test
time EXP3 over the set (`acoe.protected_eval`).

One run trains the whole set: its ``steps`` are split evenly over `policies` members. Member k
starts from member k − 1's weights (the released code's ``start_new_iteration``: a new victim
initialized from the last one) and is trained by PPO + SA-PPO's SGLD term on rollouts whose inputs
a fresh PA-AD adversary perturbs. After each victim update the adversary takes one PPO step
(1 victim step, then 1 adversary step, as the code's ``train_step``):

* the **director** (a Gaussian tanh-MLP over the clean policy input x ``[B, obs]``) outputs a
  direction ``[B, A]`` in the victim's action space (a target distribution for discrete
  actions); PA-AD's gradient actor (`attacks.learned.paad_actor`) realizes it in the ε-ball;
* its trajectories are its own rollouts of the current member under the director
  (``adv_rollouts=separate``, the code's) or the member's training rollout itself
  (``shared``: half the env steps; ours);
* from member 2 on, they are merged with the trajectories of the **best** earlier member under
  the same director (the best re-chosen every `best_every` adversary updates by the mean episode
  return of every earlier member against the director). The code's ``merge_saps`` negates the
  rewards, returns and advantages of the current member's set. With the adversary's reward
  −r on both sets that makes it maximize J(π_k, ν) − J(π_best, ν), the reverse of the paper's
  objective max_π min_ν [J(π, ν) − max_{π'∈Π̃} J(π', ν)]. ``regret_sign=paper`` (the default)
  makes the adversary maximize J(π_best, ν) − J(π_k, ν), an attack on which the new member lags
  the set; ``regret_sign=code`` keeps the code's signs. Each set has its own value network, as in
  the code.

The adversary reads raw env rewards (the victim's training env may normalize its own), GAE with
the victim's γ and λ; time-limit truncations end its episodes without bootstrapping.

The set is stored with the learner: members 0..K−2 in `protected_members`, the last member is
the learner's own policy. SA's ε ramps over `sa_warmup` of the first member's steps and is then
held (the code's one scheduler). Unlike the code, PPO's learning rate anneals once over the run,
and the value network and optimizers carry over from member to member (the code anneals per
member and starts each with a fresh value network).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import torch
import torch.nn as nn
from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

from ..attacks.learned import director_shape, paad_actor
from ..core.errors import AcoeError
from ..policy.inputs import PolicyInput
from ..policy.threat import check_eps, check_units
from ..policy.victim import Victim
from .base import Part
from .cacoe.blocks import training_victim
from .registry import method
from .sa_ppo import SAPPOParams, StateAdversarialKL

ADV_ROLLOUTS = ("separate", "shared")
REGRET_SIGNS = ("paper", "code")


# -- the director --------------------------------------------------------------------------------
def _mlp(n_in: int, n_out: int, hidden: list[int]) -> nn.Sequential:
    layers, last = [], n_in
    for h in hidden:
        layers += [nn.Linear(last, h), nn.Tanh()]
        last = h
    return nn.Sequential(*layers, nn.Linear(last, n_out))


class Director(nn.Module):
    """PA-AD's director: N(μ(x), diag σ²) over directions ``[A]``, and two critics V(x): one for
    the current member's trajectories (`v_own`), one for the best earlier member's (`v_best`)."""

    def __init__(self, obs_dim: int, dir_dim: int, hidden: list[int]):
        super().__init__()
        self.mu = _mlp(obs_dim, dir_dim, hidden)
        self.log_std = nn.Parameter(torch.zeros(dir_dim))
        self.v_own = _mlp(obs_dim, 1, hidden)
        self.v_best = _mlp(obs_dim, 1, hidden)

    def policy_parameters(self):
        return list(self.mu.parameters()) + [self.log_std]

    def value_parameters(self):
        return list(self.v_own.parameters()) + list(self.v_best.parameters())

    def dist(self, x: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.mu(x.flatten(1).float()), self.log_std.exp())


class SetState(nn.Module):
    """The pre-training's counters as buffers (checkpointed with the learner): members done, the
    adversary's updates in this member, the best earlier member."""

    # the buffers registered below (declared for the type check)
    members_done: torch.Tensor
    adv_updates: torch.Tensor
    best: torch.Tensor

    def __init__(self):
        super().__init__()
        self.register_buffer("members_done", torch.zeros((), dtype=torch.long))
        self.register_buffer("adv_updates", torch.zeros((), dtype=torch.long))
        self.register_buffer("best", torch.zeros((), dtype=torch.long))


@dataclass
class Trajectories:
    """One rollout seen by the adversary: clean inputs x ``[T, E, obs]``, directions ``[T, E, A]``,
    their log-probabilities ``[T, E]``, raw rewards and episode ends ``[T, E]``, the inputs after
    the last step ``[E, obs]``, and the mean return of the episodes it finished (nan: none)."""

    x: torch.Tensor
    d: torch.Tensor
    logp: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    x_last: torch.Tensor
    mean_return: float


def gae(
    rewards: torch.Tensor, values: torch.Tensor, last_value: torch.Tensor, dones: torch.Tensor, gamma: float, lam: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns ``[T, E]`` for rewards r_t, values V(x_t) and V(x_T) ``[E]``; dones[t]
    ends the episode after step t (no bootstrap across it)."""
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(last_value)
    for t in reversed(range(len(rewards))):
        next_v = last_value if t == len(rewards) - 1 else values[t + 1]
        live = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_v * live - values[t]
        last = delta + gamma * lam * live * last
        adv[t] = last
    return adv, adv + values


def merged_rewards(own: torch.Tensor, best: torch.Tensor | None, sign: str) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The adversary's rewards on the current member's and the best earlier member's trajectories,
    from the raw victim rewards: ``paper`` −r and +r (maximize J(best) − J(own)); ``code`` +r and −r
    (merge_saps negating the first set of −r rewards). Without a best member: −r (PA-AD)."""
    if best is None:
        return -own, None
    if sign == "paper":
        return -own, best
    return own, -best


# -- the perturbed training stream ---------------------------------------------------------------
class DirectedInputs(VecEnvWrapper):
    """The victim's training env with its inputs perturbed by the current director (PA-AD); records
    the stream for ``adv_rollouts=shared``."""

    def __init__(self, venv, part: ProtectedAdversary):
        super().__init__(venv)
        self.part = part
        self.record: list[tuple] = []
        self._x: torch.Tensor | None = None
        self._d = None
        self._logp = None

    def _perturb(self, obs: np.ndarray) -> np.ndarray:
        x = self.part.victim.to_input(obs)
        self._x = x
        x_adv, self._d, self._logp = self.part.perturb(x)
        return x_adv.cpu().numpy().astype(obs.dtype, copy=False)

    def reset(self):
        self.record.clear()
        return self._perturb(self.venv.reset())

    def step_async(self, actions):
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        raw = self.venv.get_original_reward() if isinstance(self.venv, VecNormalize) else rewards
        if self.part.recording:
            self.record.append(
                (
                    self._x,
                    self._d,
                    self._logp,
                    torch.as_tensor(raw, dtype=torch.float32),
                    torch.as_tensor(dones, dtype=torch.float32),
                )
            )
        return self._perturb(obs), rewards, dones, infos


class ProtectedAdversary(Part):
    """The fresh PA-AD adversary of each member, its updates with the best member's trajectories,
    and the set of members (see the module docstring)."""

    prefix = "protected"
    seed_offset = 7_412_009

    def setup(self, algo) -> None:

        h = self.hp
        self.algo = algo
        self.victim = training_victim(algo)  # rebuilt at each rollout (its raw-unit scale follows the statistics)
        if self.victim.pixels:
            raise AcoeError("protected-ppo perturbs vector observations (MuJoCo, classic control, highway), not pixels")
        obs_dim = int(np.prod(algo.observation_space.shape))
        self.dir_dim = director_shape(self.victim)[0]
        with algo.part_rng(self.seed_offset):
            self.director = Director(obs_dim, self.dir_dim, list(h.adv_layers))
        self.pi_opt = torch.optim.Adam(self.director.policy_parameters(), lr=h.adv_lr, eps=1e-5)
        self.v_opt = torch.optim.Adam(self.director.value_parameters(), lr=h.adv_value_lr, eps=1e-5)
        self.members = nn.ModuleList(copy.deepcopy(algo.policy) for _ in range(max(h.policies - 1, 0)))
        for m in self.members:
            m.optimizer = None  # type: ignore[assignment]  # torch types Module attributes as Tensor | Module
            m.requires_grad_(False)
        self.state = SetState()
        self.gen = self.generator(algo)
        self.recording = h.adv_rollouts == "shared"
        self._adv_env = None

    def modules(self) -> dict:
        return {
            "protected_director": self.director,
            "protected_pi_opt": self.pi_opt,
            "protected_v_opt": self.v_opt,
            "protected_members": self.members,
            "protected_state": self.state,
        }

    def wrap_env(self, env):
        return DirectedInputs(env, self)

    # -- the set -----------------------------------------------------------------------------
    def member_steps(self, algo) -> float:
        return max(algo._total_timesteps, 1) / self.hp.policies

    def member_index(self, algo) -> int:
        """The member being trained at the learner's current step."""
        return min(int(algo.num_timesteps // self.member_steps(algo)), self.hp.policies - 1)

    def rollout_start(self, algo) -> None:

        self.victim = training_victim(algo)
        k = self.member_index(algo)
        while int(self.state.members_done) < k:  # the previous member is done: keep it, fresh adversary
            j = int(self.state.members_done)
            self.members[j].load_state_dict(algo.policy.state_dict())
            self.state.members_done += 1
            self.state.adv_updates.zero_()
            self.state.best.zero_()
            self._fresh_adversary(algo, j + 1)

    def _fresh_adversary(self, algo, k: int) -> None:
        with algo.part_rng(self.seed_offset + 1000 * k):
            fresh = Director(int(np.prod(algo.observation_space.shape)), self.dir_dim, list(self.hp.adv_layers))
        self.director.load_state_dict(fresh.state_dict())
        self.pi_opt.state.clear()
        self.v_opt.state.clear()

    # -- perturbing --------------------------------------------------------------------------
    def threat(self):
        return self.victim.threat(self.hp.adv_eps, self.hp.adv_eps_units)

    @torch.no_grad()
    def directions(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        dist = self.director.dist(x)
        d = dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=self.gen)
        return d, dist.log_prob(d).sum(-1)

    def perturb(self, x: torch.Tensor, victim=None):
        """(x̃, d, log p(d)) for clean policy inputs `x` ``[E, obs]`` (float32): the director's
        sampled direction realized by PA-AD's actor on `victim` (default: the member in training)."""

        victim = victim if victim is not None else self.victim
        d, logp = self.directions(x)
        if self.hp.adv_eps <= 0:
            return x, d, logp
        with torch.enable_grad():
            x_adv = paad_actor(victim, self.threat(), x, d, self.hp.adv_actor_steps, self.gen)
        return x_adv.detach(), d, logp

    # -- the adversary's own rollouts ----------------------------------------------------------
    def adversary_env(self, algo):
        cfg = getattr(algo, "train_config", None)
        if cfg is None:
            raise AcoeError("protected: the adversary's rollouts need the run's config (train through acoe)")
        if self._adv_env is None:
            from ..envs.factory import make_vec_env

            self._adv_env = make_vec_env(
                cfg.env,
                n_envs=cfg.n_envs,
                seed=cfg.seed + 104_729,
                training=False,
                normalize_obs=cfg.normalize_obs,
                clip_obs=cfg.clip_obs,
                env_kwargs=cfg.env_kwargs,
            )
            self._adv_obs = None
        norm = algo.get_vec_normalize_env()
        if norm is not None and isinstance(self._adv_env, VecNormalize):  # the victim's input as it is now
            self._adv_env.obs_rms = copy.deepcopy(norm.obs_rms)
        return self._adv_env

    def collect(self, algo, policy, steps: int) -> Trajectories:
        """`steps` steps per env of `policy` (an SB3 policy of the set) under the director."""

        env = self.adversary_env(algo)
        victim = training_victim(algo) if policy is algo.policy else _member_victim(algo, policy)
        if self._adv_obs is None:
            self._adv_obs = env.reset()
        obs = self._adv_obs
        xs, ds, lps, rs, dn = [], [], [], [], []
        ret = np.zeros(env.num_envs)
        finished: list[float] = []
        for _ in range(steps):
            x = victim.to_input(obs)
            x_adv, d, logp = self.perturb(x, victim)
            with torch.no_grad():
                actions = victim.env_actions(victim.act(x_adv))
            obs, rewards, dones, _ = env.step(actions)
            ret += rewards
            finished += list(ret[dones])
            ret[dones] = 0.0
            xs.append(x.float())
            ds.append(d)
            lps.append(logp)
            rs.append(torch.as_tensor(rewards, dtype=torch.float32))
            dn.append(torch.as_tensor(dones, dtype=torch.float32))
        self._adv_obs = obs
        return Trajectories(
            torch.stack(xs),
            torch.stack(ds),
            torch.stack(lps),
            torch.stack(rs),
            torch.stack(dn),
            victim.to_input(obs).float(),
            float(np.mean(finished)) if finished else float("nan"),
        )

    def shared(self, algo) -> Trajectories:
        env = algo.env
        while not isinstance(env, DirectedInputs):
            env = env.venv
        rec = env.record
        x, d, lp, r, dn = (torch.stack([row[i] for row in rec]) for i in range(5))
        env.record = []
        assert env._x is not None  # set by the env's reset
        return Trajectories(x.flatten(2).float(), d, lp, r, dn, env._x.flatten(1).float(), float("nan"))

    # -- the adversary's update ----------------------------------------------------------------
    def after_update(self, algo) -> None:
        h = self.hp
        k = int(self.state.members_done)  # the member this rollout trained
        self.record(algo, "member", float(k))
        own = self.shared(algo) if h.adv_rollouts == "shared" else self.collect(algo, algo.policy, algo.n_steps)
        best = None
        if k > 0:
            if int(self.state.adv_updates) % h.best_every == 0:
                scores = [self.collect(algo, self.members[j], algo.n_steps).mean_return for j in range(k)]
                scores = [-np.inf if np.isnan(s) else s for s in scores]
                self.state.best.fill_(int(np.argmax(scores)))
            best = self.collect(algo, self.members[int(self.state.best)], algo.n_steps)
        self.record(algo, "best", float(self.state.best) if k > 0 else -1.0)  # -1: no earlier member
        self.update_director(algo, own, best)
        self.state.adv_updates += 1

    def update_director(self, algo, own: Trajectories, best: Trajectories | None) -> None:
        h = self.hp
        r_own, r_best = merged_rewards(own.rewards, None if best is None else best.rewards, h.regret_sign)
        # r_best is a tensor where best is given
        sets = [(own, r_own, self.director.v_own)]
        sets += [] if best is None else [(best, cast(torch.Tensor, r_best), self.director.v_best)]
        xs, ds, lps, advs, rets, set_ids = [], [], [], [], [], []
        for i, (t, r, v) in enumerate(sets):
            with torch.no_grad():
                values = v(t.x.flatten(2)).squeeze(-1)
                last = v(t.x_last.flatten(1)).squeeze(-1)
            adv, ret = gae(r, values, last, t.dones, algo.gamma, algo.gae_lambda)
            xs.append(t.x.flatten(0, 1).flatten(1))
            ds.append(t.d.flatten(0, 1))
            lps.append(t.logp.flatten())
            advs.append(adv.flatten())
            rets.append(ret.flatten())
            set_ids.append(torch.full((adv.numel(),), i))
        x, d, old_lp, adv, ret, which = (torch.cat(v) for v in (xs, ds, lps, advs, rets, set_ids))
        n = len(x)
        pi_losses, v_losses = [], []
        for _ in range(h.adv_epochs):
            perm = torch.randperm(n, generator=self.gen)
            for idx in perm.chunk(h.adv_minibatches):
                a = adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8) if len(a) > 1 else a
                dist = self.director.dist(x[idx])
                ratio = (dist.log_prob(d[idx]).sum(-1) - old_lp[idx]).exp()
                clipped = ratio.clamp(1 - h.adv_clip_range, 1 + h.adv_clip_range)
                pi_loss = -torch.min(ratio * a, clipped * a).mean() - h.adv_ent_coef * dist.entropy().sum(-1).mean()
                self.pi_opt.zero_grad()
                pi_loss.backward()
                self.pi_opt.step()
                own_rows = which[idx] == 0
                v_pred = torch.where(
                    own_rows, self.director.v_own(x[idx]).squeeze(-1), self.director.v_best(x[idx]).squeeze(-1)
                )
                v_loss = ((v_pred - ret[idx]) ** 2).mean()
                self.v_opt.zero_grad()
                v_loss.backward()
                self.v_opt.step()
                pi_losses.append(float(pi_loss.detach()))
                v_losses.append(float(v_loss.detach()))
        self.record(algo, "adv_policy_loss", float(np.mean(pi_losses)) if pi_losses else 0.0)
        self.record(algo, "adv_value_loss", float(np.mean(v_losses)) if v_losses else 0.0)
        self.record(algo, "victim_return", own.mean_return if not np.isnan(own.mean_return) else float("nan"))


def _member_victim(algo, policy):
    """A `Victim` over an earlier member (an SB3 policy of the learner's class), on the learner's input."""
    from types import SimpleNamespace

    view = SimpleNamespace(
        policy=policy, device=algo.device, action_space=algo.action_space, observation_space=algo.observation_space
    )
    return Victim(view, PolicyInput.from_model(algo), decision=True)


class MemberSmoothness(StateAdversarialKL):
    """SA-PPO's SGLD term with its ε ramped over `sa_warmup` of the *first* member's steps, then
    held: the released code builds its ε scheduler once, not per member."""

    def schedule(self, algo) -> float:
        if self.s.warmup <= 0:
            return 1.0
        per = max(algo._total_timesteps, 1) / self.hp.policies
        rollout = algo.n_steps * algo.n_envs
        per_update = max(algo.n_epochs * (rollout // algo.batch_size), 1)
        at = algo.num_timesteps - rollout + rollout * min(self.minibatch / per_update, 1.0)
        return min(1.0, max(at, 0.0) / (self.s.warmup * per))


def protected_parts(hp) -> tuple:
    return ((MemberSmoothness,) if hp.kappa > 0 else ()) + (ProtectedAdversary,)


def protected_cost(hp) -> float:
    """`benchmarks/method_cost.py`'s window (Hopper-v5, a 2-member set timed over its second
    member, one thread): 12.7× PPO with the adversary's own rollouts, 9.3× with ``shared`` ones.
    Nearly all of it is PA-AD's 10-step actor at batch 1, about 2.75 calls per victim env step
    (the victim's rollout, the adversary's, the best member's, the scoring rollouts)."""
    return 9.3 if hp.adv_rollouts == "shared" else 12.7


@method(
    "protected-ppo",
    base="ppo",
    label="Protected-PPO",
    summary="a set of non-dominated PPO policies, each trained against a fresh PA-AD adversary; EXP3 over the set at test time",
    parts=protected_parts,
    preset="protected-ppo",
    cost=protected_cost,
    log_prefix="protected",
    evaluator="acoe.evaluation.suite:adapted_suite",
)
@dataclass
class ProtectedParams(SAPPOParams):
    """PPO + SA-PPO's SGLD term (κ, sa_eps, …) + Protected's set and adversary + its test-time EXP3."""

    kappa: float = field(default=0.3, metadata={"help": "κ, weight of the SGLD smoothness term (robust_ppo_reg)"})
    sa_steps: int = field(default=2, metadata={"help": "SGLD steps (robust_ppo_pgd_steps)"})
    policies: int = field(
        default=10, metadata={"help": "members of the set (the code's iteration); steps split evenly"}
    )
    history: int = field(
        default=-1, metadata={"help": "input history: -1 = MLP on one state (LSTM histories: not supported)"}
    )
    adv_eps: float = field(
        default=0.075, metadata={"help": "ε of the PA-AD adversary in training (policy units by default)"}
    )
    adv_eps_units: str = field(default="policy", metadata={"help": "units of adv_eps: policy | raw"})
    adv_actor_steps: int = field(default=10, metadata={"help": "PA-AD actor's signed-gradient steps"})
    adv_lr: float = field(default=1e-2, metadata={"help": "director learning rate (adv_ppo_lr_adam)"})
    adv_value_lr: float = field(default=1e-3, metadata={"help": "director critics' learning rate (adv_val_lr)"})
    adv_clip_range: float = field(default=0.4, metadata={"help": "director PPO clip (adv_clip_eps)"})
    adv_ent_coef: float = field(default=3e-4, metadata={"help": "director entropy bonus (adv_entropy_coeff)"})
    adv_epochs: int = field(default=10, metadata={"help": "director PPO epochs per update"})
    adv_minibatches: int = field(default=32, metadata={"help": "director PPO minibatches per epoch"})
    adv_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "director hidden sizes (tanh)"})
    adv_rollouts: str = field(
        default="separate",
        metadata={
            "help": "separate (the adversary collects its own rollouts: the code) | shared (it learns from the victim's)"
        },
    )
    best_every: int = field(
        default=10, metadata={"help": "adversary updates between re-choosing the best earlier member"}
    )
    regret_sign: str = field(
        default="paper",
        metadata={"help": "paper (adversary maximizes J(best) − J(current)) | code (merge_saps' signs: the reverse)"},
    )
    rounds: int = field(default=800, metadata={"help": "test-time EXP3 rounds, one episode each (the paper's 800)"})
    exp3_lr: float = field(default=5.0, metadata={"help": "EXP3 lr: η = lr·√(ln K/(K·T)) (dynamic_attack.py's 5.0)"})
    exp3_normalizer: float = field(
        default=6000.0, metadata={"help": "returns are divided by this before EXP3 (6000: MuJoCo)"}
    )

    def check_steps(self, steps: int, n_envs: int) -> None:
        """Refuse a split of `steps` that gives a member less than one rollout (n_steps × n_envs
        env steps): the members it skips over would be identical copies of the one before."""
        rollout = self.n_steps * n_envs
        if steps < self.policies * rollout:
            fewer = f" or at most policies={steps // rollout}" if steps >= rollout else ""
            raise AcoeError(
                f"protected-ppo: steps {steps} split over policies={self.policies} give each member "
                f"{steps // self.policies} env steps, less than one rollout (n_steps·n_envs = "
                f"{self.n_steps}·{n_envs} = {rollout}); use at least {self.policies * rollout} "
                f"steps{fewer}"
            )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)

        if self.policies < 1:
            raise AcoeError(f"policies must be at least 1, got {self.policies}")
        if self.history not in (-1, 1):
            raise AcoeError(
                f"history={self.history}: LSTM histories are not supported (PA-AD and the SGLD term "
                "need a feed-forward victim); use history=-1, the MLP set"
            )
        if self.adv_rollouts not in ADV_ROLLOUTS:
            raise AcoeError(f"unknown adv_rollouts '{self.adv_rollouts}' (use {', '.join(ADV_ROLLOUTS)})")
        if self.regret_sign not in REGRET_SIGNS:
            raise AcoeError(f"unknown regret_sign '{self.regret_sign}' (use {', '.join(REGRET_SIGNS)})")
        check_eps(self.adv_eps)
        try:
            check_units(self.adv_eps_units)
        except AcoeError as exc:
            raise AcoeError(f"adv_eps_units: {exc}") from None
        for key in ("adv_actor_steps", "adv_epochs", "adv_minibatches", "best_every", "rounds"):
            if getattr(self, key) < 1:
                raise AcoeError(f"{key} must be at least 1, got {getattr(self, key)}")
        for key in ("adv_lr", "adv_value_lr", "adv_clip_range", "exp3_lr", "exp3_normalizer"):
            if not getattr(self, key) > 0:
                raise AcoeError(f"{key} must be positive, got {getattr(self, key)}")
        if self.adv_ent_coef < 0:
            raise AcoeError(f"adv_ent_coef must be non-negative, got {self.adv_ent_coef}")
