"""Training: build envs and the SB3 model from a TrainConfig, checkpoint, log, resume.

`prepare` does every check that can fail on bad input (device, env, action space) before
anything is written; `train` builds the learner, then creates the run directory and learns to
``cfg.steps``; `resume` continues one from its last checkpoint (from step 0 when it was killed
before its first one; a run killed after its final checkpoint is only marked finished).
"""

from __future__ import annotations

import csv
import io
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from ..algorithms import get_algo
from ..core.errors import AcoeError, AcoeWarning
from ..core.paths import stored
from ..core.threads import NUMERIC_PROVENANCE, match_hint, provenance
from ..envs.factory import make_vec_env
from .agent import Agent, load, load_normalizer_stats
from .config import MAX_SEED, TrainConfig, check_device
from .rundir import RunDir, atomic_write_text, check_new_run_dir, default_run_name, package_versions

CURVE_HEADER = ["step", "episode", "return", "length", "wall_time"]


class TrainingInterrupted(AcoeError):
    """Ctrl-C during training; the last checkpoint is intact."""


def check_action_space(cfg: TrainConfig, action_space) -> None:
    spec = get_algo(cfg.algo)
    kind = type(action_space).__name__
    if kind not in spec.action_spaces:
        raise AcoeError(
            f"{cfg.algo} needs a {' or '.join(spec.action_spaces)} action space, "
            f"but {cfg.env} has {kind} actions {action_space}"
        )


def make_train_env(cfg: TrainConfig):
    """The training VecEnv of `cfg` (normalization statistics updating, rewards as trained;
    ``cfg.vec_env`` says whether its envs run in this process or one process each)."""
    return make_vec_env(
        cfg.env,
        n_envs=cfg.n_envs,
        seed=cfg.seed,
        training=True,
        normalize_obs=cfg.normalize_obs,
        normalize_reward=cfg.normalize_reward,
        clip_obs=cfg.clip_obs,
        gamma=cfg.hp.gamma,
        env_kwargs=cfg.env_kwargs,
        vec_env=cfg.vec_env,
    )


def prepare(cfg: TrainConfig):
    """Build the training env and check the device and the algorithm fit it. Writes nothing."""
    check_device(cfg.device, here=True)
    venv = make_train_env(cfg)
    try:
        check_action_space(cfg, venv.action_space)
    except AcoeError:
        venv.close()
        raise
    return venv


_STEP_HOOKS: list[Callable[[int], None]] = []


@contextmanager
def counting_steps(hook: Callable[[int], None]) -> Iterator[None]:
    """Within the block, every run trained in this process calls ``hook(steps)`` with its step
    count when training starts (or resumes) and after each env step."""
    _STEP_HOOKS.append(hook)
    try:
        yield
    finally:
        _STEP_HOOKS.remove(hook)


