"""L2 and L1 threat balls: projection, sampling, the ascent's step rule and the attacks on them."""

import json
import math

import numpy as np
import pytest
import torch

from acoe.attacks import make_attack
from acoe.core.errors import AcoeError
from acoe.policy.ascent import steepest
from acoe.policy.distributions import ActionDist
from acoe.policy.threat import NORMS, ThreatModel, make_threat, project_ball, row_norm

NORM_ATTACKS = ("random", "fgsm", "pgd", "pgd-action", "mad")


class LinearVictim:
    """A Gaussian policy with mean x·w, σ 1 and critic V(x) = x·w (one action): −V is largest over
    an ε-ball at δ = −ε·w/‖w‖₂ (L2), −ε·sign(w) (L∞), −ε·sign(w_k)·e_k, k = argmax |w_k| (L1)."""

    kind = "gaussian"
    has_value = True
    has_q = False
    recurrent = False

    def __init__(self, w):
        self.w = w

    def dist(self, x):
        mean = (x @ self.w).unsqueeze(-1)
        return ActionDist(mean=mean, log_std=torch.zeros_like(mean))

    def value(self, x):
        return x @ self.w


def l1_reference(v, eps, iters=200):
    """Projection of one vector onto the L1 ball by bisection on the soft threshold θ."""
    if v.abs().sum() <= eps:
        return v.clone()
    lo, hi = 0.0, float(v.abs().max())
    for _ in range(iters):
        mid = (lo + hi) / 2
        if (v.abs() - mid).clamp_min(0).sum() > eps:
            lo = mid
        else:
            hi = mid
    return v.sign() * (v.abs() - hi).clamp_min(0)


def test_l1_projection_matches_bisection_on_random_vectors():
    g = torch.Generator().manual_seed(0)
    for d in (1, 2, 5, 17, 64):
        v = (
            torch.randn((50, d), generator=g, dtype=torch.float64)
            * torch.rand((50, 1), generator=g, dtype=torch.float64)
            * 3
        )
        out = project_ball(v, 0.7, "l1")
        ref = torch.stack([l1_reference(row, 0.7) for row in v])
        torch.testing.assert_close(out, ref, rtol=0, atol=1e-12)
        assert torch.all(row_norm(out, "l1") <= 0.7 + 1e-12)
        inside = v.abs().sum(1) <= 0.7
        assert torch.equal(out[inside], v[inside])  # points of the ball stay where they are


