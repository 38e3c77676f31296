"""The training seam: `RobustPPO`, `RobustRecurrentPPO` and `RobustDQN` own one update loop each
and call a method's **parts** (`Part`) at fixed points; with no parts they train exactly like
stable-baselines3's PPO, sb3-contrib's RecurrentPPO and SB3's DQN (bit for bit on one seed).

Hook points, in the order one iteration calls them:

==================  ==========================================  ==================================
hook                PPO (once per rollout)                      DQN (once per `train` call)
==================  ==========================================  ==================================
``rollout_start``   before the rollout is collected             —
``after_collect``   after GAE, before the epochs                on the transitions stored since
                                                                the last call, before the updates
``advantages``      Â ``[T, E]`` float64 → Â' (chained)         —
``loss``            every minibatch: extra terms added to the   every replay batch: extra terms
                    PPO loss before its one backward pass       added to the TD loss
``after_update``    after the epochs                            after the gradient steps
==================  ==========================================  ==================================

A part's auxiliary networks and optimizers (`Part.modules`) become attributes of the learner
and are saved, loaded and checkpointed with it (state dicts in the SB3 zip). Its settings are
the method's hyperparameter dataclass (`hp`, pickled with the model); each part logs under its
own `prefix` (``{prefix}/{key}``, collected into the run's stats.csv), and the framework logs
the wall time of its hooks as ``{prefix}/seconds`` (since the previous update).

Where the time goes: every learner (with parts or none) also logs running totals, in seconds
since this process began training it, after each update — ``time/rollout_seconds`` (collecting
transitions: env steps, policy forward, callbacks; part hooks excluded), ``time/update_seconds``
(the learner's own update: PPO epochs / DQN gradient steps, part hooks and loss terms excluded;
the backward pass of the parts' terms is shared with the learner's and counted here),
``time/{prefix}_seconds`` (each part's hooks, whenever they run), ``time/wall_seconds``
(everything since training began) and ``time/cpu_seconds`` (the process's CPU time over the same
span: what the steps cost when other work shares the cores). The difference of two stats.csv rows is the split of the
steps between them; timing never changes what is trained.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.utils import explained_variance

from ..core.errors import AcoeError
from ..core.lean import check_finite, lean_learning

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.common.type_aliases import Schedule

    # the mixins are only ever combined with these SB3 classes: the type check sees their
    # attributes; at run time the mixins stay plain classes
    _AlgorithmBase = BaseAlgorithm
else:
    _AlgorithmBase = object


class Part:
    """One piece of a robust method (see the module docstring for when each hook runs).

    Subclasses set `prefix` (their log prefix) and override the hooks they need. `hp` is the
    method's hyperparameter dataclass. Parts draw randomness only from their own generators
    (`Part.generator`) and build their networks inside `RobustMixin.part_rng`, so a part that
    changes nothing leaves the policy's training bit for bit as without it.
    """

    prefix: ClassVar[str] = "part"
    #: offset of this part's seeds from the run's seed (distinct per part class)
    seed_offset: ClassVar[int] = 0

    def __init__(self, hp: Any):
        self.hp = hp

    def setup(self, algo) -> None:
        """Build networks and optimizers (called at construction and again at load)."""

    def modules(self) -> dict[str, Any]:
        """``{attribute name: nn.Module | Optimizer}`` saved with the learner."""
        return {}

    def wrap_env(self, env):
        """The training VecEnv as this part needs it (e.g. recording raw rewards)."""
        return env

    def rollout_start(self, algo) -> None: ...

    def after_collect(self, algo) -> None: ...

    def advantages(self, algo, adv: torch.Tensor) -> torch.Tensor:
        """The rollout's advantages ``[T, E]`` (float64, after the previous part's transform)."""
        return adv

    def loss(self, algo, batch, out: dict[str, Any]) -> dict[str, tuple[float, torch.Tensor]]:
        """Extra loss terms for one minibatch: ``{name: (weight, scalar tensor)}``; the learner adds
        ``weight·term`` to its loss and logs each term's mean as ``{prefix}/{name}``. `out` holds
        the minibatch's forward results (PPO: values, log_prob, entropy, actions, mask, the
        normalized advantages, clip_range, policy_loss; DQN: q, target, td_loss, slots: see
        `reads_slots`). Return (and `record`) the same names on every call: stats.csv's columns
        are fixed by the first update."""
        return {}

    #: DQN: this part's `loss` reads per-transition extras, so `out["slots"]` carries the replay
    #: slots (positions, envs) ``[B]`` of the batch
    reads_slots: ClassVar[bool] = False

    def base_weight(self, algo) -> float:
        """Weight of the learner's own objective on this minibatch — PPO's clipped surrogate, DQN's
        TD loss — for methods that mix it with their own (RADIAL: 0.5 or κ; CAR-DQN: 0). The
        learner multiplies the weights of all parts that override this hook."""
        return 1.0

    def after_update(self, algo) -> None: ...

    # helpers
    def generator(self, algo, extra: int = 0) -> torch.Generator:
        """A CPU generator seeded from the run's seed, this part's `seed_offset` and `extra`."""
        return torch.Generator().manual_seed(int(algo.seed or 0) + self.seed_offset + extra)

    def record(self, algo, key: str, value: float) -> None:
        algo.logger.record(f"{self.prefix}/{key}", value)

    def update_victim(self, algo):
        """`cacoe.training_victim(algo)`, built once per epoch of an update: nothing it reads (the
        normalization statistics, the policy object and its mode) changes between minibatches,
        and building it walks the policy's modules. Keyed on the policy, the step count and the
        update count, so a new rollout or a new `learn` call builds it afresh."""
        key = (id(algo.policy), algo.num_timesteps, algo._n_updates)
        if getattr(self, "_victim_key", None) != key:
            from .cacoe.blocks import training_victim

            self._victim, self._victim_key = training_victim(algo), key
        return self._victim


def _overrides(part: Part, hook: str) -> bool:
    return getattr(type(part), hook) is not getattr(Part, hook)


class RobustMixin(_AlgorithmBase):
    """What RobustPPO, RobustRecurrentPPO and RobustDQN share: parts, their modules, saving.

    `parts` is a tuple of `Part` classes, `hp` the method's settings; both are pickled with the
    model, so a loaded model rebuilds the same parts.
    """

    #: the resolved TrainConfig of the run being trained (set by `MethodSpec.build` and when a
    #: checkpoint is loaded to train on; None for a model loaded to act): parts that build envs of
    #: their own read the env's settings from it. Not saved.
    train_config: Any = None

    #: PPO's and DQN's gradient clipping (declared for the type check; set by their __init__)
    max_grad_norm: float

    def __init__(self, *args, parts: tuple[type[Part], ...] = (), hp: Any = None, **kwargs):
        self.part_classes = tuple(parts)
        self.hp = hp
        super().__init__(*args, **kwargs)

    def learn(self, *args, **kwargs):
        """SB3's ``learn`` inside `core.lean.lean_learning`: the same bits, fewer checks."""
        with lean_learning(self):
            return super().learn(*args, **kwargs)

    @contextmanager
    def part_rng(self, offset: int):
        """Within the block the global torch RNG is seeded from the run's seed + `offset` and is
        restored afterwards (networks of parts are initialized here)."""
        with torch.random.fork_rng():
            torch.manual_seed(int(self.seed or 0) + offset)
            yield

    def _setup_parts(self) -> None:
        self._legacy_parts()
        self.parts = [cls(self.hp) for cls in self.part_classes]
        prefixes = [p.prefix for p in self.parts]
        if len(set(prefixes)) != len(prefixes):
            raise AcoeError(f"two parts share a log prefix: {prefixes}")
        self._part_modules: list[str] = []
        self.part_seconds = {p.prefix: 0.0 for p in self.parts}
        self.time_totals = {"rollout": 0.0, "update": 0.0, **{p.prefix: 0.0 for p in self.parts}}
        self._time_origin: tuple[float, float] | None = None  # (perf_counter, process_time) at the start
        for p in self.parts:
            p.setup(self)
            for name, module in p.modules().items():
                if name in self._part_modules or name in self.__dict__:
                    raise AcoeError(f"part {type(p).__name__}: module name '{name}' is taken")
                setattr(self, name, module)
                self._part_modules.append(name)
        if self.env is not None:
            self.env = self._wrap_for_parts(self.env)

    def _legacy_parts(self) -> None:
        """Models saved before the parts existed (DeltaPPO, DeltaLSTMPPO, DeltaDQN kept their
        settings as `delta`): rebuild their parts from those settings."""
        legacy = self.__dict__.get("delta")
        if not self.part_classes and legacy is not None:
            from .registry import legacy_parts

            self.hp = legacy
            self.part_classes = legacy_parts(self, legacy)

    def _wrap_for_parts(self, env):
        for p in self.parts:
            env = p.wrap_env(env)
        return env

    def set_env(self, env, force_reset: bool = True) -> None:
        super().set_env(self._wrap_for_parts(env), force_reset)

    @property
    def log_prefixes(self) -> tuple[str, ...]:
        return tuple(p.prefix for p in self.parts)

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + [
            "parts",
            "_part_modules",
            "part_seconds",
            "time_totals",
            "_time_origin",
            "train_config",
            *self._part_modules,
        ]

    def _get_torch_save_params(self):
        state_dicts, other = super()._get_torch_save_params()
        return state_dicts + list(self._part_modules), other

    def _part_time(self, prefix: str, seconds: float) -> None:
        """Charge `seconds` of wall time to the part `prefix` (its per-update and running totals)."""
        self.part_seconds[prefix] += seconds
        self.time_totals[prefix] += seconds

    def _parts_total(self) -> float:
        """Seconds spent in all parts' hooks so far (see `time_totals`)."""
        return sum(v for k, v in self.time_totals.items() if k not in ("rollout", "update"))

    @contextmanager
    def _timed(self, phase: str):
        """Adds the block's wall time, less the part time spent inside it, to `time_totals[phase]`."""
        if self._time_origin is None:
            self._time_origin = (time.perf_counter(), time.process_time())
        t0, parts0 = time.perf_counter(), self._parts_total()
        try:
            yield
        finally:
            self.time_totals[phase] += time.perf_counter() - t0 - (self._parts_total() - parts0)

    def _call_parts(self, hook: str, *args) -> None:
        for p in self.parts:
            if _overrides(p, hook):
                t0 = time.perf_counter()
                getattr(p, hook)(self, *args)
                self._part_time(p.prefix, time.perf_counter() - t0)

    def _base_weight(self) -> float | None:
        """Product of the parts' `base_weight` (None where no part sets one: nothing to multiply)."""
        weight = None
        for p in self.parts:
            if _overrides(p, "base_weight"):
                weight = p.base_weight(self) * (1.0 if weight is None else weight)
        return weight

    def _part_losses(self, batch, out: dict[str, Any], logs: dict[str, list[float]]) -> torch.Tensor | None:
        """The weighted sum of every part's extra terms on this minibatch (None: no terms)."""
        total = None
        for p in self.parts:
            if not _overrides(p, "loss"):
                continue
            t0 = time.perf_counter()
            for name, (weight, term) in p.loss(self, batch, out).items():
                logs.setdefault(f"{p.prefix}/{name}", []).append(float(term.detach()))
                total = weight * term if total is None else total + weight * term
            self._part_time(p.prefix, time.perf_counter() - t0)
        return total

    def _optimize(self, loss: torch.Tensor, batch, out: dict[str, Any] | None, logs: dict[str, list[float]]) -> None:
        """One policy optimizer step on `loss` plus the parts' terms on `batch` (none where `out`
        is None), with SB3's gradient clipping over all policy parameters."""
        if out is not None:
            terms = self._part_losses(batch, out, logs)
            if terms is not None:
                loss = loss + terms
        self.policy.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()

    def _record_part_logs(self, logs: dict[str, list[float]]) -> None:
        for key, values in logs.items():
            self.logger.record(key, float(np.mean(values)))
        for prefix, seconds in self.part_seconds.items():
            self.logger.record(f"{prefix}/seconds", seconds)
            self.part_seconds[prefix] = 0.0
        for key, seconds in self.time_totals.items():
            self.logger.record(f"time/{key}_seconds", seconds)
        if self._time_origin is not None:
            self.logger.record("time/wall_seconds", time.perf_counter() - self._time_origin[0])
            self.logger.record("time/cpu_seconds", time.process_time() - self._time_origin[1])