class RunCallback(BaseCallback):
    """Progress bar, training curve and periodic atomic checkpoints for one run."""

    def __init__(self, run: RunDir, cfg: TrainConfig, progress: bool, on_checkpoint=None):
        super().__init__()
        self.run = run
        self.cfg = cfg
        self.progress = progress
        self.on_checkpoint = on_checkpoint
        self.log_prefix = get_algo(cfg.algo).log_prefix
        self.rows: list[list] = []
        self.stats_rows: list[list] = []
        self.stats_keys: list[str] | None = None
        self.last_stats = -1
        self.recent: deque[float] = deque(maxlen=20)
        self.episodes = 0
        self.last_ckpt = 0
        self.bar = None
        self.t0 = time.time()

    def _on_training_start(self) -> None:
        self.last_ckpt = self.model.num_timesteps
        # a row per PPO update; off-policy learners log at most every 1,000 steps
        self.stats_every = getattr(self.model, "n_steps", 0) * self.model.n_envs or 1000
        if self.run.stats_path.exists():
            with open(self.run.stats_path, newline="") as fh:
                self.stats_keys = next(csv.reader(fh), ["step"])[1:]
        self.episodes = _count_curve_rows(self.run.curve_path)
        if self.progress:
            from tqdm import tqdm

            tty = sys.stderr.isatty()
            self.bar = tqdm(
                total=self.cfg.steps,
                initial=self.model.num_timesteps,
                unit="step",
                unit_scale=True,
                dynamic_ncols=True,
                smoothing=0.05,
                mininterval=0.5 if tty else 30.0,
                desc=f"{self.cfg.algo} {self.cfg.env}",
            )
        self._last_refresh = 0.0
        for hook in _STEP_HOOKS:
            hook(int(self.model.num_timesteps))

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        if dones is not None and np.any(dones):
            infos = self.locals["infos"]
            for i in np.flatnonzero(dones):
                ep = infos[i].get("episode")
                if ep is not None:
                    self.episodes += 1
                    self.recent.append(float(ep["r"]))
                    self.rows.append(
                        [
                            self.num_timesteps,
                            self.episodes,
                            float(ep["r"]),
                            int(ep["l"]),
                            round(time.time() - self.t0, 3),
                        ]
                    )
        if self.bar is not None:
            self.bar.update(self.model.n_envs)
            now = time.time()
            if self.recent and now - self._last_refresh > 1.0:
                self._last_refresh = now
                self.bar.set_postfix(ret=f"{np.mean(self.recent):.1f}", refresh=False)
        for hook in _STEP_HOOKS:
            hook(int(self.model.num_timesteps))
        return True

    def record_stats(self) -> None:
        """Append the latest values the learner's parts logged (``{prefix}/{key}``, after its update)
        to stats.csv, one column per key: the keys of the method's `log_prefix` part (the first
        part's where it names none) without their prefix, the other parts' as ``prefix/key``, and
        the learner's wall-time totals as ``time/…`` (every learner: a plain PPO run has those only)."""
        steps = int(self.model.num_timesteps)
        parts = tuple(f"{p}/" for p in getattr(self.model, "log_prefixes", ()))
        prefixes = parts + ("time/",)  # the learner's wall-time totals (`algorithms.base`)
        primary = f"{self.log_prefix}/" if self.log_prefix else (parts[0] if parts else None)
        values = {
            (k.split("/", 1)[1] if primary and k.startswith(primary) else k): v
            for k, v in self.model.logger.name_to_value.items()
            if k.startswith(prefixes)
        }
        if not values or steps - self.last_stats < self.stats_every:
            return
        if self.stats_keys is None:
            self.stats_keys = sorted(values)
        self.stats_rows.append([steps] + [values.get(k, "") for k in self.stats_keys])
        self.last_stats = steps

    def _on_training_end(self) -> None:
        self.record_stats()

    def _on_rollout_start(self) -> None:
        self.record_stats()
        # After the previous update and before new steps: weights and step count agree.
        if self.model.num_timesteps - self.last_ckpt >= self.cfg.checkpoint_every:
            self.checkpoint()

    def flush_curve(self) -> None:
        """Append the buffered rows of curve.csv and stats.csv (header on a new file)."""
        for path, header, rows in (
            (self.run.curve_path, CURVE_HEADER, self.rows),
            (self.run.stats_path, ["step", *(self.stats_keys or [])], self.stats_rows),
        ):
            if not rows:
                continue
            new = not path.exists()
            with open(path, "a", newline="") as fh:
                w = csv.writer(fh)
                if new:
                    w.writerow(header)
                w.writerows(rows)
            rows.clear()

    def checkpoint(self) -> None:
        steps = int(self.model.num_timesteps)
        self.flush_curve()
        normalizer = self.model.get_vec_normalize_env()
        self.run.save_checkpoint(
            self.model,
            steps,
            normalizer=normalizer,
            save_replay_buffer=self.cfg.save_replay_buffer,
            keep=self.cfg.keep_checkpoints,
        )
        self.last_ckpt = steps
        self.run.save_meta(steps_done=steps)
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.run)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _count_curve_rows(path: Path) -> int:
    if not path.exists():
        return 0
    with open(path, newline="") as fh:
        return max(sum(1 for _ in fh) - 1, 0)