def test_l2_projection_scales_to_the_sphere_and_keeps_inner_points():
    v = torch.tensor([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    out = project_ball(v, 1.0, "l2")
    torch.testing.assert_close(out, torch.tensor([[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]]), rtol=0, atol=1e-7)


@pytest.mark.parametrize("norm", NORMS)
def test_samples_are_uniform_in_the_ball(norm):
    x = torch.zeros((4000, 3))
    pts = ThreatModel(0.5, norm=norm).sample(x, torch.Generator().manual_seed(1))
    r = row_norm(pts, norm)
    assert torch.all(r <= 0.5 + 1e-6)
    # uniform in a d-ball: P(‖δ‖ ≤ ε/2) = 2^-d (1/8 for d = 3), in any norm
    assert abs(float((r <= 0.25).float().mean()) - 1 / 8) < 0.02
    n = ThreatModel(0.5, norm=norm).sample(x[:5], torch.Generator().manual_seed(1), n=7)
    assert n.shape == (5, 7, 3) and torch.all(row_norm(n.flatten(0, 1), norm) <= 0.5 + 1e-6)


@pytest.mark.parametrize("norm", NORMS)
def test_steepest_step_has_unit_length_in_its_norm(norm):
    g = torch.randn((6, 30), generator=torch.Generator().manual_seed(2))
    step = steepest(g, norm)
    torch.testing.assert_close(row_norm(step, norm), torch.ones(6), rtol=0, atol=1e-6)
    assert torch.all((step * g) >= 0)  # an ascent direction on every coordinate
    if norm == "l1":  # the sparse step: the 3 (10% of 30) coordinates of largest |g|
        assert torch.all((step != 0).sum(1) == 3)
        assert torch.equal(step != 0, g.abs() >= g.abs().topk(3, dim=1).values[:, -1:])
    assert torch.equal(steepest(torch.zeros(2, 4), norm), torch.zeros(2, 4))


def analytic_optimum(w, eps, norm):
    if norm == "l2":
        return -eps * w / w.norm()
    if norm == "linf":
        return -eps * w.sign()
    k = int(w.abs().argmax())
    return -eps * torch.sign(w[k]) * torch.nn.functional.one_hot(torch.tensor(k), len(w)).to(w)


@pytest.mark.parametrize("norm", NORMS)
@pytest.mark.parametrize("start", ["clean", "ball"])
def test_pgd_on_a_linear_policy_reaches_the_analytic_optimum(norm, start):
    w = torch.tensor([0.5, -2.0, 1.0, 0.25], dtype=torch.float64)
    victim = LinearVictim(w)
    x = torch.randn((5, 4), generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    threat = ThreatModel(0.3, norm=norm, low=-100.0, high=100.0)
    out = make_attack(f"pgd:start={start},steps=60,travel=60", threat, seed=4)(victim, x)
    torch.testing.assert_close(out - x, analytic_optimum(w, 0.3, norm).expand_as(x), rtol=0, atol=1e-4)


@pytest.mark.parametrize("norm", ["l2", "l1"])
def test_rowwise_ascent_in_an_l2_or_l1_ball_gives_the_batch_result(norm):
    from acoe.policy.ascent import signed_ascent

    w = torch.tensor([[0.5, -2.0, 1.0], [0.0, 0.0, 0.0], [1.0, 1.0, -3.0]], dtype=torch.float64)
    x = torch.zeros((3, 3), dtype=torch.float64)
    threat = ThreatModel(0.3, norm=norm)

    def run(rowwise):
        f = (lambda v, rows: (v * w[rows]).sum(1)) if rowwise else (lambda v: (v * w).sum(1))
        return signed_ascent(f, x, threat, 20, 0.3, torch.Generator().manual_seed(0), start="clean", rowwise=rowwise)

    out = run(True)
    assert torch.equal(out, run(False))
    assert torch.equal(out[1], x[1])  # a zero gradient: the row stays (and is dropped) at once
    torch.testing.assert_close(out[0], -analytic_optimum(w[0], 0.3, norm), rtol=0, atol=1e-12)  # f = +w·v


@pytest.mark.parametrize("norm", NORMS)
@pytest.mark.parametrize("name", NORM_ATTACKS)
def test_attacks_stay_in_the_ball_and_bounds_and_eps_zero_is_the_identity(norm, name):
    victim = LinearVictim(torch.tensor([0.5, -2.0, 1.0, 0.25, 3.0, -1.0]))
    x = torch.rand((16, 6), generator=torch.Generator().manual_seed(5)) * 2 - 1
    threat = ThreatModel(0.4, norm=norm, low=-1.0, high=1.0)
    out = make_attack(name, threat, seed=6)(victim, x)
    assert threat.contains(out, x)
    assert torch.all(row_norm(out - x, norm) <= 0.4 + 1e-6) and torch.all(out.abs() <= 1.0)
    assert not torch.equal(out, x)
    assert torch.equal(make_attack(name, ThreatModel(0.0, norm=norm), seed=6)(victim, x), x)
    assert torch.equal(make_attack(name, threat, seed=6)(victim, x), out)  # same seed, same output


def test_a_spec_norm_sets_the_ball_and_is_described_only_when_not_linf():
    threat = make_threat(0.1)
    assert make_attack("pgd:norm=l2", threat).threat.norm == "l2"
    assert make_attack("pgd:norm=l2", threat).describe()["norm"] == "l2"
    assert "norm" not in make_attack("pgd", threat).describe()
    assert make_attack("pgd:norm=linf", threat).describe() == make_attack("pgd", threat).describe()
    assert make_attack("random", threat.with_norm("l1")).threat.norm == "l1"


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: make_attack("pgd:norm=l3", make_threat(0.1)), "unknown norm 'l3'"),
        (lambda: make_attack("mad-sappo:norm=l2", make_threat(0.1)), "handles the linf ball, not l2"),
        (lambda: make_threat(0.1, "raw", scale=2.0).with_norm("l2"), "policy-input units only"),
        (lambda: ThreatModel(0.1, norm="l1", units="raw"), "policy-input units only"),
    ],
)
def test_bad_norms_are_refused_in_one_line(make, message):
    with pytest.raises(AcoeError, match=message) as info:
        make()
    assert "\n" not in str(info.value)