# -- PPO ----------------------------------------------------------------------------------------
if TYPE_CHECKING:

    class _RobustOnPolicyBase(RobustMixin, OnPolicyAlgorithm): ...

else:
    _RobustOnPolicyBase = RobustMixin


class RobustOnPolicyMixin(_RobustOnPolicyBase):
    """The PPO-clip update with the parts' hooks; every SB3 PPO option kept (value clipping,
    `target_kl` early stop, entropy and value weights, gradient clipping, advantage
    normalization). Subclasses say how a minibatch is evaluated and masked."""

    # the settings PPO and RecurrentPPO both have (declared for the type check, not set here);
    # batch_size is an int in PPO, int | None in RecurrentPPO
    clip_range: float | Schedule
    clip_range_vf: float | Schedule | None
    n_epochs: int
    batch_size: Any
    normalize_advantage: bool
    target_kl: float | None

    def _setup_model(self) -> None:
        super()._setup_model()
        self._setup_parts()

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        with self._timed("rollout"):
            self._call_parts("rollout_start")
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)

    # minibatch evaluation (feed-forward; the recurrent twin overrides these)
    def _evaluate(self, batch, actions):
        return self.policy.evaluate_actions(batch.observations, actions)

    def _mask(self, batch):
        return None

    def train(self) -> None:
        with self._timed("update"):
            self._call_parts("after_collect")
            if any(_overrides(p, "advantages") for p in self.parts):
                t0 = time.perf_counter()
                buf = self.rollout_buffer
                adv = torch.as_tensor(buf.advantages, dtype=torch.float64)
                for p in self.parts:
                    adv = p.advantages(self, adv)
                buf.advantages = adv.numpy().astype(np.float32)
                self._part_time(self.parts[0].prefix, time.perf_counter() - t0)
            logs: dict[str, list[float]] = {}
            self._ppo_update(logs)
            self._call_parts("after_update")
        check_finite(self.policy, f"in the update at step {self.num_timesteps}")
        self._record_part_logs(logs)

    def _ppo_update(self, logs: dict[str, list[float]]) -> None:
        """SB3's PPO update (the same operations in the same order), plus the parts' terms."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        # both are Schedules from _setup_model on (SB3 types them as float | Schedule)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        clip_range_vf = None
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]
        entropy_losses, pg_losses, value_losses, clip_fractions = [], [], [], []
        extra = any(_overrides(p, "loss") or _overrides(p, "base_weight") for p in self.parts)
        continue_training = True
        for _epoch in range(self.n_epochs):
            approx_kl_divs = []
            for batch in self.rollout_buffer.get(self.batch_size):
                actions = batch.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = batch.actions.long().flatten()
                mask = self._mask(batch)
                values, log_prob, entropy = self._evaluate(batch, actions)
                values = values.flatten()
                sel = (lambda t: t) if mask is None else (lambda t: t[mask])  # noqa: E731
                advantages = batch.advantages
                if mask is None:
                    if self.normalize_advantage and len(advantages) > 1:
                        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                elif self.normalize_advantage:
                    advantages = (advantages - advantages[mask].mean()) / (advantages[mask].std() + 1e-8)
                ratio = torch.exp(log_prob - batch.old_log_prob)
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -torch.mean(sel(torch.min(policy_loss_1, policy_loss_2)))
                pg_losses.append(policy_loss.item())
                clip_fractions.append(torch.mean(sel((torch.abs(ratio - 1) > clip_range).float())).item())
                if clip_range_vf is None:
                    values_pred = values
                else:
                    values_pred = batch.old_values + torch.clamp(
                        values - batch.old_values, -clip_range_vf, clip_range_vf
                    )
                if mask is None:
                    value_loss = F.mse_loss(batch.returns, values_pred)
                else:
                    value_loss = torch.mean(((batch.returns - values_pred) ** 2)[mask])
                value_losses.append(value_loss.item())
                entropy_loss = -torch.mean(sel(-log_prob)) if entropy is None else -torch.mean(sel(entropy))
                entropy_losses.append(entropy_loss.item())
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                with torch.no_grad():
                    log_ratio = log_prob - batch.old_log_prob
                    approx_kl_div = torch.mean(sel((torch.exp(log_ratio) - 1) - log_ratio)).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)
                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    break
                if extra:
                    weight = self._base_weight()
                    if weight is not None and weight != 1.0:  # a method that mixes the surrogate with its own
                        loss = loss + (weight - 1.0) * policy_loss
                    out = {
                        "values": values,
                        "log_prob": log_prob,
                        "entropy": entropy,
                        "actions": actions,
                        "mask": mask,
                        "advantages": advantages,
                        "clip_range": clip_range,
                        "policy_loss": policy_loss,
                    }
                self._optimize(loss, batch, out if extra else None, logs)
            self._n_updates += 1
            if not continue_training:
                break
        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)


class RobustPPO(RobustOnPolicyMixin, PPO):
    """SB3's PPO with a method's parts (see `Part`)."""


class RobustRecurrentPPO(RobustOnPolicyMixin, RecurrentPPO):
    """sb3-contrib's RecurrentPPO (LSTM policy) with a method's parts; minibatches are padded
    sequences, so every mean is over the mask's valid steps."""

    def _evaluate(self, batch, actions):
        return self.policy.evaluate_actions(batch.observations, actions, batch.lstm_states, batch.episode_starts)

    def _mask(self, batch):
        return batch.mask > 1e-8