def _truncate_curve(path: Path, steps: int) -> None:
    """Drop curve rows recorded after the checkpoint a run resumes from."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    kept = [rows[0]] + [r for r in rows[1:] if int(r[0]) <= steps]
    if len(kept) != len(rows):
        buf = io.StringIO()
        csv.writer(buf).writerows(kept)
        atomic_write_text(path, buf.getvalue())


@dataclass
class TrainResult:
    run: RunDir
    agent: Agent
    wall_time: float
    marked_finished: bool = False  # a resume found the final checkpoint and only marked the run finished


def train(
    cfg: TrainConfig, out: str | Path | None = None, progress: bool = True, venv=None, on_checkpoint=None
) -> TrainResult:
    """Train a new run of `cfg` into the directory `out` (must be new or empty; None: a new
    ``runs/`` + `default_run_name`). The learner is built before the directory is made, so a
    configuration SB3 refuses leaves nothing behind."""
    if out is not None:
        check_new_run_dir(out)
    driver = get_algo(cfg.algo).driver
    if driver is not None:  # a method that trains several learners (a curriculum's phase runs)
        import importlib

        if venv is not None:
            venv.close()
        return importlib.import_module(driver).train(cfg, out, progress=progress, on_checkpoint=on_checkpoint)
    venv = venv if venv is not None else prepare(cfg)
    model = get_algo(cfg.algo).build(cfg, venv, cfg.device, None)
    if out is None:
        run = RunDir.create(Path("runs") / default_run_name(cfg), cfg, unique=True)
    else:
        run = RunDir.create(Path(out), cfg)
    model.tensorboard_log = str(run.tensorboard_dir)
    with run.training_lock():
        return _learn(run, model, progress, on_checkpoint)


def load_for_training(cfg, ckpt):
    """The learner of checkpoint `ckpt` on a fresh training env of `cfg`, with the checkpoint's
    normalization statistics (and replay buffer), ready to go on learning."""
    venv = prepare(cfg)
    try:
        model = get_algo(cfg.algo).sb3_class().load(ckpt.model, env=venv, device=cfg.device)
    except Exception as exc:
        venv.close()
        raise AcoeError(f"checkpoint {ckpt.path} cannot be loaded: {exc}") from None
    if isinstance(venv, VecNormalize):
        if ckpt.normalizer is None:
            raise AcoeError(f"checkpoint {ckpt.path} is incomplete: no normalization statistics")
        saved = load_normalizer_stats(ckpt.normalizer)
        venv.obs_rms, venv.ret_rms = saved.obs_rms, saved.ret_rms
    if ckpt.replay_buffer is not None and hasattr(model, "load_replay_buffer"):
        model.load_replay_buffer(ckpt.replay_buffer)
    model.train_config = cfg
    return model


def resume(
    path: str | Path, progress: bool = True, device: str | None = None, on_checkpoint=None, vec_env: str | None = None
) -> TrainResult:
    """Continue a killed or interrupted run from its last checkpoint to its target steps.

    Killed before its first checkpoint: it starts again from step 0 (same config, same uid).
    Killed after its final checkpoint but before it was marked finished: it is marked finished
    (``wall_time`` 0). The run's package versions are refreshed when it trains on."""
    if device is not None:
        check_device(device, here=True)
    opened = RunDir.open(path)
    driver = get_algo(opened.config.algo).driver
    if driver is not None:
        import importlib

        return importlib.import_module(driver).resume(
            path, progress=progress, device=device, on_checkpoint=on_checkpoint
        )
    _refuse_finished(opened)  # before the lock: refusing a finished run touches nothing, train.lock included
    with opened.training_lock():  # before anything is read, removed or truncated
        run = RunDir.open(path)
        cfg = run.config
        _refuse_finished(run)  # finished meanwhile by another process
        if device is not None:
            cfg.device = device
        if vec_env is not None:  # how the envs are stepped, never what they return
            cfg.vec_env = vec_env
        if not run.checkpoint_dirs():
            if run.meta["steps_done"] > 0:
                raise AcoeError(
                    f"run {run.path} is damaged: run.json records {run.meta['steps_done']} steps "
                    "but it has no checkpoint"
                )
            return _restart(run, progress, on_checkpoint)
        ckpt = run.latest_checkpoint()
        if ckpt.steps >= cfg.steps:
            return _mark_finished(run, ckpt, on_checkpoint)
        run.remove_stale_tmp()
        model = load_for_training(cfg, ckpt)
        model.set_random_seed((cfg.seed + ckpt.steps) % (MAX_SEED + 1))
        model.tensorboard_log = str(run.tensorboard_dir)
        _truncate_curve(run.curve_path, ckpt.steps)
        _truncate_curve(run.stats_path, ckpt.steps)
        return _learn(run, model, progress, on_checkpoint)