def test_l1_ball_volume_sanity():
    # the L1 projection of a far point lands on the ball's surface
    v = torch.tensor([[10.0, -3.0, 0.5]])
    out = project_ball(v, 2.0, "l1")
    assert math.isclose(float(out.abs().sum()), 2.0, rel_tol=1e-6)
    torch.testing.assert_close(out, torch.tensor([[2.0, 0.0, 0.0]]), rtol=0, atol=1e-6)


# -- evaluation, storage, grids and tables ------------------------------------------------------
def test_evaluation_rows_store_their_norm(cartpole_run, cli, tmp_path):
    from acoe.runs.store import ResultsDB

    db = tmp_path / "n.db"
    args = ("evaluate", cartpole_run, "--eps", "0.1", "--episodes", "2", "--db", db)
    code, out, err = cli(*args, "--attack", "pgd", "--attack", "random:norm=l1", "--norm", "l2")
    assert code == 0, err
    assert "0.1 l2" in out and "0.1 l1" in out
    code, _, err = cli(*args, "--attack", "pgd")
    assert code == 0, err
    code, _, err = cli(*args, "--attack", "worst:members=random+fgsm", "--norm", "l2")
    assert code == 0, err
    with ResultsDB(db) as store:
        rows = [(r["attack"], r["norm"], json.loads(r["attack_params"]).get("norm")) for r in store.evaluations()]
    assert rows == [
        ("pgd", "l2", "l2"),
        ("random", "l1", "l1"),
        ("pgd", "linf", None),
        ("random", "l2", "l2"),
        ("fgsm", "l2", "l2"),
        ("worst", "l2", None),  # its params are its members'
    ]


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ("evaluate", "--attack", "pgd", "--eps", "0.1", "--eps-units", "raw", "--norm", "l2"),
            "policy-input units only",
        ),
        (("evaluate", "--attack", "pgd", "--norm", "l5"), "unknown norm 'l5'"),
        (("evaluate", "--attack", "mad-sappo", "--norm", "l2"), "handles the linf ball, not l2"),
        (("certify", "--eps", "0.1", "--norm", "l2"), "acoe certify .* handles L∞ balls only, not norm l2"),
    ],
)
def test_bad_norms_on_the_command_line_are_one_line_errors(cartpole_run, cli, args, message):
    import re

    code, out, err = cli(args[0], cartpole_run, *args[1:])
    assert code != 0 and re.search(message, err), err
    assert len(err.strip().splitlines()) == 1


def test_interval_bounds_refuse_a_non_linf_ball():
    from acoe.bounds.ibp import box

    assert box(torch.zeros(2, 3), ThreatModel(0.1))[0].shape == (2, 3)
    with pytest.raises(AcoeError, match="interval bounds handles L∞ balls only, not norm l2"):
        box(torch.zeros(2, 3), ThreatModel(0.1, norm="l2"))


