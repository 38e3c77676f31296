"""The cost model of a grid's cells, in training steps of the cell's base algorithm (PPO or DQN)
on the same env ("PPO-equivalent steps"): a training cell's steps × its method's registered cost
(`MethodSpec.cost_for`, the registry's cost table), an adversary's steps × `ADVERSARY_STEP_COST`,
an evaluation's episodes × the env's step limit × `ATTACK_STEP_COST`. The grid's ETA (`runner.
grid_eta`) and `acoe bench --dry-run`'s estimate (`grid_cost`) both read it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

#: An evaluation's wall time per env step under each attack, in training steps of PPO on the same
#: env (measured from the Hopper-v5 grid's cells: PPO trained at 780 steps/s; clean evaluation
#: cells played 3,023 env steps/s, random 2,486, pgd 1,371, pgd-action 1,127, mad 1,069, paad
#: 5,154). Unlisted attacks count 1. The ETA's prior for an evaluation nothing has timed yet.
ATTACK_STEP_COST = {
    "none": 0.26,
    "random": 0.31,
    "fgsm": 0.35,
    "pgd": 0.57,
    "pgd-action": 0.69,
    "mad": 0.73,
    "optimal": 0.15,
    "paad": 0.15,
}


@functools.cache
def time_limit(env_id: str) -> int:
    """The env's episode step limit: its registered ``max_episode_steps``; for a highway-env env
    (none registered) its config's ``duration`` × ``policy_frequency`` (highway-fast-v0 30,
    roundabout-v0 11, intersection-v0 13); else 1,000 (also merge-v0, which ends on position,
    not time: `measured_lengths` corrects it where a database has its episodes)."""
    try:
        import gymnasium as gym
        from gymnasium.envs.registration import load_env_creator

        from ..envs.factory import env_info

        spec = gym.spec(env_info(env_id).id)
        if spec.max_episode_steps:
            return int(spec.max_episode_steps)
        entry = spec.entry_point
        creator = load_env_creator(entry) if isinstance(entry, str) else entry
        config: dict[str, Any] = getattr(creator, "default_config", dict)()
        config.update((spec.kwargs or {}).get("config") or {})
        if config.get("duration"):
            return int(config["duration"] * config.get("policy_frequency", 1))
    except Exception:  # an unknown env: its cells report that themselves
        pass
    return 1000


def measured_lengths(db) -> dict[str, float]:
    """Each env's mean episode length over the database's stored evaluations (env → steps)."""
    rows = db.conn.execute(
        "SELECT r.env, AVG(e.mean_length) FROM evaluations e JOIN runs r ON e.run_uid = r.uid GROUP BY r.env"
    )
    return {env: float(mean) for env, mean in rows if mean}


def train_cost(cell: dict) -> float:
    """The training cell's method cost relative to its base at equal steps (`MethodSpec.cost_for`)."""
    key = cell.get("key")
    if key in _COSTS:
        return _COSTS[key]
    from ..algorithms import methods

    spec = methods().get(cell.get("algo", ""))
    try:
        from .cells import train_config

        cost = spec.cost_for(train_config(cell).hp) if spec is not None and "env" in cell else 1.0
    except Exception:  # a cell that cannot build its config reports it itself
        cost = spec.cost_for() if spec is not None else 1.0
    _COSTS[key] = cost = float(cost) if cost and cost > 0 else 1.0
    return cost


_COSTS: dict[Any, float] = {}


def evaluations(cell: dict) -> list[tuple[str, float]] | None:
    """The (spec, ε) evaluations an evaluation cell plays (`worst` members included), None if unknown."""
    from ..evaluation.suite import default_eps, plan

    try:
        return plan(
            [cell["attack"]],
            cell.get("eps"),
            lambda name: default_eps(name, cell["env"], cell.get("eps_preset", "paper")),
        )
    except Exception:  # the cell itself reports a bad spec
        return None


def eval_units(cell: dict, elsewhere: frozenset = frozenset(), length: float | None = None) -> float | None:
    """An evaluation cell's work in PPO-training-step equivalents: its episodes × the env's step
    limit × each attack's `ATTACK_STEP_COST`, over the evaluations it plays (a `worst` cell's
    members, less those in `elsewhere`: (training key, spec, ε) that cells of their own play,
    whose episodes it reuses); `length` replaces the step limit by a measured mean length; None
    if unknown."""
    from ..attacks.base import parse_spec

    played = evaluations(cell)
    if played is None:
        return None
    own = parse_spec(cell["attack"])[0] != "worst"
    per_episode = (length or time_limit(cell["env"])) * int(cell["episodes"])
    return sum(
        per_episode * ATTACK_STEP_COST.get(parse_spec(spec)[0], 1.0)
        for spec, e in played
        if own or (cell.get("train"), spec, e) not in elsewhere
    )


def curve_units(cell: dict, length: float | None = None) -> float:
    """A curve cell's work in PPO-training-step equivalents: clean episodes at each of its
    checkpoints (``points``) × the env's step limit × the clean `ATTACK_STEP_COST`."""
    steps = length or time_limit(cell["env"])
    return int(cell.get("points", 1)) * int(cell["episodes"]) * steps * ATTACK_STEP_COST["none"]


