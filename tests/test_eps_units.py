"""ε units (`--eps-units policy|raw`): per-dimension radii, attacks in the box, storage, grid keys."""

from __future__ import annotations

import copy
import json
import sqlite3
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from acoe.core.errors import AcoeError
from acoe.policy.threat import ThreatModel, make_threat, raw_scale

EPS = 0.1
VAR = np.array([4.0, 0.25, 1.0, 1.0])  # hand-picked CartPole variances: raw radii ε/2, 2ε, ε, ε


@pytest.fixture(scope="module")
def normalized_run(tmp_path_factory):
    """A tiny PPO CartPole run with observation normalization (shared, read-only)."""
    from acoe.runs.config import resolve_config
    from acoe.runs.training import train

    out = tmp_path_factory.mktemp("eps-units") / "cartpole-norm"
    cfg = resolve_config(
        "CartPole-v1",
        "ppo",
        overrides={"normalize_obs": "true", "n_envs": "2", "n_steps": "64"},
        extra={"steps": 128, "seed": 0},
    )
    train(cfg, out, progress=False)
    return Path(out)


@pytest.fixture
def agent(normalized_run):
    """The normalized run with known frozen statistics: mean 0, variance `VAR`."""
    from acoe.runs.agent import load

    a = load(normalized_run, device="cpu")
    a.obs_rms.mean = np.zeros(4)
    a.obs_rms.var = VAR.copy()
    return a


# -- the per-dimension radius -----------------------------------------------------------------
def test_raw_radii_are_eps_over_the_normalizers_std(agent):
    x = torch.zeros(3, 4)
    r = agent.threat(EPS, "raw").radius_like(x)
    assert r.shape == (1, 4)
    torch.testing.assert_close(r[0], torch.tensor([EPS / 2, 2 * EPS, EPS, EPS]), rtol=1e-6, atol=0)
    # the normalizer's own ε enters: 1 / sqrt(σ² + e)
    agent.norm_epsilon = 0.01
    torch.testing.assert_close(
        agent.threat(EPS, "raw").radius_like(x)[0, :2],
        torch.tensor([EPS / np.sqrt(4.01), EPS / np.sqrt(0.26)], dtype=torch.float32),
    )
    # policy units stay a cube of radius ε
    torch.testing.assert_close(agent.threat(EPS, "policy").radius_like(x), torch.full((1, 1), EPS))


def test_the_run_records_its_normalizer_epsilon_and_raw_matches_the_eval_env(agent):
    """A raw step of ε on coordinate i moves the evaluation env's normalized observation by
    exactly the radius of coordinate i (the same normalizer, its epsilon included)."""
    assert agent.norm_epsilon == 1e-8
    venv = agent.make_env(n_envs=1, seed=0)
    try:
        raw = np.array([[0.3, -0.2, 0.05, 0.1]], dtype=np.float64)
        r = agent.threat(EPS, "raw").radius_like(torch.zeros(1, 4)).numpy()[0]
        for i in range(4):
            step = raw.copy()
            step[0, i] += EPS
            moved = venv.normalize_obs(step) - venv.normalize_obs(raw)
            np.testing.assert_allclose(moved[0, i], r[i], rtol=1e-5)
    finally:
        venv.close()


def test_radius_like_broadcasts_over_batches_and_neighbourhoods():
    t = make_threat(EPS, "raw", scale=np.array([0.5, 2.0]))
    assert t.radius_like(torch.zeros(5, 2)).shape == (1, 2)
    assert t.radius_like(torch.zeros(5, 7, 2)).shape == (1, 1, 2)
    lo, hi = t.box(torch.zeros(5, 2))
    torch.testing.assert_close(hi[0], torch.tensor([0.05, 0.2]))
    with pytest.raises(AcoeError, match="does not fit"):
        make_threat(EPS, "raw", scale=np.ones((3, 2))).radius_like(torch.zeros(4, 2))
    # step sizes: policy units keep the plain float ε (the same numbers as before units existed)
    assert make_threat(EPS, "raw").radius(torch.zeros(5, 2)) == EPS  # no scale: raw = policy
    assert make_threat(EPS, "policy", scale=np.array([0.5, 2.0])).radius(torch.zeros(5, 2)) == EPS
    torch.testing.assert_close(t.radius(torch.zeros(5, 2)), torch.tensor([[0.05, 0.2]]))


