"""Units of work of a grid: a training run, a learned adversary's training, an attacked evaluation.

A cell is a plain dict (so it travels to a process pool or a Ray worker) with a content key:
the same spec always yields the same cells, so a rerun finds what is done. `execute` runs one
cell and records it in the results database — the evaluation rows and the cell's ``done`` mark
in one transaction, so a killed or retried cell never leaves duplicate rows.
"""

from __future__ import annotations

import functools
import hashlib
import json
import re
import shutil
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..attacks.base import spec_version
from ..core.errors import AcoeError, suggest
from ..core.locks import FileLock, holder
from ..core.threads import provenance
from .spec import GridSpec, adapts

#: settings that change how a run is executed, not what it computes (left out of cell keys)
RUN_ONLY_KEYS = ("device", "vec_env")


def _key(kind: str, content: dict[str, Any]) -> str:
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]
    return f"{kind}-{digest}"


@functools.cache
def preset_revision(algo: str, env: str) -> dict[str, int]:
    """What a training cell's key holds of its preset: ``{"preset_version": v}`` where the
    training preset of (`algo`, `env`) is at version v ≥ 2, else ``{}``. A preset whose values
    change (e.g. `wocar-ppo-mujoco` version 2, ε_w 0.01) gives its runs new keys, so the runs of
    the older values are not taken as done, and every cell of a version 0 or 1 preset keeps its key."""
    from ..runs.config import load_preset

    version = load_preset(algo, env)[1]
    return {"preset_version": version} if version >= 2 else {}


def slug(text: str) -> str:
    """A file-name-safe lower-case form: runs of other characters become one dash."""
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower()


def attack_specs(spec: GridSpec) -> list[str]:
    """Every attack spec a grid evaluates: its `attacks`, then one per learned adversary (and level)."""
    out = list(spec.attacks)
    for a in spec.adversaries:
        out += [a.kind] if not a.levels else [f"{a.kind}:level={k}" for k in a.levels]
    return list(dict.fromkeys(out))


@functools.lru_cache(maxsize=256)
def _train_config(env: str, algo: str, overrides: str, steps: int):
    from ..runs.config import resolve_config

    return resolve_config(env, algo, overrides=json.loads(overrides), extra={"steps": steps})


def train_config(cell: dict[str, Any]):
    """The resolved `TrainConfig` of a training cell (cached: a grid's seeds share it)."""
    return _train_config(cell["env"], cell["algo"], json.dumps(cell["set"], sort_keys=True), int(cell["steps"]))


def total_steps(cell: dict[str, Any]) -> int:
    """Env steps a training cell trains in all: its method's for the cell's steps (a BCL cell:
    every phase run, `env_steps`)."""
    if not cell["steps"]:
        return 0
    cfg = train_config(cell)
    return int(getattr(cfg.hp, "env_steps", lambda steps: steps)(cfg.steps))


def steps_to_go(cell: dict[str, Any]) -> int:
    """Env steps a training or adversary cell has still to train: at most its method's for the
    cell's steps (a BCL cell: every phase run), less what its run directory has done (0 for a wrap
    or an existing run; an adversary's training has no checkpoints: all of its steps)."""
    from ..runs.rundir import RunDir

    if cell["kind"] == "adversary" or not cell["steps"]:
        return int(cell["steps"])
    total = total_steps(cell)
    try:
        done = RunDir.open(cell["path"]).meta["steps_done"]
    except AcoeError:
        done = 0  # not started, or unreadable: its cell starts over
    return max(total - done, 0)