def test_a_version_6_database_gains_the_norm_keeping_its_rows(tmp_path):
    import sqlite3

    from acoe.envs.episodes import Episode
    from acoe.runs.store import MIGRATIONS, SCHEMA_VERSION, ResultsDB

    path = tmp_path / "v6.db"
    conn = sqlite3.connect(path)
    conn.executescript("".join(MIGRATIONS[v] for v in (1, 2, 3, 4, 6)))  # 5 rewrites rows, no schema
    conn.execute(
        "INSERT INTO runs (uid, name, path, env, algo, seed, steps, status, created_at, updated_at) "
        "VALUES ('run-a', 'a', 'x', 'CartPole-v1', 'ppo', 0, 100, 'finished', 0, 0)"
    )
    conn.execute(
        "INSERT INTO evaluations (run_uid, attack, eps, seed, episodes, deterministic, mean_return, "
        "std_return, mean_length, created_at) VALUES ('run-a', 'pgd', 0.1, 0, 1, 1, 5.0, 0.0, 10, 0)"
    )
    conn.execute("PRAGMA user_version = 6")
    conn.commit()
    conn.close()
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION == 7
        (old,) = db.evaluations()
        assert old["norm"] == "linf" and old["mean_return"] == 5.0 and old["eps_units"] == "policy"
        db.add_evaluation("run-a", [Episode(1.0, 2)], seed=0, attack="pgd", eps=0.1, norm="l2")
        db.register_cells("g", [("eval-1", "eval", {"attack": "pgd:norm=l1"})])
        row = {"run_uid": "run-a", "seed": 0, "episodes": [Episode(3.0, 4)], "attack": "pgd", "eps": 0.1}
        db.finish_cell("eval-1", run_uid="run-a", evaluations=[{**row, "norm": "l1"}])
        assert [r["norm"] for r in db.evaluations()] == ["linf", "l2", "l1"]
        with pytest.raises(AcoeError, match="unknown norm 'l7'"):
            db.add_evaluation("run-a", [Episode(1.0, 2)], seed=0, norm="l7")


TINY = {
    "version": 1,
    "name": "tiny",
    "envs": ["CartPole-v1"],
    "methods": [{"name": "PPO", "algo": "ppo"}],
    "seeds": 1,
    "steps": 512,
    "evaluation": {"episodes": 2, "n_envs": 2, "attacks": ["none", "random", "pgd"], "eps": [0.1]},
}


def _tiny(attacks):
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import parse_spec

    data = {**TINY, "evaluation": {**TINY["evaluation"], "attacks": attacks}}
    return [c for c in build_cells(parse_spec(data, "tiny"), "runs/bench") if c["kind"] == "eval"]


def test_grid_keys_stay_for_linf_and_a_non_linf_norm_adds_its_own_cells():
    base = _tiny(["none", "random", "pgd"])
    assert base[1]["key"] == "eval-ff1fcaecacea7e05"  # the random cell's key from before norms
    explicit = _tiny(["none", "random:norm=linf", "pgd:norm=linf"])
    assert [c["key"] for c in explicit] == [c["key"] for c in base]
    assert [c["attack"] for c in explicit] == ["none", "random", "pgd"]
    both = _tiny(["none", "random", "pgd", "pgd:norm=l2", "random:norm=l1"])
    assert [c["key"] for c in both][:3] == [c["key"] for c in base]
    assert [c["attack"] for c in both][3:] == ["pgd:norm=l2", "random:norm=l1"]
    assert len({c["key"] for c in both}) == 5


def test_grid_specs_refuse_a_bad_norm_naming_the_entry():
    with pytest.raises(AcoeError, match=r"evaluation.attacks\[1\]: unknown norm 'l4'"):
        _tiny(["none", "pgd:norm=l4"])


def test_table_columns_name_a_non_linf_norm_and_linf_labels_stay():
    from acoe.experiments.spec import parse_spec
    from acoe.reporting.tables import Results

    data = {**TINY, "evaluation": {**TINY["evaluation"], "attacks": ["none", "pgd", "pgd:norm=l2", "mad:norm=l1"]}}
    res = Results(parse_spec(data, "tiny"))
    res.scores = {
        ("CartPole-v1", "PPO", "none", 0.0, "policy"): {0: np.array([10.0])},
        ("CartPole-v1", "PPO", "pgd", 0.1, "policy"): {0: np.array([8.0])},
        ("CartPole-v1", "PPO", "pgd:norm=l2", 0.1, "policy"): {0: np.array([6.0])},
        ("CartPole-v1", "PPO", "mad:norm=l1", 0.1, "policy"): {0: np.array([7.0])},
    }
    assert [c.label for c in res.columns() if c.attack in ("none", "pgd", "mad")] == [
        "Unperturbed",
        "PGD",
        "PGD L2",
        "MAD L1",
    ]