def test_atari_raw_units_are_0_255_intensities():
    assert raw_scale(pixels=True) == pytest.approx(1 / 255)
    fake = SimpleNamespace(config=SimpleNamespace(normalize_obs=False), obs_rms=None, norm_epsilon=1e-8, pixels=True)
    from acoe.runs.agent import Agent

    t = make_threat(2.0, "raw", low=0.0, high=1.0, scale=Agent.raw_scale(fake))
    x = torch.full((2, 4, 84, 84), 0.5)
    assert t.radius_like(x).shape == (1, 1, 1, 1)
    lo, hi = t.box(x)
    torch.testing.assert_close(hi - x, torch.full_like(x, 2 / 255))
    torch.testing.assert_close(x - lo, torch.full_like(x, 2 / 255))
    # policy units: ε is already in [0, 1] pixels
    assert float(make_threat(2 / 255, "policy", scale=1 / 255).radius_like(x)) == pytest.approx(2 / 255)


def test_unnormalized_env_units_coincide(cartpole_run):
    from acoe.attacks import make_attack
    from acoe.runs.agent import load

    a = load(cartpole_run, device="cpu")
    assert a.raw_scale() is None
    x = torch.randn(16, 4)
    torch.testing.assert_close(a.threat(EPS, "raw").radius_like(x), a.threat(EPS, "policy").radius_like(x))
    victim = a.victim()
    out = {u: make_attack("random", a.threat(EPS, u), seed=3)(victim, x) for u in ("policy", "raw")}
    torch.testing.assert_close(out["policy"], out["raw"], rtol=0, atol=0)


# -- attacks in the per-dimension box -----------------------------------------------------------
@pytest.mark.parametrize("spec", ["random", "pgd", "mad", "fgsm"])
def test_raw_unit_attacks_stay_in_the_box_and_the_bounds(agent, spec):
    from acoe.attacks import make_attack

    g = torch.Generator().manual_seed(0)
    x = torch.randn(64, 4, generator=g) * 2
    x[:8] = 9.95  # next to the normalization clip (±10): the bounds must still hold
    threat = agent.threat(EPS, "raw")
    victim = agent.victim()
    x_adv = make_attack(spec, threat, seed=1)(victim, x)
    r = threat.radius_like(x)[0]
    d = (x_adv - x).abs()
    assert threat.contains(x_adv, x)
    assert bool((d <= r + 1e-6).all())
    assert bool((x_adv <= 10.0 + 1e-6).all() and (x_adv >= -10.0 - 1e-6).all())
    # dimension 0 is held to ε/2 (a cube of ε would not be) ...
    assert float(d[:, 0].max()) <= EPS / 2 + 1e-6
    # ... and dimension 1 uses its wider radius 2ε
    if spec != "fgsm":
        assert float(d[8:, 1].max()) > 1.5 * EPS


def test_worst_in_raw_units_runs_every_member_in_the_box(agent):
    from acoe.evaluation.suite import run_suite

    entries = run_suite(agent, ["worst:members=random+pgd"], [EPS], episodes=2, n_envs=2, eps_units="raw")
    assert {e.attack for e in entries} == {"random", "pgd", "worst"}
    assert all(e.eps_units == "raw" for e in entries)
    for e in entries:
        if e.attack != "worst":
            # ‖δ‖∞ over coordinates: at most the widest radius (2ε), above the cube's ε somewhere
            lin = [ep.extras["perturbation_linf"] for ep in e.result.episodes]
            assert max(lin) <= 2 * EPS + 1e-5


def test_raw_units_need_an_explicit_eps(agent):
    from acoe.evaluation.suite import run_suite

    with pytest.raises(AcoeError, match="give ε explicitly"):
        run_suite(agent, ["pgd"], None, episodes=1, eps_units="raw")


# -- evaluation rows and the database ------------------------------------------------------------
def test_evaluation_rows_store_their_units(normalized_run, cli, tmp_path):
    from acoe.runs.store import ResultsDB

    db = tmp_path / "u.db"
    code, out, err = cli(
        "evaluate",
        normalized_run,
        "--attack",
        "random",
        "--eps",
        "0.1",
        "--episodes",
        "2",
        "--eps-units",
        "raw",
        "--db",
        db,
    )
    assert code == 0, err
    assert "0.1 (raw)" in out
    code, _, err = cli("evaluate", normalized_run, "--attack", "random", "--eps", "0.1", "--episodes", "2", "--db", db)
    assert code == 0, err
    with ResultsDB(db) as store:
        rows = [(r["attack"], r["eps"], r["eps_units"]) for r in store.evaluations()]
    assert rows == [("random", 0.1, "raw"), ("random", 0.1, "policy")]