def _refuse_finished(run: RunDir) -> None:
    if run.finished:
        raise AcoeError(
            f"run {run.path} is already finished ({run.meta['steps_done']}/{run.config.steps} steps); nothing to resume"
        )


def _restart(run: RunDir, progress: bool, on_checkpoint) -> TrainResult:
    """Train a run that has no checkpoint from step 0, dropping what its first attempt logged."""
    import shutil

    cfg = run.config
    venv = prepare(cfg)
    model = get_algo(cfg.algo).build(cfg, venv, cfg.device, str(run.tensorboard_dir))
    run.remove_stale_tmp()
    for p in (run.curve_path, run.stats_path):
        p.unlink(missing_ok=True)
    shutil.rmtree(run.tensorboard_dir, ignore_errors=True)
    return _learn(run, model, progress, on_checkpoint)


def _mark_finished(run: RunDir, ckpt, on_checkpoint) -> TrainResult:
    """Finish a run whose last checkpoint already holds its target steps."""
    from .agent import load

    run.remove_stale_tmp()
    run.save_meta(status="finished", steps_done=ckpt.steps)
    if on_checkpoint is not None:
        on_checkpoint(run)
    return TrainResult(run=run, agent=load(run.path, device=run.config.device), wall_time=0.0, marked_finished=True)


def _provenance_update(run: RunDir, done: int) -> dict[str, Any]:
    """run.json's ``provenance`` for the segment about to train; a resume on another CPU, BLAS or
    thread count warns (the float sums change, so the run is no longer one machine's numbers) and
    keeps the earlier segments' provenance in ``provenance_earlier``."""
    now = provenance()
    before = run.meta.get("provenance")
    changed = [k for k in NUMERIC_PROVENANCE if before and before.get(k) != now[k]]
    if done == 0 or not changed:
        return {"provenance": now}
    assert before is not None  # a key changed against it
    listed = ", ".join(f"{k} {before.get(k)} → {now[k]}" for k in changed)
    warnings.warn(
        f"{run.path} resumes at step {done} with {listed}: its numbers from here on are not "
        f"those of one machine and thread count ({match_hint(changed)})",
        AcoeWarning,
        stacklevel=2,
    )
    earlier = list(run.meta.get("provenance_earlier") or [])
    return {"provenance": now, "provenance_earlier": earlier + [{"from_step": done, **before}]}


def _learn(run: RunDir, model, progress: bool, on_checkpoint) -> TrainResult:
    cfg = run.config
    done = int(model.num_timesteps)
    callback = RunCallback(run, cfg, progress, on_checkpoint)
    run.save_meta(status="running", steps_done=done, versions=package_versions(), **_provenance_update(run, done))
    if on_checkpoint is not None:
        on_checkpoint(run)
    t0 = time.time()
    try:
        model.learn(
            total_timesteps=cfg.steps - done, reset_num_timesteps=done == 0, callback=callback, tb_log_name="train"
        )
    except KeyboardInterrupt:
        callback.close()
        run.save_meta(status="interrupted")
        if on_checkpoint is not None:
            on_checkpoint(run)
        if not run.checkpoint_dirs():
            raise TrainingInterrupted(
                f"interrupted before the first checkpoint — start it again from step 0 "
                f"with: acoe train --resume {run.path}"
            ) from None
        raise TrainingInterrupted(
            f"interrupted; last checkpoint at step {run.meta['steps_done']} is intact — "
            f"continue with: acoe train --resume {run.path}"
        ) from None
    except BaseException:
        callback.close()
        run.save_meta(status="failed")
        if on_checkpoint is not None:
            on_checkpoint(run)
        raise
    callback.close()
    callback.checkpoint()
    run.save_meta(status="finished", steps_done=int(model.num_timesteps))
    if on_checkpoint is not None:
        on_checkpoint(run)
    env = model.get_vec_normalize_env()
    obs_rms = env.obs_rms if env is not None and cfg.normalize_obs else None
    if getattr(cfg, "vec_env", "dummy") == "subproc" and model.get_env() is not None:
        model.get_env().close()  # its env processes end with the run, not at garbage collection
    agent = Agent(model, cfg, obs_rms=obs_rms, run=run)
    return TrainResult(run=run, agent=agent, wall_time=time.time() - t0)


