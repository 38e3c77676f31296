"""benchmarks/method_cost.py's bookkeeping on hand-made stats.csv rows (no timing)."""

import importlib.util
import sys
from pathlib import Path

import pytest

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "method_cost.py"
_spec = importlib.util.spec_from_file_location("method_cost", PATH)
mc = importlib.util.module_from_spec(_spec)
sys.modules["method_cost"] = mc  # its dataclasses look their module up
_spec.loader.exec_module(mc)

STATS = """step,belief_seconds,seconds,time/cacoe_seconds,time/cpu_seconds,time/rollout_seconds,time/update_seconds,time/wall_seconds
1024,,,,,,,
2048,0.125,0.5,0.5,1.0,1.0,0.5,2.0
4096,0.25,0.75,1.25,2.5,2.0,1.5,4.5
6144,0.5,1.0,2.25,4.0,3.0,2.0,6.5
"""


@pytest.fixture
def rows(tmp_path):
    path = tmp_path / "stats.csv"
    path.write_text(STATS)
    return mc.read_stats(path)


def test_window_split_differences_the_totals_and_sums_the_sub_timings_after_the_first_row(rows):
    s = mc.window_split(rows, 2048)  # rows 2048 → 6144; the empty row (before any update) is skipped
    assert (s.steps, s.wall, s.cpu, s.rollout, s.update) == (4096, 4.5, 3.0, 2.0, 1.5)
    assert s.parts == {"cacoe": 1.75}
    assert s.sub == {"belief_seconds": 0.75}  # 0.25 + 0.5; the part's own `seconds` is not a sub-timing
    later = mc.window_split(rows, 3000)  # the first row at or after 3,000 steps is 4096
    assert (later.steps, later.wall, later.rollout, later.update, later.parts, later.sub) == (
        2048,
        2.0,
        1.0,
        0.5,
        {"cacoe": 1.0},
        {"belief_seconds": 0.5},
    )
    with pytest.raises(ValueError):
        mc.window_split(rows, 5000)  # one row left: no window


def _split(steps, cpu, wall=None, rollout=0.0, parts=None):
    return mc.Split(steps, wall if wall is not None else cpu, cpu, rollout, 0.0, parts or {}, {})


def test_ratio_of_medians_and_median_of_paired_ratios():
    method = [_split(1000, 3.0), _split(1000, 1.0), _split(1000, 2.0)]
    base = [_split(1000, 1.0), _split(1000, 1.0), _split(1000, 4.0)]
    r, paired = mc.ratio(method, base)
    assert r == pytest.approx(2.0, rel=1e-12)  # median 2 ms/step over median 1 ms/step
    assert paired == pytest.approx(1.0, rel=1e-12)  # median of 3, 1, 0.5
    wall, _ = mc.ratio([_split(1000, 1.0, wall=6.0)], [_split(1000, 1.0, wall=2.0)], clock="wall")
    assert wall == pytest.approx(3.0, rel=1e-12)


def test_median_split_is_per_step_and_scaled_to_the_first_splits_steps():
    splits = [
        _split(1000, 1.0, rollout=0.5, parts={"sa": 0.25}),
        _split(2000, 4.0, rollout=3.0, parts={"sa": 1.0}),
        _split(4000, 4.0, rollout=1.0, parts={"sa": 4.0}),
    ]
    m = mc.median_split(splits)  # per step: cpu 1, 2, 1 ms; rollout 0.5, 1.5, 0.25; sa 0.25, 0.5, 1
    assert m.steps == 1000
    assert m.cpu == pytest.approx(1.0) and m.rollout == pytest.approx(0.5) and m.parts == {"sa": pytest.approx(0.5)}


def test_method_variants_parse_and_get_their_env_window_and_cost():
    assert mc.parse_method("a3b-ppo:profile=reference:pgd_steps=3") == (
        "a3b-ppo",
        {"profile": "reference", "pgd_steps": "3"},
    )
    with pytest.raises(ValueError):
        mc.parse_method("sa-ppo:convex")
    convex = mc.make_case("sa-ppo:solver=convex", None)
    assert (convex.env, convex.base, convex.cost, convex.method_sets) == (
        "Hopper-v5",
        "ppo",
        2.0,
        {"sa_warmup": 0, "solver": "convex"},
    )
    prot = mc.make_case("protected-ppo", 8192)
    assert prot.skip == 4096 and prot.method_sets["policies"] == 2  # timed over the second member only
    assert mc.make_case("carrl-ppo", None).env == "highway-fast-v0"  # discrete actions only
    dqn = mc.make_case("a2b-dqn", None)
    assert (dqn.env, dqn.base, dqn.skip, dqn.sets["learning_starts"]) == ("CartPole-v1", "dqn", 1024, 256)
    assert "bcl-dqn" not in mc.family_methods("dqn") and "dqn" not in mc.family_methods("dqn")