def test_a_version_2_database_gains_eps_units_keeping_its_rows(tmp_path):
    from acoe.envs.episodes import Episode
    from acoe.runs.store import MIGRATIONS, SCHEMA_VERSION, ResultsDB

    path = tmp_path / "v2.db"
    conn = sqlite3.connect(path)
    conn.executescript(MIGRATIONS[1] + MIGRATIONS[2])
    conn.execute(
        "INSERT INTO runs (uid, name, path, env, algo, seed, steps, status, created_at, updated_at) "
        "VALUES ('run-a', 'a', '/x', 'CartPole-v1', 'ppo', 0, 100, 'finished', 0, 0)"
    )
    conn.execute(
        "INSERT INTO evaluations (run_uid, attack, eps, seed, episodes, deterministic, mean_return, "
        "std_return, mean_length, created_at) VALUES ('run-a', 'pgd', 0.1, 0, 1, 1, 5.0, 0.0, 10, 0)"
    )
    conn.execute("PRAGMA user_version = 2")
    conn.commit()
    conn.close()
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION == 7
        (old,) = db.evaluations()
        assert old["eps_units"] == "policy" and old["mean_return"] == 5.0
        db.add_evaluation("run-a", [Episode(1.0, 2)], seed=0, attack="pgd", eps=0.1, eps_units="raw")
        db.register_cells("g", [("eval-1", "eval", {"attack": "pgd"})])
        db.finish_cell(
            "eval-1",
            run_uid="run-a",
            evaluations=[
                {
                    "run_uid": "run-a",
                    "seed": 0,
                    "episodes": [Episode(3.0, 4)],
                    "attack": "pgd",
                    "eps": 0.1,
                    "eps_units": "raw",
                }
            ],
        )
        assert [r["eps_units"] for r in db.evaluations()] == ["policy", "raw", "raw"]
        with pytest.raises(AcoeError, match="unknown ε units 'metres'"):
            db.add_evaluation("run-a", [Episode(1.0, 2)], seed=0, eps_units="metres")


# -- grids ---------------------------------------------------------------------------------------
TINY = {
    "version": 1,
    "name": "tiny",
    "envs": ["CartPole-v1"],
    "methods": [{"name": "PPO", "algo": "ppo"}],
    "seeds": 1,
    "steps": 512,
    "evaluation": {"episodes": 2, "n_envs": 2, "attacks": ["none", "random", "pgd"], "eps": [0.1]},
}


def test_grid_keys_are_unchanged_at_the_default_units():
    """Keys computed before ε units existed: training cells and the clean and random cells
    (attacks whose implementation is unchanged) keep them exactly."""
    from acoe.experiments import load_spec
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import parse_spec

    cells = build_cells(load_spec("quick"), "runs/bench")
    assert [c["key"] for c in cells if c["kind"] == "train"] == [
        "train-077753f99a4b2789",
        "train-cbc9f847d6bef761",
        "train-c70981fe71cb3565",
    ]
    assert [c["key"] for c in cells if c.get("attack") in ("none", "random")] == [
        "eval-668a5a7cb8caa561",
        "eval-31a11b3949d587a0",
        "eval-793479bf6958697a",
        "eval-deda8b21a3b037f4",
        "eval-f86170a14639623a",
        "eval-8d0a4a57fcdf102f",
    ]
    tiny = build_cells(parse_spec(copy.deepcopy(TINY), "tiny"), "runs/bench")
    assert [c["key"] for c in tiny if c["kind"] == "train" or c["attack"] in ("none", "random")] == [
        "train-a33d552328be3a9e",
        "eval-900e0e46b8069940",
        "eval-ff1fcaecacea7e05",
    ]
    # naming the default explicitly changes nothing, and no cell carries the default in its content
    explicit = copy.deepcopy(TINY)
    explicit["evaluation"]["eps_units"] = "policy"
    assert [c["key"] for c in build_cells(parse_spec(explicit, "tiny"), "runs/bench")] == [c["key"] for c in tiny]
    assert not any("eps_units" in c for c in tiny)


def test_raw_units_add_distinct_eval_cells_and_one_clean_cell():
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import parse_spec

    both = copy.deepcopy(TINY)
    both["evaluation"]["eps_units"] = ["policy", "raw"]
    base = build_cells(parse_spec(copy.deepcopy(TINY), "tiny"), "runs/bench")
    cells = build_cells(parse_spec(both, "tiny"), "runs/bench")
    evals = [c for c in cells if c["kind"] == "eval"]
    assert [(c["attack"], c.get("eps_units")) for c in evals] == [
        ("none", None),
        ("random", None),
        ("pgd", None),
        ("random", "raw"),
        ("pgd", "raw"),
    ]
    assert [c["key"] for c in cells][:4] == [c["key"] for c in base]  # the policy cells keep their keys
    assert len({c["key"] for c in cells}) == len(cells)
    raw_only = copy.deepcopy(TINY)
    raw_only["evaluation"]["eps_units"] = "raw"
    raw_cells = build_cells(parse_spec(raw_only, "tiny"), "runs/bench")
    assert raw_cells[1]["key"] == base[1]["key"]  # the clean cell: ε 0 has no units