def wrap_keys(algo: str, source_algo: str) -> set[str]:
    """The config keys a run of `algo` wrapping a `source_algo` run sets itself (CARRL's radius and
    bound): `algo`'s hyperparameters that `source_algo` lacks. Every other key is the source's."""
    from .config import RUN_KEYS

    theirs = set(get_algo(source_algo).params.__dataclass_fields__) | set(RUN_KEYS) | {"env", "algo"}
    return set(get_algo(algo).params.__dataclass_fields__) - theirs


def wrap(
    source: str | Path,
    algo: str,
    overrides: dict[str, Any] | None = None,
    out: str | Path | None = None,
    device: str | None = None,
    on_checkpoint=None,
) -> TrainResult:
    """A finished run of `algo` around the weights of the finished run `source`, trained by a
    method `algo` wraps (`MethodSpec.wraps`: CARRL around a DQN) — nothing is trained. The new run
    keeps the source's settings, steps, normalization statistics and learning curve; its own keys
    come from its preset, then `overrides` (only its own keys: the training is the source's)."""
    from .config import build_config, load_preset

    spec = get_algo(algo)
    if not spec.wraps:
        raise AcoeError(f"--from: {algo} trains its own networks; only a decision-time method wraps a run (e.g. carrl)")
    src = RunDir.open(source)
    if src.config.algo not in spec.wraps:
        raise AcoeError(
            f"--from: {algo} wraps runs of {', '.join(spec.wraps)}, but {source} is a {src.config.algo} run"
        )
    if not src.finished:
        raise AcoeError(f"--from: run {source} is not finished ({src.meta['steps_done']}/{src.config.steps} steps)")
    data = src.config.to_dict()
    env = data.pop("env")
    data.pop("algo")
    own = wrap_keys(algo, src.config.algo)
    bad = sorted(set(overrides or {}) - own)
    if bad:
        raise AcoeError(
            f"--from keeps the trained run's settings; --set only {algo}'s own keys "
            f"({', '.join(sorted(own))}), not {', '.join(bad)}"
        )
    preset_name, preset_version, preset_values = load_preset(algo, env)
    data.update({k: v for k, v in preset_values.items() if k in own})
    data.update(overrides or {})
    data.update(preset=preset_name, preset_version=preset_version)
    if device is not None:
        data["device"] = device
    cfg = build_config(env, algo, spec.params, data, "--from")
    if out is not None:
        check_new_run_dir(out)
    t0 = time.time()
    trained = load_for_training(src.config, src.latest_checkpoint())
    venv = trained.get_env()
    model = spec.build(cfg, venv, cfg.device, None)
    model.policy.load_state_dict(trained.policy.state_dict())
    model.num_timesteps = int(trained.num_timesteps)
    run = (
        RunDir.create(Path("runs") / default_run_name(cfg), cfg, unique=True)
        if out is None
        else RunDir.create(Path(out), cfg)
    )
    with run.training_lock():
        steps = int(src.meta["steps_done"])
        run.save_checkpoint(model, steps, normalizer=model.get_vec_normalize_env(), keep=cfg.keep_checkpoints)
        if src.curve_path.exists():
            atomic_write_text(run.curve_path, src.curve_path.read_text())
        run.save_meta(
            status="finished",
            steps_done=steps,
            wrapped_from=stored(source, run.path, inside_only=False),
            wrapped_uid=src.uid,
            versions=package_versions(),
        )
    venv.close()
    if on_checkpoint is not None:
        on_checkpoint(run)
    return TrainResult(run=run, agent=load(run.path, device=cfg.device), wall_time=time.time() - t0)