def build_cells(spec: GridSpec, out_root: str | Path) -> list[dict[str, Any]]:
    """Every cell of `spec`, in dependency order: training, then adversaries, then evaluations
    and certifications (a grid without `certify` has none)."""
    root = Path(out_root) / slug(spec.name)
    train: list[dict[str, Any]] = []
    adv: list[dict[str, Any]] = []
    evals: list[dict[str, Any]] = []
    certs: list[dict[str, Any]] = []
    curves: list[dict[str, Any]] = []
    trained: dict[tuple[str, str, int], str] = {}  # (env, method, seed) → its training cell's key
    for env in spec.envs:
        for m in spec.methods:
            if m.missing:
                continue
            existing = (m.runs or {}).get(env, []) if m.runs is not None else None
            for seed in spec.seeds[: len(existing)] if existing is not None else spec.seeds:
                if m.source is not None:  # a decision-time wrap of another row's run: trains nothing
                    source = trained[(env, m.source, seed)]
                    content: dict[str, Any] = {
                        "env": env,
                        "algo": m.algo,
                        "seed": seed,
                        "from": source,
                        "set": spec.overrides_for(env, m),
                        **preset_revision(m.algo, env),
                    }
                    key = _key("train", content)
                    run_dir = root / f"{slug(env)}_{slug(m.name)}_s{seed}_{key[-6:]}"
                    tc = {
                        "key": key,
                        "kind": "train",
                        "grid": spec.name,
                        "method": m.name,
                        **content,
                        "steps": 0,
                        "wrap": source,
                        "from_method": m.source,
                        "path": str(run_dir),
                    }
                elif existing is not None:  # an existing run stands for this seed: recorded, not trained
                    run_dir = Path(existing[spec.seeds.index(seed)])
                    key = _key("train", {"env": env, "run": str(run_dir)})
                    tc = {
                        "key": key,
                        "kind": "train",
                        "grid": spec.name,
                        "method": m.name,
                        "env": env,
                        "algo": m.algo,
                        "seed": seed,
                        "steps": 0,
                        "set": {},
                        "path": str(run_dir),
                        "existing": True,
                    }
                else:
                    content = {
                        "env": env,
                        "algo": m.algo,
                        "seed": seed,
                        "steps": spec.steps_for(env, m),
                        "set": spec.overrides_for(env, m),
                        **preset_revision(m.algo, env),
                    }
                    # how a run is stepped (device, vec_env) never changes its numbers: not in its key
                    key = _key(
                        "train", {**content, "set": {k: v for k, v in content["set"].items() if k not in RUN_ONLY_KEYS}}
                    )
                    run_dir = root / f"{slug(env)}_{slug(m.name)}_s{seed}_{key[-6:]}"
                    tc = {
                        "key": key,
                        "kind": "train",
                        "grid": spec.name,
                        "method": m.name,
                        **content,
                        "path": str(run_dir),
                    }
                if spec.stages:  # its env's stage starts after the earlier stages (not part of its key)
                    tc["stage"] = spec.stage_of(env)
                if m.name in spec.priority:  # the order its training starts in (not part of its key)
                    tc["order"] = [spec.seeds.index(seed), list(spec.envs).index(env), spec.priority.index(m.name)]
                if all(t["key"] != tc["key"] for t in train):  # rows that differ only in evaluation share it
                    train.append(tc)
                trained[(env, m.name, seed)] = key
                learned: list[tuple[str, str, list[float] | None]] = []
                for a in (a for a in spec.adversaries if a.attacks(m.name)):
                    ac_content = {
                        "train": key,
                        "adversary_kind": a.kind,
                        "steps": a.steps,
                        "eps": a.eps,
                        "seed": a.seed,
                    }
                    if a.training:  # only when given: the keys of default-trained adversaries stay as they were
                        ac_content["training"] = dict(sorted(a.training.items()))
                    akey = _key("adversary", ac_content)
                    adv.append(
                        {
                            "key": akey,
                            "kind": "adversary",
                            "grid": spec.name,
                            "method": m.name,
                            "env": env,
                            "run_seed": seed,
                            **ac_content,
                            "adversary": None,
                            "path": str(root / "adversaries" / f"{run_dir.name}_{a.kind}_{akey[-6:]}"),
                        }
                    )
                    for attack in [a.kind] if not a.levels else [f"{a.kind}:level={k}" for k in a.levels]:
                        learned.append((attack, akey, [a.eps] if a.eps is not None else None))
                # per ε units (a clean cell once: ε 0 has none); learned adversaries in their own (policy)
                targets: list[tuple[str, str | None, list[float] | None, str]] = [
                    (attack, None, spec.eps, u)
                    for j, u in enumerate(spec.eps_units)
                    for attack in spec.attacks
                    if j == 0 or attack.split(":", 1)[0] != "none"
                ] + [(*t, "policy") for t in learned]
                for attack, target_key, eps, units in targets:
                    ec = {
                        "train": key,
                        "attack": attack,
                        "eps": eps,
                        "episodes": spec.episodes,
                        "seed": spec.eval_seed,
                        "n_envs": spec.n_envs,
                        "eps_preset": spec.eps_preset,
                        "adversary": target_key,
                    }
                    if units != "policy" and attack.split(":", 1)[0] != "none":  # the default stays out of the key
                        ec["eps_units"] = units
                    if adapts(m.algo):  # its own test-time protocol: rounds (None: the run's setting)
                        ec["rounds"] = m.rounds
                    version = spec_version(attack)
                    if version is not None:  # only attacks changed since keys began: others keep theirs
                        ec["attack_version"] = version
                    evals.append(
                        {
                            "key": _key("eval", ec),
                            "kind": "eval",
                            "grid": spec.name,
                            "method": m.name,
                            "env": env,
                            "run_seed": seed,
                            **ec,
                        }
                    )
                for units in spec.eps_units if spec.certify else []:  # one cell per run and ε units
                    cc = {
                        "train": key,
                        "eps": list(spec.certify),
                        "eps_units": units,
                        "bound": spec.certify_bound,
                        "episodes": spec.episodes,
                        "seed": spec.eval_seed,
                    }
                    ckey = _key("certify", cc)
                    if any(c["key"] == ckey for c in certs):
                        continue  # rows that share a trained run (a Protected set) share its certificate
                    certs.append(
                        {
                            "key": ckey,
                            "kind": "certify",
                            "grid": spec.name,
                            "method": m.name,
                            "env": env,
                            "run_seed": seed,
                            "n_envs": spec.n_envs,
                            **cc,
                        }
                    )
                if spec.curve and m.source is None and all(c["train"] != key for c in curves):
                    vc = {"train": key, "episodes": spec.episodes, "seed": spec.eval_seed}
                    curves.append(
                        {
                            "key": _key("curve", vc),
                            "kind": "curve",
                            "grid": spec.name,
                            "method": m.name,
                            "env": env,
                            "run_seed": seed,
                            "n_envs": spec.n_envs,
                            "points": _curve_points(tc),
                            **vc,
                        }
                    )
    return train + adv + evals + certs + curves