# -- DQN ----------------------------------------------------------------------------------------
TD_LOSSES = ("huber", "min-sq-abs")


def td_error_loss(err: torch.Tensor, kind: str = "huber") -> torch.Tensor:
    """Elementwise loss of TD errors `err` (any shape): ``huber`` (SB3's smooth L1, δ = 1) or
    ``min-sq-abs`` = min(err², |err|), the TD loss of RADIAL-DQN and CAR-DQN."""
    if kind == "huber":
        return F.smooth_l1_loss(err, torch.zeros_like(err), reduction="none")
    if kind == "min-sq-abs":
        return torch.minimum(err**2, err.abs())
    raise AcoeError(f"unknown td_loss '{kind}' (use {', '.join(TD_LOSSES)})")


@dataclass
class TransitionExtras:
    """Per-transition values stored beside SB3's replay buffer, at the same (position, env) slots:
    ``arrays[name]`` is ``[buffer_size, n_envs, *shape]``. `pending(rb)` gives the positions
    written since the last `mark_done(rb)`; the first call (a new learner, or one loaded with its
    replay buffer but not its extras) gives every position that holds a transition."""

    buffer_size: int
    n_envs: int
    arrays: dict[str, np.ndarray]
    last_pos: int = 0
    fresh: bool = True

    @classmethod
    def like(cls, rb, shapes: dict[str, tuple[int, ...]], dtype=np.float32) -> TransitionExtras:
        return cls(
            rb.buffer_size,
            rb.n_envs,
            {k: np.zeros((rb.buffer_size, rb.n_envs, *s), dtype=dtype) for k, s in shapes.items()},
        )

    def pending(self, rb) -> np.ndarray:
        """Buffer positions ``[P]`` to fill, oldest first (fewer than one ring between calls)."""
        if self.fresh:
            return np.arange(rb.buffer_size if rb.full else rb.pos)
        if rb.pos >= self.last_pos:
            return np.arange(self.last_pos, rb.pos)
        return np.concatenate([np.arange(self.last_pos, rb.buffer_size), np.arange(0, rb.pos)])

    def mark_done(self, rb) -> None:
        self.last_pos, self.fresh = rb.pos, False


