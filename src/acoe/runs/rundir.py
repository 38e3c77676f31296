"""Run directories: layout, metadata, atomic checkpoints and their validation.

Layout of one run::

    RUN/
      run.json                  identity: uid, env, family, algo, seed, target steps, status,
                                steps done, package version, git revision, the versions of
                                the packages that decide the numbers (refreshed on resume), times;
                                a wrap's `wrapped_from`, relative to this directory (`acoe.core.paths`)
      config.yaml               the fully resolved configuration (flat keys)
      curve.csv                 training curve: one row per finished training episode
      tb/                       TensorBoard logs
      train.lock                flock-ed by the process training it (names its host and pid)
      checkpoints/
        .gitignore              leaves all but the newest checkpoint out of version control
        step-000000050000/      one complete checkpoint, renamed into place atomically
          model.zip             SB3 weights and optimizer state
          vecnormalize.pkl      observation/reward normalization statistics (if used)
          replay_buffer.pkl     off-policy replay buffer (if configured)
          manifest.json         steps and a SHA-256 per file, written last

A checkpoint directory is built under a temporary name and renamed when complete, so a
killed process leaves either the previous checkpoint or the new one, never a half-written
file; the manifest's checksums catch later truncation or tampering. Files and folders get the
user's umask (0666/0777 masked), like any other file the user writes.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..core.errors import AcoeError, check_creatable
from ..core.files import atomic_write_text, sha256, umask  # noqa: F401  (the run API names them too)
from ..core.locks import FileLock, holder
from ..core.paths import resolve
from ..core.threads import provenance
from ..core.version import __version__
from ..envs.factory import env_info
from .config import TrainConfig
from .kinds import kind_of

RUN_FILE = "run.json"
CONFIG_FILE = "config.yaml"
CURVE_FILE = "curve.csv"
STATS_FILE = "stats.csv"
CHECKPOINTS = "checkpoints"
MANIFEST = "manifest.json"
MODEL_FILE = "model.zip"
NORM_FILE = "vecnormalize.pkl"
BUFFER_FILE = "replay_buffer.pkl"
LOCK_FILE = "train.lock"
#: Distributions whose versions decide a run's numbers, recorded in run.json beside acoe's.
VERSIONED_PACKAGES = (
    "torch",
    "stable-baselines3",
    "sb3-contrib",
    "gymnasium",
    "mujoco",
    "ale-py",
    "highway-env",
    "numpy",
)
#: run.json keys every run has, with their types.
META_TYPES: dict[str, type] = {
    "uid": str,
    "env": str,
    "algo": str,
    "seed": int,
    "steps": int,
    "steps_done": int,
    "status": str,
}


def package_versions() -> dict[str, str | None]:
    """{"acoe": ..., "python": ..., package: version or None when not installed}."""
    out: dict[str, str | None] = {"acoe": __version__, "python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_revision() -> str:
    """The git revision of the acoe source tree (``+dirty`` when modified), or ``unknown``."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--", "."], capture_output=True, text=True, timeout=5
        ).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def default_run_name(cfg: TrainConfig) -> str:
    """``ENV_ALGO_sSEED_YYYYmmdd-HHMMSS_HASH``; HASH (6 hex digits) is of the resolved config, so
    runs of different configs started in the same second differ (`RunDir.create` with
    ``unique=True`` adds ``-2``, ``-3``, ... for identical ones)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    digest = hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:6]
    return f"{cfg.env.replace('/', '-')}_{cfg.algo}_s{cfg.seed}_{stamp}_{digest}"


def check_new_run_dir(path: str | Path) -> None:
    """Refuse (one line) a path a new run cannot be created in: a file, a folder that is not
    empty, or a place this user cannot write. Touches nothing."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise AcoeError(f"output directory {path} is a file; choose another --out")
        if any(path.iterdir()):
            kind = "an acoe run" if (path / RUN_FILE).exists() else "not empty"
            raise AcoeError(
                f"output directory {path} exists and is {kind}; choose another --out or resume it with --resume"
            )
        if not os.access(path, os.W_OK | os.X_OK):
            raise AcoeError(f"output directory {path} is not writable")
    else:
        check_creatable(path, "output directory")