#: A learned adversary's training wall time per victim env step, in PPO training steps on the same
#: env (measured from the Hopper-v5 grid's PA-AD cells: 200k steps in 342–356 s, where PPO trains
#: 1M steps in 1,100–1,450 s beside one other run, so about 1.4). `optimal` (SA-RL) has no director
#: search and counts 1; `rs` (Robust Sarsa) is not timed and counts 1.
ADVERSARY_STEP_COST = {"paad": 1.4, "optimal": 1.0, "rs": 1.0}


@dataclass
class EnvCost:
    """What a grid has left on one env, in PPO-equivalent steps (training, adversaries,
    evaluations and curves); `rate`: PPO-equivalent steps per second of one worker measured from
    the database's finished training cells on the env (None where it has none), from `timed` cells."""

    train: float = 0.0
    adversary: float = 0.0
    evaluate: float = 0.0
    rate: float | None = None
    timed: int = 0
    unknown: int = 0  # evaluation cells whose cost cannot be estimated

    @property
    def total(self) -> float:
        return self.train + self.adversary + self.evaluate

    @property
    def seconds(self) -> float | None:
        """One worker's time for what is left, at `rate` (None without one)."""
        return self.total / self.rate if self.rate else None


#: A pooled rate above this (PPO-equivalent steps/s of one worker) is not a training run's: its
#: cell found the run finished already (another database, a rebuilt one) and took seconds.
MAX_PLAUSIBLE_RATE = 20_000.0


def grid_cost(
    cells: list[dict[str, Any]],
    status: dict[str, str],
    rows: Sequence[Any] = (),
    lengths: dict[str, float] | None = None,
) -> dict[str, EnvCost]:
    """Per env, the cost of `cells` not ``done`` in `status` (key → status), in PPO-equivalent
    steps (evaluations at `lengths`' measured mean episode length where given, else the step
    limit), with the rate of one worker measured from `rows` (database cell rows): its finished
    training cells that ran in one attempt (a resumed cell's wall covers only its last segment)
    and trained there (implied rate ≤ `MAX_PLAUSIBLE_RATE`), each cell's env steps × its method's
    cost over its wall seconds, pooled over the env's cells."""
    import json

    from .cells import steps_to_go, total_steps

    out: dict[str, EnvCost] = {}
    left = [c for c in cells if status.get(c["key"]) != "done" and "env" in c]
    elsewhere = frozenset(
        (c.get("train"), spec, e)
        for c in cells
        if c["kind"] == "eval" and not c["attack"].startswith("worst")
        for spec, e in (evaluations(c) or [])
    )
    for c in left:
        here = out.setdefault(c["env"], EnvCost())
        if c["kind"] == "train":
            here.train += steps_to_go(c) * train_cost(c)
        elif c["kind"] == "adversary":
            here.adversary += steps_to_go(c) * ADVERSARY_STEP_COST.get(c.get("adversary_kind", ""), 1.0)
        elif c["kind"] == "curve":
            here.evaluate += curve_units(c, (lengths or {}).get(c["env"]))
        elif c["kind"] == "eval":
            units = eval_units(c, elsewhere, (lengths or {}).get(c["env"]))
            if units is None:
                here.unknown += 1
            else:
                here.evaluate += units
    work: dict[str, list[float]] = {}
    for row in rows:
        if row["kind"] != "train" or row["status"] != "done" or row["attempts"] != 1:
            continue
        if not row["started_at"] or not row["finished_at"] or row["finished_at"] <= row["started_at"]:
            continue
        cell = json.loads(row["spec"])
        if cell.get("env") not in out or not cell.get("steps") or cell.get("existing"):
            continue
        wall = row["finished_at"] - row["started_at"]
        steps = total_steps(cell) * train_cost(cell)
        if steps / wall > MAX_PLAUSIBLE_RATE:
            continue
        w = work.setdefault(cell["env"], [0.0, 0.0, 0])
        w[0] += steps
        w[1] += wall
        w[2] += 1
    for env, (steps, wall, n) in work.items():
        out[env].rate, out[env].timed = steps / wall, int(n)
    return out


def cost_line(cost: EnvCost, env: str) -> str:
    """One env's estimate as `acoe bench --dry-run` prints it."""
    parts = f"training {cost.train:,.0f}, adversaries {cost.adversary:,.0f}, evaluations {cost.evaluate:,.0f}"
    text = f"{cost.total:,.0f} PPO-equivalent steps to go ({parts})"
    if cost.unknown:
        text += f", {cost.unknown} evaluation cell(s) not estimable"
    if cost.seconds is None:
        return text + f"; no finished training cell on {env} in this database to time them by"
    hours = cost.seconds / 3600
    return (
        text + f"; ≈ {hours:,.1f} worker-hours at {cost.rate:,.0f} PPO-equivalent steps/s, this database's rate on "
        f"{env} ({cost.timed} finished training cell(s))"
    )
