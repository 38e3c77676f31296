"""BCL's bootstrapped opportunistic curriculum over ε (Wu & Vorobeychik, ICML 2022): one run that
owns its phase runs.

Phase i (1..P) trains at ε_i = ε·i/P: `bcl_runs` runs of the inner method (`bcl_inner`: RADIAL-DQN,
or BCL-AT's RI-FGSM adversarial training, `at-dqn`), each for
the run's `steps`, with ε ramping from ε_{i−1} to ε_i on RADIAL's schedule. Phase 1 starts from a
fresh network; phase i > 1 starts every run from the best run of the phase before
(**bootstrapping**: warm-started weights, a fresh replay buffer and optimizer). The best run of a
phase is the one with the highest mean return under the selection attack (`bcl_attack`, PGD) at
ε_i over `bcl_episodes` held-out episodes (evaluation seed 10,000 + i), ties to the lower run index.

**Opportunistic** (``bcl_skip=opportunistic``): the phase's best is also scored at each later
ε_j; the curriculum jumps to the largest j whose attacked return is at least `bcl_tolerance` times
the return at ε_i (phases in between are skipped; reaching ε_P ends the curriculum). ``none``
runs every phase (the conservative curriculum).

Layout: the run's own directory holds ``curriculum.json`` (phases, each run's path and score, the
best, the skips: rewritten atomically after every step) and ``phases/p{i}-r{j}/``, ordinary run
directories of the inner method. When the curriculum ends, the final best's weights become the
run's own checkpoint, so the run loads, evaluates, attacks and certifies like any other. A killed
curriculum resumes where it stopped: finished phase runs and their scores are kept, an unfinished
one resumes from its own last checkpoint.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from ..core.errors import AcoeError
from .rundir import RunDir, atomic_write_text, check_new_run_dir, default_run_name, package_versions

STATE = "curriculum.json"
#: evaluation seed of phase i's selection episodes: 10,000 + i (never the test episodes' seed 0)
SELECT_SEED = 10_000


def phase_eps(eps: float, phases: int) -> list[float]:
    """ε_i = ε·i/P for i = 1..P (index 0 of the result is phase 1)."""
    return [eps * i / phases for i in range(1, phases + 1)]


def next_phase(scores_at: dict[int, float], here: int, last: int, tolerance: float) -> int:
    """The phase after `here` (1-based): the largest j > here whose attacked return
    `scores_at[j]` is at least `tolerance`·`scores_at[here]`, else here + 1 (capped at last + 1,
    which ends the curriculum). Returns are compared as given (higher is better); for negative
    returns the tolerance loosens the bar the other way (×1/tolerance)."""
    base = scores_at[here]
    bar = base * tolerance if base >= 0 else base / tolerance
    ok = [j for j in range(here + 1, last + 1) if j in scores_at and scores_at[j] >= bar]
    if ok and max(ok) == last:
        return last + 1
    return max(ok) if ok else here + 1


def inner_config(cfg, eps_from: float, eps_to: float, seed: int):
    """The inner method's config of one phase run: the curriculum's settings that the inner
    method has, its ε ramp from `eps_from` to `eps_to`, and its own seed."""
    from ..algorithms import get_algo
    from .config import build_config

    inner = cfg.hp.inner_method()  # the method says which runs its phases are
    spec = get_algo(inner)
    own = set(spec.params.__dataclass_fields__)
    data = {k: v for k, v in cfg.to_dict().items() if k in own or k not in cfg.hp.__dataclass_fields__}
    data.pop("env")
    data.pop("algo")
    data.update(radial_eps=eps_to, radial_eps_start=eps_from, seed=seed)
    return build_config(cfg.env, inner, spec.params, data, "bcl phase")


def _score(path: Path, attack: str, eps: float, units: str, episodes: int, seed: int) -> float:
    from ..attacks import make_attack
    from .agent import load

    agent = load(path, device="cpu")
    if eps <= 0 or attack == "none":
        return agent.evaluate(episodes, seed).mean
    a = make_attack(attack, agent.threat(eps, units), seed=seed)
    return agent.evaluate(episodes, seed, attack=a).mean


class Curriculum:
    """The state of one curriculum run (see the module docstring)."""

    def __init__(self, run: RunDir):
        self.run = run
        self.cfg = run.config
        h = self.cfg.hp
        self.eps = phase_eps(h.bcl_eps, h.bcl_phases)
        path = run.path / STATE
        if path.is_file():
            try:
                self.state = json.loads(path.read_text())
            except json.JSONDecodeError:
                raise AcoeError(f"{path} is corrupt (not valid JSON)") from None
        else:
            self.state = {"eps": self.eps, "phase": 1, "phases": {}, "skips": [], "done": False}

    def save(self) -> None:
        atomic_write_text(self.run.path / STATE, json.dumps(self.state, indent=2) + "\n")

    def phase_state(self, i: int) -> dict[str, Any]:
        return self.state["phases"].setdefault(
            str(i), {"eps": self.eps[i - 1], "runs": {}, "best": None, "start_from": None}
        )

    def run_path(self, i: int, j: int) -> Path:
        return self.run.path / "phases" / f"p{i}-r{j}"

    def steps_done(self) -> int:
        return sum(len(p["runs"]) for p in self.state["phases"].values()) * self.cfg.steps

    # -- one phase run --------------------------------------------------------------------------
    def train_one(self, i: int, j: int, progress: bool) -> None:
        from . import training

        h = self.cfg.hp
        ps = self.phase_state(i)
        path = self.run_path(i, j)
        if str(j) in ps["runs"]:
            return
        if path.is_dir() and (path / "run.json").is_file():
            sub = RunDir.open(path)
            if not sub.finished and sub.checkpoint_dirs():
                training.resume(path, progress=progress)
            elif not sub.finished:  # killed before its first checkpoint: start it again (warm start included)
                shutil.rmtree(path)
        elif path.exists():
            shutil.rmtree(path)  # a directory without run.json holds nothing to keep
        if not (path / "run.json").is_file():
            seed = (self.cfg.seed + 7919 * (i * h.bcl_runs + j)) % (2**32 - 1)
            prev = self.eps[i - 2] if i > 1 else 0.0
            cfg = inner_config(self.cfg, prev, self.eps[i - 1], seed)
            path.parent.mkdir(parents=True, exist_ok=True)
            start = ps["start_from"]
            if start is None:
                training.train(cfg, path, progress=progress)
            else:
                _train_warm(cfg, path, self.run.path / start, progress)
        score = _score(path, h.bcl_attack, self.eps[i - 1], h.radial_eps_units, h.bcl_episodes, SELECT_SEED + i)
        ps["runs"][str(j)] = {"path": str(path.relative_to(self.run.path)), "score": score}
        self.save()
        self.run.save_meta(status="running", steps_done=self.steps_done())

    # -- the whole curriculum ---------------------------------------------------------------------
    def advance(self, progress: bool, on_checkpoint=None) -> None:
        h = self.cfg.hp
        last = h.bcl_phases
        while not self.state["done"]:
            i = self.state["phase"]
            ps = self.phase_state(i)
            if ps["start_from"] is None and i > 1:
                ps["start_from"] = self._best_path_before(i)  # relative to the run directory
                self.save()
            for j in range(h.bcl_runs):
                self.train_one(i, j, progress)
                if on_checkpoint is not None:
                    on_checkpoint(self.run)
            runs = ps["runs"]
            best = max(range(h.bcl_runs), key=lambda j: (runs[str(j)]["score"], -j))
            ps["best"] = best
            nxt = i + 1
            if h.bcl_skip == "opportunistic" and i < last:
                path = self.run.path / runs[str(best)]["path"]
                at = {i: runs[str(best)]["score"]}
                at.update(
                    {
                        k: _score(
                            path, h.bcl_attack, self.eps[k - 1], h.radial_eps_units, h.bcl_episodes, SELECT_SEED + i
                        )
                        for k in range(i + 1, last + 1)
                    }
                )
                ps["scores_ahead"] = {str(k): v for k, v in at.items()}
                nxt = next_phase(at, i, last, h.bcl_tolerance)
                if nxt > i + 1:
                    self.state["skips"].append({"from": i, "to": min(nxt, last), "ended": nxt > last})
            self.state["phase"] = nxt
            self.state["done"] = nxt > last
            self.save()
        self.finish()

    def _best_path_before(self, i: int) -> str:
        """The best run of the latest phase trained before phase i."""
        done = [int(k) for k, p in self.state["phases"].items() if p["best"] is not None and int(k) < i]
        p = self.state["phases"][str(max(done))]
        return p["runs"][str(p["best"])]["path"]

    def final_path(self) -> Path:
        return self.run.path / self._best_path_before(self.cfg.hp.bcl_phases + 1)

    def finish(self) -> None:
        """The final best's weights as this run's checkpoint; the run is marked finished."""
        from ..algorithms import get_algo
        from .training import load_for_training

        if self.run.finished:
            return
        src = RunDir.open(self.final_path())
        trained = load_for_training(src.config, src.latest_checkpoint())
        venv = trained.get_env()
        model = get_algo(self.cfg.algo).build(self.cfg, venv, self.cfg.device, None)
        model.policy.load_state_dict(trained.policy.state_dict())
        model.num_timesteps = int(trained.num_timesteps)
        self.run.save_checkpoint(
            model, self.cfg.steps, normalizer=model.get_vec_normalize_env(), keep=self.cfg.keep_checkpoints
        )
        if src.curve_path.exists():
            atomic_write_text(self.run.curve_path, src.curve_path.read_text())
        venv.close()
        self.run.save_meta(
            status="finished",
            steps_done=self.cfg.steps,
            versions=package_versions(),
            final_phase_run=str(self.final_path().relative_to(self.run.path)),
        )


def _train_warm(cfg, path: Path, start: Path, progress: bool) -> None:
    """Train the phase run `cfg` into `path` from the weights of the finished run `start`."""
    from ..algorithms import get_algo
    from . import training

    check_new_run_dir(path)
    src = RunDir.open(start)
    trained = training.load_for_training(src.config, src.latest_checkpoint())
    venv = training.prepare(cfg)
    model = get_algo(cfg.algo).build(cfg, venv, cfg.device, None)
    model.policy.load_state_dict(trained.policy.state_dict())
    trained.get_env().close()
    run = RunDir.create(path, cfg)
    run.save_meta(warm_start=start.name)
    model.tensorboard_log = str(run.tensorboard_dir)
    with run.training_lock():
        training._learn(run, model, progress, None)


def train(cfg, out=None, progress: bool = True, on_checkpoint=None):
    """A new curriculum run of `cfg` into `out` (see the module docstring)."""
    from .agent import load
    from .training import TrainResult, prepare

    prepare(cfg).close()  # every check on the env and the action space before anything is written
    inner_config(cfg, 0.0, cfg.hp.bcl_eps, cfg.seed)  # and on the inner method's settings
    run = (
        RunDir.create(Path("runs") / default_run_name(cfg), cfg, unique=True)
        if out is None
        else RunDir.create(Path(out), cfg)
    )
    return _drive(run, progress, on_checkpoint, load, TrainResult)


def resume(path, progress: bool = True, device: str | None = None, on_checkpoint=None):
    """Continue a killed curriculum where it stopped (finished phase runs are kept)."""
    from .agent import load
    from .training import TrainResult

    run = RunDir.open(path)
    if run.finished:
        raise AcoeError(f"run {run.path} is already finished; nothing to resume")
    return _drive(run, progress, on_checkpoint, load, TrainResult)


def _drive(run: RunDir, progress: bool, on_checkpoint, load, TrainResult):
    t0 = time.time()
    with run.training_lock():
        run.save_meta(status="running", versions=package_versions())
        if on_checkpoint is not None:
            on_checkpoint(run)
        cur = Curriculum(run)
        from .training import TrainingInterrupted

        try:
            cur.advance(progress, on_checkpoint)
        except (KeyboardInterrupt, TrainingInterrupted):  # Ctrl-C here or inside a phase run
            run.save_meta(status="interrupted")
            if on_checkpoint is not None:
                on_checkpoint(run)
            raise TrainingInterrupted(
                f"interrupted; finished phase runs are kept — continue with: acoe train --resume {run.path}"
            ) from None
        except BaseException:
            run.save_meta(status="failed")
            raise
    if on_checkpoint is not None:
        on_checkpoint(run)
    return TrainResult(run=run, agent=load(run.path, device=run.config.device), wall_time=time.time() - t0)