def _claim(path: Path, meta: dict[str, Any]) -> bool:
    """Write run.json into `path` only if it has none (O_EXCL): False when another process got there first."""
    try:
        fd = os.open(path / RUN_FILE, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as fh:
        fh.write(json.dumps(meta, indent=2) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return True


@dataclass
class Checkpoint:
    """A verified checkpoint directory."""

    path: Path
    steps: int

    @property
    def model(self) -> Path:
        return self.path / MODEL_FILE

    @property
    def normalizer(self) -> Path | None:
        p = self.path / NORM_FILE
        return p if p.exists() else None

    @property
    def replay_buffer(self) -> Path | None:
        p = self.path / BUFFER_FILE
        return p if p.exists() else None


class RunDir:
    """One run's directory. Create with `RunDir.create`, open an existing one with `RunDir.open`."""

    def __init__(self, path: Path, meta: dict[str, Any], config: TrainConfig):
        self.path = Path(path)
        self.meta = meta
        self.config = config

    # -- creation and opening ------------------------------------------------------------
    @classmethod
    def create(cls, path: Path, cfg: TrainConfig, unique: bool = False) -> RunDir:
        """A new run directory at `path` (must be new or empty). With `unique`, a taken `path`
        is not an error: the first free ``path-2``, ``path-3``, ... is used instead."""
        path = Path(path)
        if not unique:
            check_new_run_dir(path)
        else:
            check_creatable(path, "output directory")
        for n in range(1, 10_000):
            target = path if n == 1 else path.with_name(f"{path.name}-{n}")
            if unique and target.exists():
                continue
            made = not target.exists()
            (target / CHECKPOINTS).mkdir(parents=True, exist_ok=True)
            meta = cls._new_meta(target, cfg)
            if _claim(target, meta):
                break
            if not unique:
                raise AcoeError(
                    f"output directory {target} exists and is an acoe run; "
                    "choose another --out or resume it with --resume"
                )
        else:
            raise AcoeError(f"no free run directory name next to {path}")
        try:
            run = cls(target, meta, cfg)
            atomic_write_text(target / CONFIG_FILE, yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        except BaseException:
            if made:
                shutil.rmtree(target, ignore_errors=True)
            raise
        return run

    @staticmethod
    def _new_meta(path: Path, cfg: TrainConfig) -> dict[str, Any]:
        now = time.time()
        return {
            "uid": uuid.uuid4().hex,
            "name": path.name,
            "env": cfg.env,
            "family": env_info(cfg.env).family,
            "algo": cfg.algo,
            "seed": cfg.seed,
            "steps": cfg.steps,
            "steps_done": 0,
            "status": "created",
            "package_version": __version__,
            "git_revision": git_revision(),
            "versions": package_versions(),
            "provenance": provenance(),
            "created_at": now,
            "updated_at": now,
        }

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """Open and validate a run directory (metadata and config agree); one-line errors."""
        path = Path(path)
        if not path.is_dir():
            raise AcoeError(f"run directory not found: {path}")
        if not (path / RUN_FILE).is_file():
            raise AcoeError(f"{path} is not an acoe run directory (no {RUN_FILE})")
        try:
            meta = json.loads((path / RUN_FILE).read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise AcoeError(f"{path / RUN_FILE} is corrupt (not valid JSON)") from None
        except OSError as exc:
            raise AcoeError(f"{path / RUN_FILE} cannot be read: {exc.strerror}") from None
        if not isinstance(meta, dict):
            raise AcoeError(f"{path / RUN_FILE} is corrupt (holds {json.dumps(meta)[:40]}, not a JSON object)")
        for key, tp in META_TYPES.items():
            if key not in meta:
                raise AcoeError(f"{path / RUN_FILE} is incomplete (no '{key}')")
            if not isinstance(meta[key], tp) or isinstance(meta[key], bool):
                kind = "an integer" if tp is int else "a string"
                raise AcoeError(
                    f"{path / RUN_FILE} is corrupt: '{key}' must be {kind}, got {json.dumps(meta[key])[:40]}"
                )
        if not 0 <= meta["steps_done"]:
            raise AcoeError(f"{path / RUN_FILE} is corrupt: 'steps_done' is negative ({meta['steps_done']})")
        if not (path / CONFIG_FILE).is_file():
            raise AcoeError(f"run {path} is incomplete (no {CONFIG_FILE})")
        try:
            data = yaml.safe_load((path / CONFIG_FILE).read_text())
        except yaml.YAMLError:
            raise AcoeError(f"{path / CONFIG_FILE} is corrupt (not valid YAML)") from None
        if not isinstance(data, dict):
            raise AcoeError(f"{path / CONFIG_FILE} is corrupt (not a mapping)")
        cfg = kind_of(str(data.get("algo", ""))).config_from_dict(data, str(path / CONFIG_FILE))
        if cfg.env != meta["env"]:
            raise AcoeError(
                f"run {path} is inconsistent: {CONFIG_FILE} is for env '{cfg.env}' but {RUN_FILE} says '{meta['env']}'"
            )
        if cfg.algo != meta["algo"]:
            raise AcoeError(
                f"run {path} is inconsistent: {CONFIG_FILE} is for algo '{cfg.algo}' "
                f"but {RUN_FILE} says '{meta['algo']}'"
            )
        return cls(path, meta, cfg)

    # -- metadata -----------------------------------------------------------------------
    @property
    def uid(self) -> str:
        return self.meta["uid"]

    @property
    def finished(self) -> bool:
        return self.meta["status"] == "finished"

    def save_meta(self, **updates: Any) -> None:
        self.meta.update(updates)
        self.meta["updated_at"] = time.time()
        atomic_write_text(self.path / RUN_FILE, json.dumps(self.meta, indent=2) + "\n")

    def resolve(self, value: str | Path) -> Path:
        """A path run.json names (stored relative to this run's directory; see `acoe.core.paths`)."""
        return resolve(value, self.path, search_up=True)

    @property
    def wrapped_from(self) -> Path | None:
        """The directory of the run this decision-time run wraps (None if it wraps none)."""
        value = self.meta.get("wrapped_from")
        return self.resolve(value) if value else None

    @property
    def tensorboard_dir(self) -> Path:
        return self.path / "tb"

    @property
    def curve_path(self) -> Path:
        return self.path / CURVE_FILE

    @property
    def stats_path(self) -> Path:
        """Per-update C-ACoE statistics (δ_R, δ̂, belief ESS/n, losses), one row per update."""
        return self.path / STATS_FILE

    # -- checkpoints --------------------------------------------------------------------
    def checkpoint_dirs(self) -> list[Path]:
        root = self.path / CHECKPOINTS
        if not root.is_dir():
            return []
        return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("step-"))

    def save_checkpoint(
        self, model, steps: int, normalizer=None, save_replay_buffer: bool = False, keep: int = 2
    ) -> Checkpoint:
        """Write model (+ normalization stats, + replay buffer) as one atomic checkpoint."""
        root = self.path / CHECKPOINTS
        root.mkdir(exist_ok=True)
        final = root / f"step-{steps:012d}"
        tmp = Path(tempfile.mkdtemp(dir=root, prefix=".tmp-"))
        try:
            os.chmod(tmp, 0o777 & ~umask())
            model.save(tmp / MODEL_FILE)
            if normalizer is not None:
                normalizer.save(tmp / NORM_FILE)
            if save_replay_buffer and hasattr(model, "save_replay_buffer"):
                model.save_replay_buffer(tmp / BUFFER_FILE)
            files = {p.name: sha256(p) for p in sorted(tmp.iterdir())}
            manifest = {"steps": steps, "files": files, "created_at": time.time()}
            atomic_write_text(tmp / MANIFEST, json.dumps(manifest, indent=2) + "\n")
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        for old in self.checkpoint_dirs()[:-keep]:
            shutil.rmtree(old, ignore_errors=True)
        write_checkpoint_ignore(root, self.checkpoint_dirs()[-1].name)
        return Checkpoint(final, steps)

    def latest_checkpoint(self) -> Checkpoint:
        """The newest checkpoint, verified against its manifest; one-line errors otherwise."""
        dirs = self.checkpoint_dirs()
        if not dirs:
            raise AcoeError(f"run {self.path} is incomplete: it has no checkpoint yet")
        path = dirs[-1]
        return verify_checkpoint(path)

    def checkpoint_steps(self) -> list[int]:
        """The env steps of the checkpoints this run keeps, oldest first (unverified)."""
        out = []
        for d in self.checkpoint_dirs():
            try:
                out.append(int(d.name.removeprefix("step-")))
            except ValueError:
                continue
        return out

    def checkpoint_at(self, steps: int) -> Checkpoint:
        """The checkpoint written at `steps` env steps, verified; one-line error naming the kept
        steps where there is none."""
        path = self.path / CHECKPOINTS / f"step-{int(steps):012d}"
        if not path.is_dir():
            kept = self.checkpoint_steps()
            raise AcoeError(
                f"run {self.path} has no checkpoint at step {steps} (it keeps "
                + (", ".join(f"{k:,}" for k in kept) if kept else "none")
                + ")"
            )
        return verify_checkpoint(path)

    def check_not_training(self) -> None:
        """Refuse (one line) while another process trains this run (holds `train.lock`)."""
        who = holder(self.path / LOCK_FILE)
        if who is not None:
            raise AcoeError(f"run {self.path} is being trained by {who}; wait for it or stop it first")

    @contextmanager
    def training_lock(self):
        """Hold `train.lock` while this process trains the run, so that a second
        `acoe train --resume` or grid cell on the same run is refused instead of writing over it."""
        lock = FileLock(self.path / LOCK_FILE)
        if not lock.acquire():
            self.check_not_training()
            raise AcoeError(f"run {self.path} is being trained by another process")
        try:
            yield
        finally:
            lock.release()

    def remove_stale_tmp(self) -> None:
        root = self.path / CHECKPOINTS
        for p in root.glob(".tmp-*"):
            shutil.rmtree(p, ignore_errors=True)


CHECKPOINT_IGNORE = ".gitignore"


def write_checkpoint_ignore(root: Path, newest: str) -> None:
    """Write `root`/.gitignore (`root` a run's checkpoints folder) so that git tracks only the
    checkpoint `newest` (and this file): a run committed with its results carries its last
    checkpoint, optimizer state included, while the older ones stay on this disk, untracked."""
    text = (
        "# only the newest checkpoint is version-controlled; older ones stay local\n"
        f"/*\n!/{CHECKPOINT_IGNORE}\n!/{newest}/\n"
    )
    f = root / CHECKPOINT_IGNORE
    if not f.is_file() or f.read_text() != text:
        atomic_write_text(f, text)


def verify_checkpoint(path: Path) -> Checkpoint:
    mf = path / MANIFEST
    if not mf.is_file():
        raise AcoeError(f"checkpoint {path} is incomplete (no {MANIFEST})")
    try:
        manifest = json.loads(mf.read_text())
        files = manifest["files"]
        steps = int(manifest["steps"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        raise AcoeError(f"checkpoint {path} is corrupt ({MANIFEST} unreadable)") from None
    if MODEL_FILE not in files:
        raise AcoeError(f"checkpoint {path} is incomplete (no {MODEL_FILE} in manifest)")
    for name, digest in files.items():
        f = path / name
        if not f.is_file():
            raise AcoeError(f"checkpoint {path} is incomplete: {name} is missing")
        if sha256(f) != digest:
            raise AcoeError(f"checkpoint {path} is corrupt: {name} does not match its checksum (truncated or modified)")
    return Checkpoint(path, steps)
