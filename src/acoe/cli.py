"""The ``acoe`` command: train, evaluate, attack, bench, report, runs.

Every bad input ends in one line ``error: ...`` on stderr and exit status 2, before any work
starts and without writing anything.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, cast

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from .core.errors import AcoeError
from .core.threads import use_threads

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Adversarially robust RL: train, attack, evaluate and compare agents.",
)
# Piped output keeps each line whole (a path or a table row is never split by a wrap); tables
# still lay out within 160 columns.
console = Console() if sys.stdout.isatty() else Console(width=160, soft_wrap=True)
err_console = Console(stderr=True)

DbOption = Annotated[Path | None, typer.Option("--db", help="results database (default: $ACOE_DB or runs/acoe.db)")]
EpsUnitsOption = Annotated[
    str,
    typer.Option(
        "--eps-units",
        help="units of ε: policy (policy-input units: normalized observations, [0, 1] pixels) | raw "
        "(the env's raw observation units: per-dimension radius ε / sqrt(σ_i² + 1e-8) under the run's "
        "frozen normalization statistics, ε/255 for Atari pixels, the same as policy for "
        "unnormalized envs; needs an explicit ε)",
    ),
]
NormOption = Annotated[
    str,
    typer.Option(
        "--norm",
        help="the ε-ball's norm: linf | l2 | l1 (L2/L1 over the whole policy input, in policy units; "
        "random, fgsm, pgd, pgd-action and mad; an attack spec's norm=... overrides it)",
    ),
]

DimsOption = Annotated[
    str | None,
    typer.Option(
        "--dims",
        help="a partial threat: attack only these dimensions of the flattened policy input, as indices, "
        "inclusive ranges and, where the env names its features, names, comma-separated (e.g. 5-10, "
        "qvel or vx,vz on Hopper-v5; others, others.vx or ego.x on highway); every other dimension "
        "keeps its value (L∞ only; an attack spec's dims=a+b overrides it)",
    ),
]
EpsPerDimOption = Annotated[
    str | None,
    typer.Option(
        "--eps-per-dim",
        help="per-dimension ε multipliers, comma-separated, one per dimension of the flattened policy "
        "input: dimension i's radius is ε·m_i (L∞ only; an attack spec's eps_dim=a+b+... overrides it)",
    ),
]


def _count(name: str):
    """A parser for an integer option that also takes scientific notation (1e6, 2.5e5; not 1.5)."""

    def parse(value):
        from .runs.config import parse_int

        return parse_int(value, name)

    return parse


ThreadsOption = Annotated[
    int | None,
    typer.Option(
        "--threads",
        parser=_count("--threads"),
        help="torch CPU threads (default 1: as fast as one per core for MLP policies on an idle machine, "
        "several times faster on a loaded one; raise it for CNNs on an idle machine)",
    ),
]


def _open_db(db: Path | None):
    from .runs.store import ResultsDB

    return ResultsDB(db)


def _print_methods() -> None:
    from .algorithms import methods, planned_methods

    table = Table("method", "label", "base", "actions", "what")
    for spec in methods().values():
        table.add_row(spec.name, spec.label, spec.base, ", ".join(spec.action_spaces), spec.summary)
    planned = planned_methods()
    for p in planned.values():
        table.add_row(p.name, p.label, "", "", "[dim]planned: a grid may name it; reported as missing[/]")
    console.print(table)
    console.print(
        f"{len(methods())} methods; missing (planned, not built): {', '.join(planned) if planned else 'none'}",
        highlight=False,
    )


@app.command("methods")
def methods_cmd() -> None:
    """List the registered methods (what --algo and grid specs accept) and the planned ones."""
    _print_methods()


@app.command()
def train(
    env: Annotated[
        str | None, typer.Option(help="environment id, e.g. CartPole-v1, Hopper-v5, ALE/Pong-v5, highway-fast-v0")
    ] = None,
    algo: Annotated[
        str,
        typer.Option(
            help="method: a registered name, e.g. ppo, dqn, a3b-ppo, a3b-dqn, sa-ppo, sa-dqn (`acoe methods` lists them all)"
        ),
    ] = "ppo",
    seed: Annotated[int | None, typer.Option(parser=_count("--seed"), help="random seed")] = None,
    steps: Annotated[
        int | None,
        typer.Option(parser=_count("--steps"), help="total environment steps, e.g. 1e6 (default: the preset's)"),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="run directory (default: runs/ENV_ALGO_sSEED_TIME_HASH)")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML file of config keys")] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="override a config key: --set learning_rate=1e-3 (repeatable)")
    ] = None,
    device: Annotated[str | None, typer.Option(help="auto | cpu | cuda (auto uses a GPU where present)")] = None,
    vec_env: Annotated[
        str | None,
        typer.Option(
            help="dummy | subproc: training envs stepped in turn in this process, or one process each (faster for slow envs such as highway); the same results either way"
        ),
    ] = None,
    resume: Annotated[
        Path | None,
        typer.Option(help="continue this killed run from its last checkpoint (from step 0 if it had none)"),
    ] = None,
    from_: Annotated[
        Path | None,
        typer.Option(
            "--from",
            help="wrap this finished run without training (a decision-time method: --algo carrl around a dqn run, carrl-ppo around a ppo run)",
        ),
    ] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
    db: DbOption = None,
    threads: ThreadsOption = None,
) -> None:
    """Train an agent; writes a run directory and records it in the results database."""
    use_threads(threads)
    from .envs.factory import check_vec_env
    from .runs.config import parse_set, resolve_config
    from .runs.store import check_db_path, run_recorder
    from .runs.training import resume as resume_run
    from .runs.training import train as train_run

    check_db_path(db)
    if vec_env is not None:
        check_vec_env(vec_env)
    hook = run_recorder(db)
    if from_ is not None:
        from .runs.training import wrap

        if any(v is not None for v in (env, seed, steps, config, resume)):
            raise AcoeError(
                "--from wraps a trained run with its saved config; pass only --from RUN --algo NAME "
                "(and optionally --set of the method's own keys, --out, --device)"
            )
        result = wrap(from_, algo, parse_set(set_), out, device=device, on_checkpoint=hook)
        console.print(
            f"wrapped {result.run.wrapped_from} ({result.run.meta['steps_done']} steps) as {algo} → {result.run.path}"
        )
        return
    if resume is not None:
        if any(v is not None for v in (env, seed, steps, out, config, set_)):
            raise AcoeError(
                "--resume continues a run with its saved config; "
                "pass only --resume RUN (and optionally --device, --vec-env)"
            )
        result = resume_run(resume, progress=progress, device=device, vec_env=vec_env, on_checkpoint=hook)
    else:
        if env is None:
            raise AcoeError("--env is required (or --resume RUN)")
        cfg = resolve_config(
            env,
            algo,
            config,
            parse_set(set_),
            extra={"seed": seed, "steps": steps, "device": device, "vec_env": vec_env},
        )
        result = train_run(cfg, out, progress=progress, on_checkpoint=hook)
    run = result.run
    if result.marked_finished:
        console.print(
            f"{run.path} already had its final checkpoint ({run.meta['steps_done']} steps); marked it finished"
        )
        return
    console.print(
        f"trained {run.config.algo} on {run.config.env} for {run.meta['steps_done']} steps "
        f"in {result.wall_time:.1f}s → {run.path}"
    )


def _parse_eps(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise AcoeError(f"--eps expects comma-separated numbers, got '{text}'") from None
    for v in values:
        if not v >= 0:
            raise AcoeError(f"ε must be non-negative, got {v}")
    return values or None


@app.command()
def evaluate(
    run: Annotated[Path, typer.Argument(help="run directory")],
    episodes: Annotated[int, typer.Option(parser=_count("--episodes"), help="test episodes per (attack, ε)")] = 50,
    seed: Annotated[
        int, typer.Option(parser=_count("--seed"), help="seed of the evaluation episodes (and of the attacks)")
    ] = 0,
    attack: Annotated[
        list[str] | None,
        typer.Option(
            help="attack spec NAME[:key=value,...] (repeatable): none, random, fgsm, pgd, pgd-action, mad, "
            "worst[:members=a+b], or all"
        ),
    ] = None,
    eps: Annotated[
        str | None,
        typer.Option(help="comma-separated ε in --eps-units (default: the env's preset per attack, policy units)"),
    ] = None,
    eps_units: EpsUnitsOption = "policy",
    norm: NormOption = "linf",
    dims: DimsOption = None,
    eps_per_dim: EpsPerDimOption = None,
    eps_preset: Annotated[str, typer.Option(help="paper | peers (MuJoCo per-env ε)")] = "paper",
    n_envs: Annotated[int, typer.Option(parser=_count("--n-envs"), help="parallel evaluation envs")] = 1,
    vec_env: Annotated[
        str,
        typer.Option(
            help="dummy | subproc: evaluation envs stepped in turn in this process, or one process each; the same episodes either way"
        ),
    ] = "dummy",
    stochastic: Annotated[
        bool, typer.Option(help="sample actions instead of the deterministic action (clean only)")
    ] = False,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda")] = "auto",
    show_episodes: Annotated[bool, typer.Option(help="print every episode")] = False,
    rounds: Annotated[
        int | None,
        typer.Option(
            parser=_count("--rounds"),
            help="a policy set's test-time adaptation (Protected): T rounds of EXP3, one episode each, against "
            "each attack, then --episodes from the final weights (1: no adaptation)",
        ),
    ] = None,
    progress: Annotated[
        bool, typer.Option(help="show the suite's episodes done of total: live on a terminal, else a line every 30 s")
    ] = True,
    db: DbOption = None,
    threads: ThreadsOption = None,
) -> None:
    """Evaluate a trained run, clean or under attack; stores every episode in the database."""
    use_threads(threads)
    from .evaluation.stored import evaluate_and_store
    from .policy.threat import partial_label

    done = evaluate_and_store(
        run,
        attack or ["none"],
        _parse_eps(eps),
        episodes,
        seed,
        eps_units=eps_units,
        eps_preset=eps_preset,
        norm=norm,
        n_envs=n_envs,
        vec_env=vec_env,
        stochastic=stochastic,
        rounds=rounds,
        device=device,
        progress=progress,
        db=db,
        dims=dims,
        eps_dim=eps_per_dim,
    )
    agent, entries, ids, where = done.agent, done.entries, done.ids, done.db_path
    if show_episodes:
        table = Table("attack", "ε", "episode", "return", "length")
        for e in entries:
            for i, ep in enumerate(e.result.episodes):
                table.add_row(e.attack, f"{e.eps:g}", str(i), f"{ep.ret:.2f}", str(ep.length))
        console.print(table)
    clean = next((e.result.mean for e in entries if e.attack == "none"), None)
    table = Table(
        title=f"{agent.config.env} {agent.config.algo} ({agent.steps} steps), {episodes} episodes, "
        f"{'stochastic' if stochastic else 'deterministic'}, seed {seed}"
    )
    for col in ("attack", "ε", "return", "of clean", "length", "action changed", "mean ‖δ‖∞", "eval id"):
        table.add_column(col)
    for e, eid in zip(entries, ids):
        ex = e.result.episodes[0].extras
        changed = (
            f"{sum(ep.extras['action_changed'] for ep in e.result.episodes) / len(e.result.episodes):.2f}"
            if "action_changed" in ex
            else "-"
        )
        pert = (
            f"{sum(ep.extras['perturbation_linf'] for ep in e.result.episodes) / len(e.result.episodes):.3f}"
            if "perturbation_linf" in ex
            else "-"
        )
        ratio = f"{100 * e.result.mean / clean:.0f}%" if clean not in (None, 0.0) and e.attack != "none" else "-"
        member = next(iter(e.params["members"].values()), {}) if "members" in e.params else e.params
        partial = partial_label(member)
        table.add_row(
            e.attack + (f" ({partial})" if partial else ""),
            f"{e.eps:g}" + (" (raw)" if e.eps_units == "raw" else "") + ("" if e.norm == "linf" else f" {e.norm}"),
            f"{e.result.mean:.2f} ± {e.result.std:.2f}",
            ratio,
            f"{e.result.lengths.mean():.1f}",
            changed,
            pert,
            str(eid),
        )
    console.print(table)
    for e, path in zip((e for e in entries if "adaptation" in e.params), done.rounds_files):
        a = e.params["adaptation"]
        console.print(
            f"{e.attack}: {a['rounds']} round(s) over {a['members']} policies; scored from weights "
            f"{', '.join(f'{p:.3f}' for p in a['final_probs'])}; per round: {path}",
            markup=False,
            highlight=False,
        )
    console.print(f"stored {len(ids)} evaluation(s) in {where}")


@app.command()
def certify(
    run: Annotated[Path, typer.Argument(help="run directory")],
    eps: Annotated[str, typer.Option(help="comma-separated ε in --eps-units, e.g. 0.01 or 0.01,0.05")],
    episodes: Annotated[
        int,
        typer.Option(
            parser=_count("--episodes"),
            help="clean evaluation episodes whose states are certified (those acoe evaluate plays)",
        ),
    ] = 50,
    seed: Annotated[int, typer.Option(parser=_count("--seed"), help="seed of the evaluation episodes")] = 0,
    bound: Annotated[str, typer.Option(help="bound method: ibp | crown-ibp")] = "ibp",
    eps_units: EpsUnitsOption = "policy",
    norm: Annotated[
        str, typer.Option("--norm", help="the ε-ball's norm: linf only (interval bounds are boxes)")
    ] = "linf",
    dims: DimsOption = None,
    eps_per_dim: EpsPerDimOption = None,
    n_envs: Annotated[
        int, typer.Option(parser=_count("--n-envs"), help="parallel evaluation envs (the same states either way)")
    ] = 1,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda")] = "auto",
    progress: Annotated[bool, typer.Option(help="show a progress bar of the episodes")] = True,
    db: DbOption = None,
    threads: ThreadsOption = None,
) -> None:
    """Certified robustness over the ε-ball at every state of the clean evaluation episodes:
    the certified rate of the greedy action (ACR; discrete actions) or the certified width of the
    mean action and a bound on KL(π(s) ‖ π(ŝ)) (Gaussian policies); stored in the database."""
    use_threads(threads)
    from .evaluation.stored import certify_and_store
    from .policy.threat import partial_label

    done = certify_and_store(
        run,
        _parse_eps(eps) or [],
        episodes,
        seed,
        bound=bound,
        eps_units=eps_units,
        norm=norm,
        n_envs=n_envs,
        device=device,
        progress=progress and sys.stderr.isatty(),
        db=db,
        dims=dims,
        eps_dim=eps_per_dim,
    )
    agent, results, ids, where, partial = done.agent, done.results, done.ids, done.db_path, done.partial
    discrete = results[0].kind == "discrete"
    console.print(
        f"{agent.config.env} {agent.config.algo} ({agent.steps} steps): certified over the states of "
        f"{episodes} clean episodes, seed {seed}"
        + (" (δ-DQN: Q − λ·δ)" if results[0].extras.get("rule") == "q-lambda-delta" else "")
        + (f", partial threat: {partial_label(partial)}" if partial else ""),
        highlight=False,
    )
    table = Table()
    cols = ["ε", "states"] + (["ACR"] if discrete else ["width mean", "width max", "KL bound mean", "KL bound max"])
    for col in cols + ["bound", "seconds", "id"]:
        table.add_column(col, justify="right")
    for r, rid in zip(results, ids):
        stats = (
            [f"{r.acr:.3f}"]
            if discrete
            else [f"{r.width_mean:.4g}", f"{r.width_max:.4g}", f"{r.kl_mean:.4g}", f"{r.kl_max:.4g}"]
        )
        table.add_row(
            f"{r.eps:g}" + (" (raw)" if r.eps_units == "raw" else ""),
            str(r.states),
            *stats,
            r.bound,
            f"{r.wall_time:.1f}",
            "-" if rid is None else str(rid),
        )
    console.print(table)
    if where is None:
        console.print("a partial threat's certifications are shown, not stored (the table has no column for it)")
    else:
        console.print(f"stored {len(ids)} certification(s) in {where}")


@app.command()
def curve(
    run: Annotated[list[Path], typer.Argument(help="run directories (for a budget: one method's seeds on one env)")],
    episodes: Annotated[int, typer.Option(parser=_count("--episodes"), help="clean test episodes per checkpoint")] = 50,
    seed: Annotated[int, typer.Option(parser=_count("--seed"), help="seed of the evaluation episodes")] = 0,
    n_envs: Annotated[
        int,
        typer.Option(
            parser=_count("--n-envs"),
            help="parallel evaluation envs (the same episode seeds; the policy's batch size can change the last bits)",
        ),
    ] = 1,
    vec_env: Annotated[str, typer.Option(help="dummy | subproc (the same episodes either way)")] = "dummy",
    target: Annotated[
        float | None,
        typer.Option(
            help="a clean return to reach (e.g. the paper's): names the first checkpoint step at which the mean over "
            "the runs reaches --fraction of it"
        ),
    ] = None,
    fraction: Annotated[float, typer.Option(help="share of --target that counts as reached")] = 0.95,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda")] = "auto",
    progress: Annotated[bool, typer.Option(help="show each checkpoint's episodes")] = True,
    db: DbOption = None,
    threads: ThreadsOption = None,
) -> None:
    """A learning curve: every kept checkpoint of each run evaluated clean (deterministic actions),
    each point stored in the database as it finishes; points already stored are not played again."""
    use_threads(threads)
    from .evaluation.learning_curve import budget, learning_curves
    from .evaluation.stored import check_playing

    check_playing(db, device, vec_env, episodes, n_envs)
    if not 0 < fraction <= 1:
        raise AcoeError(f"--fraction must be in (0, 1], got {fraction:g}")
    if target is not None and not target > 0:
        raise AcoeError(f"--target must be a positive return, got {target:g}")

    def show(name, point, before):
        console.print(
            f"{name} step {point.step:,}: {point.mean:.2f} ± {point.std:.2f}" + (" (stored)" if before else ""),
            highlight=False,
        )

    curves, where = learning_curves(
        run,
        episodes,
        seed,
        n_envs,
        db=db,
        device=device,
        vec_env=vec_env,
        progress=progress and sys.stderr.isatty(),
        on_point=show,
    )
    steps = sorted(set().union(*(set(c) for c in curves.values())))
    table = Table(title=f"clean return per checkpoint, {episodes} deterministic episodes, seed {seed}")
    table.add_column("step", justify="right")
    for name in curves:
        table.add_column(name, justify="right")
    if len(curves) > 1:
        table.add_column("mean over runs", justify="right")
    for s in steps:
        vals = [c.get(s) for c in curves.values()]
        row = [f"{s:,}"] + ["-" if v is None else f"{v:.2f}" for v in vals]
        if len(curves) > 1:
            row.append(f"{sum(cast(list[float], vals)) / len(vals):.2f}" if None not in vals else "-")
        table.add_row(*row)
    console.print(table)
    if target is not None:
        found = budget({i: c for i, c in enumerate(curves.values())}, target, fraction)
        runs_text = f"the mean over {len(curves)} runs" if len(curves) > 1 else "the run (one seed)"
        console.print(
            f"budget: {runs_text} first reaches {fraction:.0%} of {target:g} ({fraction * target:.2f}) at step "
            f"{found:,}"
            if found is not None
            else f"budget: {runs_text} never reaches {fraction:.0%} of {target:g} ({fraction * target:.2f}) "
            f"in {steps[-1]:,} steps",
            highlight=False,
        )
    console.print(f"stored the curve points in {where}", highlight=False)


attack_app = typer.Typer(no_args_is_help=True, help="Learned adversaries: train them against a victim run.")
app.add_typer(attack_app, name="attack")


@attack_app.command("train")
def attack_train(
    victim: Annotated[Path, typer.Option(help="run directory of the victim")],
    kind: Annotated[str, typer.Option(help="optimal (SA-RL) | paad (PA-AD) | rs (Robust-Sarsa)")],
    steps: Annotated[
        int, typer.Option(parser=_count("--steps"), help="victim environment steps to train on")
    ] = 100_000,
    eps: Annotated[
        float | None, typer.Option(help="ε in --eps-units (default: the env's PGD preset, policy units)")
    ] = None,
    eps_units: EpsUnitsOption = "policy",
    seed: Annotated[int, typer.Option(parser=_count("--seed"), help="random seed")] = 0,
    out: Annotated[
        Path | None, typer.Option(help="adversary directory (default: runs/adversaries/RUN-KIND-epsE-sS)")
    ] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help=(
                "the adversary's PPO (optimal, paad): lr, lr_schedule, n_steps, batch_size, n_epochs, clip_range, "
                "ent_coef, gamma, gae_lambda, normalize_reward; e.g. --set lr=1e-3 (repeatable)"
            ),
        ),
    ] = None,
    threads: ThreadsOption = None,
) -> None:
    """Train a learned adversary tied to its victim; saves 5 levels of attacker optimality."""
    use_threads(threads)
    from .attacks.learned import KINDS, adversary_training, train_adversary
    from .core.errors import suggest
    from .evaluation.suite import default_eps
    from .runs.agent import load
    from .runs.config import parse_set

    if kind not in KINDS:
        raise AcoeError(f"unknown adversary kind '{kind}'{suggest(kind, KINDS)}; use {', '.join(KINDS)}")
    if steps <= 0:
        raise AcoeError(f"--steps must be positive, got {steps}")
    if eps is not None and not eps >= 0:
        raise AcoeError(f"ε must be non-negative, got {eps}")
    from .policy.threat import check_units

    check_units(eps_units)
    if eps_units == "raw" and eps is None:
        raise AcoeError("the env ε presets are in policy-input units: give --eps with --eps-units raw")
    training = parse_set(set_)
    adversary_training(kind, training)  # bad settings are refused before the victim is loaded
    agent = load(victim, device="cpu")
    assert agent.run is not None  # loaded from a run folder
    e = eps if eps is not None else default_eps("pgd", agent.env_id)
    raw = "-raw" if eps_units == "raw" else ""
    target = (
        out if out is not None else Path("runs") / "adversaries" / f"{agent.run.path.name}-{kind}-eps{e:g}{raw}-s{seed}"
    )
    path = train_adversary(
        agent, kind, steps, target, e, seed=seed, progress=progress, units=eps_units, training=training
    )
    console.print(
        f"trained {kind} adversary (ε {e:g} {eps_units} units, {steps} steps) against {agent.run.path} → {path}\n"
        f"use it with: acoe evaluate {agent.run.path} --attack {kind}:path={path} --eps {e:g}"
        + (" --eps-units raw" if eps_units == "raw" else "")
    )


@app.command("import")
def import_(
    env: Annotated[str, typer.Option(help="environment the policy acts in, e.g. CartPole-v1, Hopper-v5")],
    model: Annotated[
        Path | None, typer.Option(help="stable-baselines3 model .zip, or an RL Zoo run folder (logs/ALGO/ENV_N/)")
    ] = None,
    vecnormalize: Annotated[
        Path | None, typer.Option(help="its VecNormalize statistics (vecnormalize.pkl); without: raw observations")
    ] = None,
    algo: Annotated[
        str | None, typer.Option(help="ppo, a2c, dqn, sac, td3, ddpg, trpo, ppo_lstm (default: read from the zip)")
    ] = None,
    zoo: Annotated[Path | None, typer.Option(help="an RL Zoo run folder (finds the zip and vecnormalize.pkl)")] = None,
    out: Annotated[
        Path | None, typer.Option(help="new run directory (default: runs/ENV_sb3-ALGO_imported_TIME)")
    ] = None,
    threads: ThreadsOption = None,
) -> None:
    """Make a run directory from your own SB3 policy, for evaluate, attack train and render."""
    use_threads(threads)
    from .runs.importing import import_policy

    done = import_policy(env, model=model, vecnormalize=vecnormalize, algo=algo, out=out, zoo=zoo)
    src = done.source
    norm = (
        f"observations normalized with the frozen statistics of {src.vecnormalize}"
        if done.normalized
        else "raw observations (no normalization)"
    )
    console.print(
        f"imported {done.algo} on {done.run.config.env} ({done.steps} steps) from {src.model}; "
        f"{norm} → {done.run.path}\nevaluate it with: acoe evaluate {done.run.path} --attack none "
        "--attack pgd",
        markup=False,
        highlight=False,
    )


def _certification_text(c) -> str:
    """One certification row as `acoe runs` shows it: ``BOUND ε: ACR a`` (discrete actions) or
    ``BOUND ε: width w, KL k`` (means over the states), then its episodes."""
    stats = f"ACR {c['acr']:.3f}" if c["kind"] == "discrete" else f"width {c['width_mean']:.3g}, KL {c['kl_mean']:.3g}"
    return f"{c['bound']} {c['eps']:g}{' (raw)' if c['eps_units'] == 'raw' else ''}: {stats} ({c['episodes']})"


@app.command()
def runs(db: DbOption = None) -> None:
    """List the runs in the results database, their evaluations and certifications."""
    with _open_db(db) as store:
        rows = store.runs()
        evals = store.evaluations()
        certs = store.certifications()
        where = store.path
    if not rows:
        console.print(f"no runs in {where}")
        return
    by_run: dict[str, list] = {}
    for e in evals:
        by_run.setdefault(e["run_uid"], []).append(e)
    certs_of: dict[str, list] = {}
    for c in certs:
        certs_of.setdefault(c["run_uid"], []).append(c)
    table = Table(title=f"runs in {where}")
    for col in (
        "run",
        "env",
        "algo",
        "seed",
        "steps",
        "status",
        "evaluations (attack ε: mean ± std, episodes)",
        "certifications (bound ε: ACR or mean width, KL bound, episodes)",
    ):
        table.add_column(col)
    for r in rows:
        ev = (
            "; ".join(
                f"{e['attack']} {e['eps']:g}{' (raw)' if e['eps_units'] == 'raw' else ''}{'' if e['norm'] == 'linf' else ' ' + e['norm']}: {e['mean_return']:.1f} ± {e['std_return']:.1f} ({e['episodes']})"
                for e in by_run.get(r["uid"], [])
            )
            or "-"
        )
        cert = "; ".join(_certification_text(c) for c in certs_of.get(r["uid"], [])) or "-"
        table.add_row(
            r["name"], r["env"], r["algo"], str(r["seed"]), f"{r['steps_done']}/{r['steps']}", r["status"], ev, cert
        )
    console.print(table)


@app.command()
def render(
    run: Annotated[Path, typer.Argument(help="run directory")],
    out: Annotated[
        Path | None, typer.Option(help="video file, .gif or .mp4 (default: RUN/videos/ATTACK-epsE-sS.gif)")
    ] = None,
    attack: Annotated[str, typer.Option(help="attack spec NAME[:key=value,...] or none")] = "none",
    eps: Annotated[
        float | None, typer.Option(help="ε in --eps-units (default: the env's preset for the attack, policy units)")
    ] = None,
    eps_units: EpsUnitsOption = "policy",
    norm: NormOption = "linf",
    seed: Annotated[
        int, typer.Option(parser=_count("--seed"), help="evaluation seed: renders that seed's first evaluation episode")
    ] = 0,
    max_steps: Annotated[int, typer.Option(parser=_count("--max-steps"), help="stop after this many steps")] = 1000,
    fps: Annotated[int, typer.Option(parser=_count("--fps"), help="frames per second of the video")] = 30,
    every: Annotated[int, typer.Option(parser=_count("--every"), help="keep every N-th frame")] = 1,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda")] = "auto",
    threads: ThreadsOption = None,
) -> None:
    """Write a GIF/MP4 of one evaluation episode, clean or under an attack."""
    use_threads(threads)
    from .attacks.base import make_attack, parse_spec
    from .evaluation.render import render_episode
    from .evaluation.suite import default_eps, validate
    from .runs.agent import load
    from .runs.config import check_device

    check_device(device, here=True)
    validate([attack], [eps] if eps is not None else None, eps_units, norm)
    name, _ = parse_spec(attack)
    if name == "worst":
        raise AcoeError("render one attack at a time (worst is an evaluation-time ensemble)")
    agent = load(run, device=device)
    attacker, e = None, 0.0
    if name != "none":
        e = eps if eps is not None else default_eps(name, agent.env_id)
        attacker = make_attack(attack, agent.threat(e, eps_units).with_norm(norm), seed=seed)
    raw = "-raw" if eps_units == "raw" and attacker is not None else ""
    ball = f"-{attacker.threat.norm}" if attacker is not None and attacker.threat.norm != "linf" else ""
    path = out or Path(run) / "videos" / f"{name}-eps{e:g}{raw}{ball}-s{seed}.gif"
    result = render_episode(agent, path, attack=attacker, seed=seed, max_steps=max_steps, fps=fps, every=every)
    console.print(
        f"{result.path}: {result.frames} frames, {result.length} steps, return {result.episode_return:.2f}"
        + (
            f" under {name} ε {e:g}" + (" (raw units)" if raw else "") + (f" ({ball[1:]} ball)" if ball else "")
            if attacker is not None
            else ""
        )
    )


def _print_table(res) -> None:
    from .reporting.tables import results_table

    cols, rows = results_table(res)
    n = len(res.spec.seeds)
    table = Table(
        title=f"{res.spec.name}: "
        + (
            f"mean ± std over {n} seeds of {res.spec.episodes}-episode means"
            if n > 1
            else f"one seed, mean of {res.spec.episodes} episodes"
        )
        + (" (bold: best per column;" if console.is_terminal else " (best per column: bold in results.md;")
        + " k/n: seeds with results so far)"
    )
    table.add_column("method")
    for c in cols:
        table.add_column(f"{c.env}\n{c.label}", justify="right")
    for name, cells in rows:  # the terminal's bold (a style, not markup: cell text is printed as is)
        table.add_row(Text(name), *[Text(c.text, style="bold" if c.bold else "") for c in cells])
    console.print(table)
    from .reporting.curves import budget_lines

    for line in budget_lines(res):
        console.print(f"budget: {line}", markup=False, highlight=False)


@app.command()
def bench(
    grid: Annotated[str | None, typer.Argument(help="preset name (see --list) or a grid spec YAML file")] = None,
    list_: Annotated[
        bool, typer.Option("--list", help="name the presets (what each mirrors in the paper) and the methods")
    ] = False,
    workers: Annotated[int, typer.Option(parser=_count("--workers"), help="local worker processes")] = 1,
    threads: Annotated[
        int | None, typer.Option(help="torch CPU threads per worker (default 1: see acoe train --help)")
    ] = None,
    ray: Annotated[bool, typer.Option("--ray", help="run the cells on a local Ray")] = False,
    ray_address: Annotated[str | None, typer.Option(help="run the cells on the Ray cluster at this address")] = None,
    seeds: Annotated[
        int | None, typer.Option(parser=_count("--seeds"), help="training seeds 0..N-1 (default: the spec's)")
    ] = None,
    steps: Annotated[
        int | None,
        typer.Option(parser=_count("--steps"), help="training steps of every run, e.g. 1e6 (default: the spec's)"),
    ] = None,
    episodes: Annotated[
        int | None, typer.Option(parser=_count("--episodes"), help="evaluation episodes (default: the spec's)")
    ] = None,
    method: Annotated[
        list[str] | None,
        typer.Option(help="run only this method of the grid (repeatable); the report still covers the whole grid"),
    ] = None,
    seed: Annotated[
        list[int] | None, typer.Option(parser=_count("--seed"), help="run only this training seed (repeatable)")
    ] = None,
    out: Annotated[Path, typer.Option(help="where the grid's run directories go")] = Path("runs/bench"),
    report_dir: Annotated[
        Path | None, typer.Option("--report", help="report directory (default: OUT/GRID/report)")
    ] = None,
    progress: Annotated[
        bool,
        typer.Option(
            help="show each running cell's progress and the grid's ETA: live on a terminal, else a line every 30 s"
        ),
    ] = True,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="list the grid's cells and their status; run nothing")
    ] = False,
    db: DbOption = None,
) -> None:
    """Run a benchmark grid (resumable: done cells are skipped), then print its table and write its report."""
    from .experiments import load_spec, preset_summaries, run_grid
    from .experiments.cells import selection
    from .reporting.report import write_report
    from .reporting.tables import collect
    from .runs.store import check_db_path, default_db_path

    if list_:
        table = Table("preset", "mirrors")
        for name, mirrors in preset_summaries():
            table.add_row(name, mirrors)
        console.print(table)
        _print_methods()
        return
    if grid is None:
        raise AcoeError("name a preset or a grid spec file (acoe bench --list shows the presets)")
    use_threads(threads)
    spec = load_spec(grid, seeds=seeds, steps=steps, episodes=episodes)
    only = selection(spec, method, seed)
    db_path = check_db_path(db or default_db_path())
    if dry_run:
        from .experiments.cost import cost_line
        from .experiments.runner import dry_run as plan_cells

        plan = plan_cells(spec, db_path, out, only)
        for status, line in plan.lines:
            console.print(f"{status:8s} {line}", markup=False, highlight=False)
        console.print(f"{len(plan.lines)} cells, {plan.done} done; {plan.steps_to_go:,} training steps to go")
        for env, cost in plan.costs.items():
            console.print(f"  {env}: {cost_line(cost, env)}", markup=False, highlight=False)
        return
    try:
        outcome = run_grid(
            spec,
            db_path,
            out_root=out,
            workers=workers,
            ray=ray,
            ray_address=ray_address,
            threads=threads,
            progress=progress,
            log=lambda line: err_console.print(line, markup=False, highlight=False, soft_wrap=True),
            only=only,
        )
    except KeyboardInterrupt:
        err_console.print("interrupted; finished cells are kept — rerun the same command to resume", highlight=False)
        sys.exit(130)
    res = collect(spec, db_path, out)
    _print_table(res)
    where = report_dir or out / spec.name / "report"
    paths = write_report(res, where)
    console.print(f"report: {paths['pages'][0]} (tables: {', '.join(p.name for p in paths['tables'])})")
    if outcome.failed:
        for what, error in outcome.failed:
            err_console.print(f"failed: {what}: {error.splitlines()[0]}", markup=False)
        raise typer.Exit(1)


@app.command()
def report(
    preset: Annotated[str, typer.Option(help="preset name or grid spec file whose results to report")] = "quick",
    format_: Annotated[
        str, typer.Option("--format", help="comma-separated table formats: md, tex, csv")
    ] = "md,tex,csv",
    out: Annotated[Path, typer.Option(help="the grid's run directory root (as given to acoe bench --out)")] = Path(
        "runs/bench"
    ),
    report_dir: Annotated[
        Path | None, typer.Option("--report", help="report directory (default: OUT/GRID/report)")
    ] = None,
    seeds: Annotated[int | None, typer.Option(parser=_count("--seeds"), help="as given to acoe bench")] = None,
    steps: Annotated[int | None, typer.Option(parser=_count("--steps"), help="as given to acoe bench")] = None,
    episodes: Annotated[int | None, typer.Option(parser=_count("--episodes"), help="as given to acoe bench")] = None,
    baseline: Annotated[
        str | None,
        typer.Option(help="method the robust statistics' P(improvement) compares against (default: the grid's first)"),
    ] = None,
    export: Annotated[
        str | None,
        typer.Option(
            help="also export the data: rliable (runs × tasks score matrix per method and column: "
            "rliable.npz and tidy rliable.csv in the report directory)"
        ),
    ] = None,
    db: DbOption = None,
) -> None:
    """Render a grid's tables (the paper's layout and robust statistics), plots and HTML/Markdown report."""
    from .experiments import load_spec
    from .reporting.report import EXPORTS, FORMATS, write_export, write_report
    from .reporting.tables import collect
    from .runs.store import check_db_has_data, default_db_path

    formats = tuple(f.strip() for f in format_.split(",") if f.strip())
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise AcoeError(f"unknown table format '{bad[0] if bad else format_}' (use {', '.join(FORMATS)})")
    if export is not None and export not in EXPORTS:
        raise AcoeError(f"unknown export format '{export}' (use {', '.join(EXPORTS)})")
    spec = load_spec(preset, seeds=seeds, steps=steps, episodes=episodes)
    db_path = check_db_has_data(db or default_db_path(), f"run acoe bench {preset} first")
    res = collect(spec, db_path, out, baseline=baseline)
    if not res.scores:
        raise AcoeError(
            f"results database {db_path} holds no results of grid {spec.name}; run acoe bench {preset} first"
        )
    _print_table(res)
    where = report_dir or out / spec.name / "report"
    paths = write_report(res, where, formats)
    console.print(f"report: {paths['pages'][0]}")
    for p in paths["tables"]:
        console.print(f"table: {p}")
    for p in write_export(res, where, export) if export is not None else []:
        console.print(f"export: {p}")


def _show_warnings() -> None:
    """Print the library's own warnings as one line ``warning: ...`` (others as Python does)."""
    import warnings

    from .core.errors import AcoeWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, AcoeWarning):
            err_console.print(f"warning: {message}", highlight=False, markup=False, soft_wrap=True)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def main() -> None:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    _show_warnings()
    try:
        app(standalone_mode=False)
    except AcoeError as exc:
        from .runs.training import TrainingInterrupted

        err_console.print(f"error: {exc}", highlight=False, markup=False, soft_wrap=True)
        sys.exit(130 if isinstance(exc, TrainingInterrupted) else 2)
    except KeyboardInterrupt:
        err_console.print("interrupted", highlight=False)
        sys.exit(130)
    except typer.Abort:
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception as exc:  # usage errors (click's, or the copy typer ships)
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):
            exc.show()
            sys.exit(exc.exit_code)
        if type(exc).__name__ == "Exit" and hasattr(exc, "exit_code"):
            sys.exit(exc.exit_code)
        raise


if __name__ == "__main__":
    main()