def test_the_eps_units_preset_trains_into_the_existing_run_directories():
    from acoe.experiments import load_spec
    from acoe.experiments.cells import build_cells

    spec = load_spec("eps-units")
    assert spec.eps_units == ["policy", "raw"] and spec.eps == [0.05, 0.1] and spec.steps == 1_000_000
    assert [(m.name, m.algo, m.overrides) for m in spec.methods] == [("PPO", "ppo", {})]
    cells = build_cells(spec, Path("runs/bench").resolve())
    paths = [
        Path(c["path"]).relative_to(Path("runs/bench").resolve()).as_posix() for c in cells if c["kind"] == "train"
    ]
    assert paths == [
        "eps-units/hopper-v5_ppo_s0_c633ae",
        "eps-units/hopper-v5_ppo_s1_2c28e8",
        "eps-units/hopper-v5_ppo_s2_197611",
    ]
    evals = [c for c in cells if c["kind"] == "eval"]
    assert len(evals) == 3 * (1 + 4 * 2)  # per seed: clean once, 4 attacks × 2 units (each at both ε)


def test_raw_columns_say_so_and_policy_labels_stay(tmp_path):
    from acoe.experiments.spec import parse_spec
    from acoe.reporting.tables import Results

    data = copy.deepcopy(TINY)
    data["evaluation"]["eps_units"] = ["policy", "raw"]
    res = Results(parse_spec(data, "tiny"))
    res.scores = {
        ("CartPole-v1", "PPO", "none", 0.0, "policy"): {0: np.array([10.0])},
        ("CartPole-v1", "PPO", "pgd", 0.1, "policy"): {0: np.array([8.0, 6.0])},
        ("CartPole-v1", "PPO", "pgd", 0.1, "raw"): {0: np.array([4.0, 2.0])},
    }
    cols = [c for c in res.columns() if c.attack in ("none", "pgd")]
    assert [(c.label, c.eps_units) for c in cols] == [
        ("Unperturbed", "policy"),
        ("PGD ε 0.1", "policy"),
        ("PGD ε 0.1 (raw)", "raw"),
    ]
    assert [res.seed_means("CartPole-v1", "PPO", c)[0] for c in cols] == [10.0, 7.0, 3.0]
    res.scores.pop(("CartPole-v1", "PPO", "pgd", 0.1, "policy"))
    assert [c.label for c in res.columns() if c.attack == "pgd"] == ["PGD ε 0.1 (raw)"]


# -- learned adversaries ---------------------------------------------------------------------------
def test_a_learned_adversary_is_refused_in_other_units(agent, normalized_run, tmp_path, cli):
    from acoe.attacks import make_attack
    from acoe.attacks.learned import train_adversary

    out = train_adversary(agent, "optimal", 64, tmp_path / "adv", eps=EPS, units="raw", progress=False)
    assert json.loads((out / "adversary.json").read_text())["eps_units"] == "raw"
    spec = f"optimal:path={out}"
    with pytest.raises(AcoeError, match="trained with ε in raw units; use it with --eps-units raw, not policy"):
        make_attack(spec, agent.threat(EPS, "policy"))
    attack = make_attack(spec, agent.threat(EPS, "raw"))
    x = torch.randn(8, 4)
    x_adv = attack(agent.victim(), x)
    assert attack.threat.contains(x_adv, x)
    assert float((x_adv - x)[:, 0].abs().max()) <= EPS / 2 + 1e-6
    code, _, err = cli("evaluate", normalized_run, "--attack", spec, "--eps", "0.1", "--episodes", "1")
    assert code == 2 and err.count("\n") == 1 and "trained with ε in raw units" in err