class RobustDQN(RobustMixin, DQN):
    """SB3's DQN with a method's parts (see `Part`). The action rule is the policy class's
    (a method passes its own, e.g. δ-DQN's argmax Q − λδ)."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self._setup_parts()

    def _on_step(self) -> None:
        super()._on_step()
        for p in self.parts:
            step = getattr(p, "on_step", None)
            if step is not None:
                t0 = time.perf_counter()
                step(self)
                self._part_time(p.prefix, time.perf_counter() - t0)

    def collect_rollouts(self, *args, **kwargs):
        with self._timed("rollout"):
            return super().collect_rollouts(*args, **kwargs)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.last_gradient_steps = gradient_steps
        with self._timed("update"):
            self._call_parts("after_collect")
            logs: dict[str, list[float]] = {}
            self._dqn_update(gradient_steps, batch_size, logs)
            self._call_parts("after_update")
        self._record_part_logs(logs)

    def _replay_sample(self, batch_size: int, slotted: bool):
        """SB3's replay draw (the same global-numpy draws) and, with `slotted`, the slots it drew:
        (positions, envs) ``[B]``, where the batch's i-th transition is ``[positions[i], envs[i]]``
        (SB3 draws the env indices first thing in `_get_samples`: they are drawn once ahead from a
        copy of the generator's state, which is then put back). Else (samples, None)."""
        rb = self.replay_buffer
        assert rb is not None  # made by _setup_model
        if not slotted:
            return rb.sample(batch_size, env=self._vec_normalize_env), None
        drawn = []
        own = rb._get_samples

        def recording(batch_inds, env=None):
            state = np.random.get_state()
            drawn.append((np.asarray(batch_inds), np.random.randint(0, high=rb.n_envs, size=(len(batch_inds),))))
            np.random.set_state(state)
            return own(batch_inds, env=env)

        rb._get_samples = recording  # type: ignore[method-assign]  # this draw only: recorded, then removed
        try:
            data = rb.sample(batch_size, env=self._vec_normalize_env)
        finally:
            del rb._get_samples  # the class's method again
        return data, drawn[0]

    def _dqn_update(self, gradient_steps: int, batch_size: int, logs: dict[str, list[float]]) -> None:
        """SB3's DQN update (the same operations in the same order), plus the parts' terms."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        extra = any(_overrides(p, "loss") or _overrides(p, "base_weight") for p in self.parts)
        double_q = bool(getattr(self.hp, "double_q", False))
        td_loss = getattr(self.hp, "td_loss", "huber")
        losses = []
        slotted = any(p.reads_slots for p in self.parts)
        for _ in range(gradient_steps):
            data, slots = self._replay_sample(batch_size, slotted)
            discounts = data.discounts if data.discounts is not None else self.gamma
            with torch.no_grad():
                if double_q:  # the online network picks a', the target network values it
                    best = self.q_net(data.next_observations).argmax(dim=1, keepdim=True)
                    next_q_values = self.q_net_target(data.next_observations).gather(1, best)
                else:
                    next_q_values, _ = self.q_net_target(data.next_observations).max(dim=1)
                    next_q_values = next_q_values.reshape(-1, 1)
                target_q_values = data.rewards + (1 - data.dones) * discounts * next_q_values
            q_all = self.q_net(data.observations)
            current_q_values = torch.gather(q_all, dim=1, index=data.actions.long())
            loss = (
                td_error_loss(current_q_values - target_q_values, td_loss).mean()
                if td_loss != "huber"
                else F.smooth_l1_loss(current_q_values, target_q_values)
            )
            losses.append(loss.item())
            out = None
            if extra:
                out = {"q": q_all, "target": target_q_values, "td_loss": loss, "slots": slots}
                weight = self._base_weight()
                if weight is not None and weight != 1.0:
                    loss = weight * loss
            self._optimize(loss, data, out, logs)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