def _curve_points(train_cell: dict[str, Any]) -> int:
    """How many checkpoints a finished run of `train_cell` keeps (an existing run: 1), the points
    of its curve cell's progress."""
    if not train_cell["steps"]:
        return 1
    cfg = train_config(train_cell)
    return max(1, min(cfg.keep_checkpoints, -(-cfg.steps // cfg.checkpoint_every)))


def registered(db, cells: list[dict[str, Any]]) -> dict[str, Any]:
    """The database rows of `cells` by key, and each cell that another grid registered first takes
    that grid's directory: grids share a cell through its content key (a PPO run of one table is
    the PPO run of the next), so a shared run trains, resumes and is read in one place."""
    rows = db.cells_by_key([c["key"] for c in cells])
    for c in cells:
        row = rows.get(c["key"])
        if row is not None and row["grid"] != c["grid"] and "path" in c:
            c["path"] = db.cell_spec(row).get("path", c["path"])
    return rows


def selection(
    spec: GridSpec, methods: list[str] | None = None, seeds: list[int] | None = None
) -> Callable[[dict[str, Any]], bool] | None:
    """A predicate keeping the cells of the named `methods` and training `seeds` (None: all), so
    that parts of one grid can run in different processes or machines on one database."""
    names = [m.name for m in spec.methods]
    for name in methods or []:
        if name not in names:
            raise AcoeError(
                f"--method: grid {spec.name} has no method '{name}'{suggest(name, names)} "
                f"(its methods: {', '.join(names)})"
            )
    for seed in seeds or []:
        if seed not in spec.seeds:
            raise AcoeError(
                f"--seed: grid {spec.name} has no seed {seed} (its seeds: "
                f"{', '.join(map(str, spec.seeds))}; --seeds N sets how many)"
            )
    if not methods and not seeds:
        return None
    keep_m, keep_s = set(methods or names), set(seeds or spec.seeds)
    # a kept row `from` another row's runs needs that row's training cells
    sources = {m.source for m in spec.methods if m.name in keep_m and m.source is not None}
    return lambda c: (
        (c["method"] in keep_m or (c["kind"] == "train" and c["method"] in sources))
        and c.get("run_seed", c.get("seed")) in keep_s
    )


def describe(cell: dict[str, Any]) -> str:
    """One line naming a cell for progress output."""
    seed = cell.get("seed") if cell["kind"] == "train" else cell.get("run_seed")
    if cell["kind"] == "train":
        what = (
            f"existing run {cell['path']}"
            if cell.get("existing")
            else f"wraps {cell['from_method']}'s run"
            if cell.get("wrap")
            else f"{cell['steps']:,} steps"
        )
    elif cell["kind"] == "adversary":
        what = f"{cell['adversary_kind']} adversary"
    elif cell["kind"] == "curve":
        what = f"clean curve, {cell['episodes']} episodes per checkpoint"
    elif cell["kind"] == "certify":
        what = f"{cell['bound']} ε {','.join(f'{e:g}' for e in cell['eps'])}" + (
            " (raw)" if cell["eps_units"] == "raw" else ""
        )
    else:
        what = (
            cell["attack"]
            + (f" ε {','.join(f'{e:g}' for e in cell['eps'])}" if cell.get("eps") else "")
            + (f" ({cell['eps_units']})" if cell.get("eps_units") else "")
        )
    return f"{cell['kind']:9s} {cell['env']} {cell['method']} s{seed}: {what}"


def train_lock_path(cell: dict[str, Any]) -> Path:
    """The lock file a training cell's process holds while it trains (beside its run folder)."""
    path = Path(cell["path"])
    return path.with_name(f".{path.name}.lock")


def execute(cell: dict[str, Any], db_path: str, threads: int | None = None) -> dict[str, Any]:
    """Run one cell and record it; returns {key, status, error, wall}. Never raises for a cell's
    own failure (its error is stored and returned), so one bad cell does not stop a grid. A
    training cell another process is running comes back ``busy``, with nothing recorded."""
    import torch

    from ..runs.store import ResultsDB

    if threads:
        torch.set_num_threads(threads)
    t0 = time.time()
    lock = None
    if cell["kind"] == "train" and not cell.get("existing"):  # one process per training cell
        lock = FileLock(train_lock_path(cell))
        if not lock.acquire():
            who = holder(lock.path) or "another process"
            return {"key": cell["key"], "status": "busy", "error": f"being trained by {who}", "wall": 0.0}
    try:
        with ResultsDB(db_path) as db:
            row = db.cell(cell["key"])
            if row is not None and row["status"] == "done":  # finished meanwhile by another process
                return {"key": cell["key"], "status": "done", "error": None, "wall": 0.0, "elsewhere": True}
            db.start_cell(cell["key"])
            try:
                {"train": _train, "adversary": _adversary, "eval": _evaluate, "certify": _certify, "curve": _curve}[
                    cell["kind"]
                ](cell, db)
                db.note_cell(cell["key"], provenance=provenance())
            except KeyboardInterrupt:
                db.fail_cell(cell["key"], "interrupted")
                raise
            except Exception as exc:  # record it and let the grid go on
                message = str(exc) if isinstance(exc, AcoeError) else f"{type(exc).__name__}: {exc}"
                db.fail_cell(
                    cell["key"],
                    message if isinstance(exc, AcoeError) else message + "\n" + traceback.format_exc(limit=6),
                )
                return {"key": cell["key"], "status": "failed", "error": message, "wall": time.time() - t0}
    finally:
        if lock is not None:
            lock.release()
    return {"key": cell["key"], "status": "done", "error": None, "wall": time.time() - t0}


def _train(cell: dict[str, Any], db) -> None:
    from ..runs.config import resolve_config
    from ..runs.rundir import RunDir
    from ..runs.training import resume, train

    def hook(run) -> None:
        db.upsert_run(run.meta, run.path, run.config.to_dict())

    path = Path(cell["path"])
    if cell.get("wrap"):  # a decision-time method around another cell's finished run
        from ..runs.training import wrap

        source = _dependency(db, cell["wrap"], "wrapped training")
        if (path / "run.json").is_file() and not (killed := RunDir.open(path)).finished:
            db.forget_run(killed.uid)
            shutil.rmtree(path)  # a wrap is written at once: an unfinished one is a killed write
        elif path.exists() and not (path / "run.json").is_file():
            shutil.rmtree(path)
        if not (path / "run.json").is_file():
            wrap(source["path"], cell["algo"], cell["set"], out=path, on_checkpoint=hook)
        run = RunDir.open(path)
        hook(run)
        db.finish_cell(cell["key"], run_uid=run.uid, result={"path": str(path), "steps": run.meta["steps_done"]})
        return
    if cell.get("existing"):  # a run made elsewhere (acoe import, another grid): record it as it is
        run = RunDir.open(path)
        if not run.finished:
            raise AcoeError(f"run {path} is not finished")
        hook(run)
        db.finish_cell(cell["key"], run_uid=run.uid, result={"path": str(path), "steps": run.meta["steps_done"]})
        return
    if (path / "run.json").is_file():
        run = RunDir.open(path)
        run.check_not_training()  # another grid process may hold it: touch nothing
        if not run.finished:
            from ..algorithms import get_algo

            if get_algo(run.config.algo).driver is not None:  # a curriculum keeps its finished phase runs
                resume(path, progress=False, on_checkpoint=hook)
            else:
                try:
                    run.latest_checkpoint()
                except AcoeError:  # killed before its first checkpoint: start it again
                    db.forget_run(run.uid)  # the new run gets a new uid: no stale row stays
                    shutil.rmtree(path)
                else:
                    resume(path, progress=False, on_checkpoint=hook)
    elif path.exists():
        shutil.rmtree(path)  # a directory without run.json holds nothing to keep
    if not (path / "run.json").is_file():
        cfg = resolve_config(
            cell["env"], cell["algo"], overrides=cell["set"], extra={"steps": cell["steps"], "seed": cell["seed"]}
        )
        train(cfg, path, progress=False, on_checkpoint=hook)
    run = RunDir.open(path)
    hook(run)
    db.finish_cell(cell["key"], run_uid=run.uid, result={"path": str(path), "steps": run.meta["steps_done"]})


def _dependency(db, key: str, what: str) -> dict[str, Any]:
    """The result of the done cell `key`, its ``path`` resolved against the results folder."""
    row = db.cell(key)
    if row is None or row["status"] != "done":
        raise AcoeError(f"its {what} cell {key} is not done ({row['status'] if row else 'missing'})")
    return db.cell_result(row)


def _adversary(cell: dict[str, Any], db) -> None:
    from ..attacks.learned import train_adversary
    from ..evaluation.suite import default_eps
    from ..runs.agent import load

    victim = _dependency(db, cell["train"], "training")
    agent = load(victim["path"])
    assert agent.run is not None  # loaded from a run folder
    eps = cell["eps"] if cell["eps"] is not None else default_eps("mad", agent.env_id)
    out = Path(cell["path"])
    if out.exists():
        shutil.rmtree(out)  # adversary training has no checkpoints to resume from
    train_adversary(
        agent,
        cell["adversary_kind"],
        cell["steps"],
        out,
        eps=eps,
        seed=cell["seed"],
        progress=False,
        training=cell.get("training"),
    )
    db.finish_cell(cell["key"], run_uid=agent.run.uid, result={"path": str(out), "eps": eps})


def _stored(db, run_uid: str, cell: dict[str, Any]):
    """`run_suite`'s `reuse` for a `worst` cell: the episodes its members' finished cells stored
    for the same run, settings, seed and episode count (the same episodes the cell would play:
    evaluation is deterministic), so the grid plays each member once."""
    from ..envs.episodes import EvalResult

    def reuse(name: str, params: dict[str, Any], eps: float, units: str) -> EvalResult | None:
        found = db.finished_evaluation(run_uid, name, params, eps, units, cell["seed"], cell["episodes"])
        return None if found is None else _stored_result(db, found)

    return reuse


def _stored_result(db, evaluation_id: int):
    """The stored episodes of evaluation `evaluation_id` as an `EvalResult`."""
    from ..envs.episodes import Episode, EvalResult

    rows = db.episodes(evaluation_id)
    return EvalResult([Episode(float(r["return"]), int(r["length"]), json.loads(r["extras"] or "{}")) for r in rows])


def _stored_adaptation(db, run_uid: str, cell: dict[str, Any]):
    """`adapted_suite`'s `reuse` for a `worst` cell of a policy set: each member's adaptation as
    its own finished cell stored it (same run, attack, ε, units, seed, episodes and rounds: the
    adaptation is deterministic), with its params."""

    def reuse(name: str, params: dict[str, Any], eps: float, units: str, rounds: int):
        found = db.finished_adaptation(run_uid, name, params, eps, units, cell["seed"], cell["episodes"], rounds)
        return None if found is None else (_stored_result(db, found[0]), found[1])

    return reuse


def _evaluate(cell: dict[str, Any], db) -> None:
    from ..evaluation.suite import run_suite
    from ..runs.agent import load

    victim = _dependency(db, cell["train"], "training")
    agent = load(victim["path"])
    assert agent.run is not None  # loaded from a run folder
    spec, eps = cell["attack"], cell["eps"]
    if cell.get("adversary"):
        from ..attacks.base import parse_spec

        adv = _dependency(db, cell["adversary"], "adversary")
        name, params = parse_spec(cell["attack"])
        params["path"] = adv["path"]
        spec, eps = name + ":" + ",".join(f"{k}={v}" for k, v in params.items()), [adv["eps"]]
    if "rounds" in cell:  # the method's own test-time protocol (Protected: EXP3 rounds first)
        from ..evaluation.suite import own_evaluator

        entries = own_evaluator(agent)(
            agent,
            [spec],
            eps,
            cell["episodes"],
            cell["rounds"],  # None: the run's own setting
            reuse=_stored_adaptation(db, agent.run.uid, cell) if spec.split(":", 1)[0] == "worst" else None,
            seed=cell["seed"],
            n_envs=cell["n_envs"],
            eps_preset=cell["eps_preset"],
            eps_units=cell.get("eps_units", "policy"),
        )
    else:
        entries = run_suite(
            agent,
            [spec],
            eps,
            cell["episodes"],
            seed=cell["seed"],
            n_envs=cell["n_envs"],
            eps_preset=cell["eps_preset"],
            eps_units=cell.get("eps_units", "policy"),
            reuse=_stored(db, agent.run.uid, cell) if spec.split(":", 1)[0] == "worst" else None,
        )
    db.upsert_run(agent.run.meta, agent.run.path, agent.config.to_dict())
    own = cell["attack"].split(":", 1)[0]  # a `worst` cell keeps its own rows; its episodes name the members'
    rows = [
        {
            "run_uid": agent.run.uid,
            "episodes": e.result.episodes,
            "seed": cell["seed"],
            "attack": e.attack,
            "attack_params": e.params,
            "eps": e.eps,
            "eps_units": e.eps_units,
            "norm": e.norm,
        }
        for e in entries
        if e.attack == own
    ]
    db.finish_cell(
        cell["key"],
        run_uid=agent.run.uid,
        evaluations=rows,
        result={"means": {f"{e.attack}@{e.eps:g}": e.result.mean for e in entries}},
    )


def _certify(cell: dict[str, Any], db) -> None:
    from ..evaluation.certify import certify
    from ..runs.agent import load

    victim = _dependency(db, cell["train"], "training")
    agent = load(victim["path"])
    assert agent.run is not None  # loaded from a run folder
    results = certify(
        agent,
        cell["eps"],
        cell["episodes"],
        seed=cell["seed"],
        method=cell["bound"],
        eps_units=cell["eps_units"],
        n_envs=cell.get("n_envs", 1),
    )
    db.upsert_run(agent.run.meta, agent.run.path, agent.config.to_dict())
    rows = [{**r.row(), "run_uid": agent.run.uid} for r in results]
    db.finish_cell(
        cell["key"],
        run_uid=agent.run.uid,
        certifications=rows,
        result={
            "kind": results[0].kind,
            "states": results[0].states,
            **{f"{r.eps:g}": r.acr if r.kind == "discrete" else r.kl_mean for r in results},
        },
    )


def _curve(cell: dict[str, Any], db) -> None:
    """Every kept checkpoint of the cell's run evaluated clean; each point is stored as it
    finishes, so a stopped cell resumes at the next checkpoint."""
    from ..evaluation.learning_curve import evaluate_checkpoints

    victim = _dependency(db, cell["train"], "training")
    points = evaluate_checkpoints(
        victim["path"], cell["episodes"], cell["seed"], cell.get("n_envs", 1), db=db, cell_key=cell["key"]
    )
    from ..runs.rundir import RunDir

    db.finish_cell(
        cell["key"], run_uid=RunDir.open(victim["path"]).uid, result={"points": {str(p.step): p.mean for p in points}}
    )