# -- beliefs while training --------------------------------------------------------------------------
def test_belief_neighbourhoods_use_the_rollouts_statistics():
    from acoe.algorithms import get_algo
    from acoe.algorithms.cacoe.beliefs import surrogate
    from acoe.algorithms.cacoe.blocks import belief_over_neighbourhood, training_victim
    from acoe.runs.config import resolve_config
    from acoe.runs.training import prepare

    cfg = resolve_config(
        "CartPole-v1",
        "a3b-ppo",
        overrides={
            "normalize_obs": "true",
            "belief_eps_units": "raw",
            "neighbours": "5",
            "n_envs": "1",
            "n_steps": "64",
            "pgd_steps": "5",
        },
        extra={"steps": 64, "seed": 0},
    )
    venv = prepare(cfg)
    model = get_algo(cfg.algo).build(cfg, venv, "cpu", None)
    venv.obs_rms.var = VAR.copy()
    victim = training_victim(model)
    r = torch.tensor([cfg.hp.belief_eps / 2, 2 * cfg.hp.belief_eps, cfg.hp.belief_eps, cfg.hp.belief_eps])
    x = torch.randn(32, 4)
    pts, belief = belief_over_neighbourhood(victim, x, cfg.hp, torch.Generator().manual_seed(0))
    d = (pts - x.unsqueeze(1)).abs()
    assert bool((d <= r + 1e-6).all()) and float(d[..., 1].max()) > 1.5 * cfg.hp.belief_eps
    nu = surrogate(victim, pts, victim.threat(cfg.hp.belief_eps, "raw"), steps=5)
    assert bool(((nu - pts).abs() <= r + 1e-6).all())
    # the statistics at the time of the rollout: new variances, new radii
    venv.obs_rms.var = np.ones(4)
    torch.testing.assert_close(
        training_victim(model).threat(cfg.hp.belief_eps, "raw").radius_like(x),
        torch.full((1, 4), cfg.hp.belief_eps),
        rtol=1e-6,
        atol=0,
    )
    model.learn(64)  # one rollout with raw-unit beliefs goes through
    venv.close()


# -- bad units ----------------------------------------------------------------------------------------
def test_bad_units_are_refused_with_one_line(cartpole_run, cli):
    with pytest.raises(AcoeError, match=r"unknown ε units 'furlongs' \(choose from: policy, raw\)"):
        ThreatModel(EPS, units="furlongs")
    for args in (
        ["evaluate", cartpole_run, "--attack", "pgd", "--eps", "0.1", "--eps-units", "furlongs"],
        ["render", cartpole_run, "--attack", "pgd", "--eps", "0.1", "--eps-units", "furlongs"],
        ["attack", "train", "--victim", cartpole_run, "--kind", "optimal", "--eps-units", "furlongs"],
        ["evaluate", cartpole_run, "--attack", "pgd", "--eps-units", "raw"],
    ):
        code, out, err = cli(*args)
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, (args, err)
        assert "Traceback" not in err
    from acoe.experiments.spec import parse_spec
    from acoe.runs.config import resolve_config

    with pytest.raises(AcoeError, match="belief_eps_units: unknown ε units 'furlongs'"):
        resolve_config("CartPole-v1", "a2b-ppo", overrides={"belief_eps_units": "furlongs"})
    bad = copy.deepcopy(TINY)
    bad["evaluation"]["eps_units"] = ["policy", "furlongs"]
    with pytest.raises(AcoeError, match=r"tiny.evaluation.eps_units: unknown ε units 'furlongs'"):
        parse_spec(bad, "tiny")
    no_eps = copy.deepcopy(TINY)
    no_eps["evaluation"].update(eps_units="raw", eps=None)
    with pytest.raises(AcoeError, match=r"tiny.evaluation.attacks\[1\]: the env ε presets are in policy-input units"):
        parse_spec(no_eps, "tiny")


def test_render_attacks_in_raw_units(normalized_run, cli, tmp_path, monkeypatch):
    """`acoe render --eps-units raw` plays the same first episode as `acoe evaluate` with the
    same attack and units."""
    from acoe.runs.store import ResultsDB

    code, out, err = cli(
        "render", normalized_run, "--attack", "random", "--eps", "0.5", "--eps-units", "raw", "--max-steps", "500"
    )
    assert code == 0, err
    assert "under random ε 0.5 (raw units)" in out
    video = normalized_run / "videos" / "random-eps0.5-raw-s0.gif"
    assert video.is_file()
    video.unlink()
    video.parent.rmdir()  # the run directory is shared by this module's tests
    ret = float(out.split("return ")[1].split()[0])
    code, _, err = cli(
        "evaluate",
        normalized_run,
        "--attack",
        "random",
        "--eps",
        "0.5",
        "--eps-units",
        "raw",
        "--episodes",
        "1",
        "--db",
        tmp_path / "r.db",
    )
    assert code == 0, err
    with ResultsDB(tmp_path / "r.db") as db:
        (row,) = db.evaluations()
    assert row["eps_units"] == "raw" and row["mean_return"] == pytest.approx(ret, abs=0.01)
