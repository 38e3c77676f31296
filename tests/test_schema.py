"""The grid spec's schema (`acoe.experiments.schema`): one validator over dataclass sections."""

from __future__ import annotations

import pytest

from acoe.core.errors import AcoeError
from acoe.experiments.schema import (
    METHOD_RENAMES,
    AdversarySection,
    BudgetSection,
    EvaluationSection,
    MethodSection,
    read,
)


def test_defaults_and_parsed_values():
    ev = read(EvaluationSection, None, "g.evaluation")
    assert (ev.episodes, ev.seed, ev.n_envs, ev.attacks, ev.eps, ev.certify, ev.curve) == (
        50,
        0,
        1,
        ["none", "random", "pgd", "mad"],
        None,
        [],
        False,
    )
    ev = read(EvaluationSection, {"episodes": "1e2", "eps": [0.1, "2e-1"], "certify": [0.01, 0.01, 0.05]}, "g.e")
    assert (ev.episodes, ev.eps, ev.certify) == (100, [0.1, 0.2], [0.01, 0.05])  # YAML 1.1 strings; repeats dropped
    adv = read(AdversarySection, {"kind": "paad", "levels": [1, 5]}, "g.adversaries[0]")
    assert (adv.kind, adv.steps, adv.eps, adv.levels, adv.set) == ("paad", 100_000, None, [1, 5], {})
    assert read(BudgetSection, {"targets": {"CartPole-v1": 9}}, "g.budget").fraction == 0.95


@pytest.mark.parametrize(
    "section, data, message",
    [
        (EvaluationSection, {"episodse": 3}, "g.episodse: unknown key (did you mean: episodes?) (allowed: "),
        (EvaluationSection, {"episodes": 0}, "g.episodes: expected an integer ≥ 1, got 0"),
        (EvaluationSection, {"episodes": True}, "g.episodes: expected an integer ≥ 1, got True"),
        (EvaluationSection, {"attacks": "mad"}, "g.attacks: expected a list of attack specs"),
        (EvaluationSection, {"eps": []}, "g.eps: expected a list of ε or null"),
        (EvaluationSection, {"eps": [0.1, -1]}, "g.eps[1]: expected a non-negative number for ε, got -1"),
        (EvaluationSection, {"certify_bound": "crown"}, "g.certify_bound: use ibp or crown-ibp, got 'crown'"),
        (EvaluationSection, {"curve": "yes"}, "g.curve: expected true or false, got 'yes'"),
        (EvaluationSection, [1], "g: expected a mapping"),
        (AdversarySection, {"kind": "pa-ad"}, "g.kind: unknown adversary 'pa-ad' (use optimal, paad, rs)"),
        (AdversarySection, {"kind": "paad", "levels": [1, 6]}, "g.levels: attacker levels run from 1 to 5"),
        (BudgetSection, {"targets": {}, "fraction": 0}, "g.fraction: expected a number in (0, 1], got 0"),
    ],
)
def test_each_refusal_names_its_path_in_one_line(section, data, message):
    with pytest.raises(AcoeError) as err:
        read(section, data, "g")
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_a_method_row_reads_from_as_its_source():
    row = read(
        MethodSection,
        {"name": "CARRL", "algo": "carrl-ppo", "from": "PPO", "rounds": "2"},
        "g.m",
        renames=METHOD_RENAMES,
    )
    assert (row.name, row.algo, row.source, row.rounds, row.grey, row.steps) == (
        "CARRL",
        "carrl-ppo",
        "PPO",
        2,
        False,
        None,
    )
    with pytest.raises(AcoeError, match=r"g.m.source: unknown key"):
        read(MethodSection, {"algo": "ppo", "source": "x"}, "g.m", renames=METHOD_RENAMES)
    with pytest.raises(AcoeError, match=r"g.m.grey: expected true or false, got 'no'"):
        read(MethodSection, {"algo": "ppo", "grey": "no"}, "g.m", renames=METHOD_RENAMES)


@pytest.mark.parametrize(
    "data, message",
    [
        ({"colour": "red"}, "g.colour: unknown key (did you mean: columns?) (allowed: adversaries, budget, "),
        ({"version": 2}, "g.version: this acoe reads grid spec version 1, got 2"),
        ({"envs": []}, "g.envs: list at least one environment"),
        ({"envs": {"CartPole-v1": {"stepz": 5}}}, "g.envs[0].stepz: unknown key (did you mean: steps?)"),
        ({"envs": {"A": None, "CartPole-v1": {"steps": 0}}}, "g.envs[1].steps: expected an integer ≥ 1, got 0"),
        ({"envs": {"CartPole-v1": [1]}}, "g.envs[0]: expected a mapping"),
        ({"methods": {}}, "g.methods: list at least one method"),
        ({"seeds": [0, 1, 0]}, "g.seeds: need at least one seed, without repeats"),
        ({"seeds": [0, -1]}, "g.seeds[1]: expected an integer ≥ 0, got -1"),
        ({"seeds": 0}, "g.seeds: expected an integer ≥ 1, got 0"),
        ({"steps": "many"}, "g.steps: expected an integer ≥ 1, got 'many'"),
        ({"evaluation": {"episodes": 0}}, "g.evaluation.episodes: expected an integer ≥ 1, got 0"),
        ({"adversaries": [{"steps": 5}]}, "g.adversaries[0]: expected a mapping with 'kind'"),
        (
            {"adversaries": [{"kind": "paad", "levels": [9]}]},
            "g.adversaries[0].levels: attacker levels run from 1 to 5",
        ),
        ({"columns": "mad"}, "g.columns: expected a list of attack names"),
        ({"budget": [1]}, "g.budget: expected a mapping"),
        ({"priority": "PPO"}, "g.priority: expected a list of the grid's method names"),
    ],
)
def test_the_whole_spec_is_read_by_the_one_validator(data, message):
    from acoe.experiments.schema import GridSection

    with pytest.raises(AcoeError) as err:
        read(GridSection, data, "g")
    assert str(err.value).startswith(message) and "\n" not in str(err.value), str(err.value)


def test_a_whole_spec_parses_into_its_sections():
    from acoe.experiments.schema import EnvSection, GridSection

    top = read(
        GridSection,
        {"envs": {"CartPole-v1": {"steps": "1e3"}, "Hopper-v5": None}, "methods": ["ppo"], "seeds": [3, 1]},
        "g",
    )
    assert top.envs == {"CartPole-v1": EnvSection(steps=1000), "Hopper-v5": EnvSection()}
    assert (top.seeds, top.evaluation.episodes, top.adversaries, top.priority, top.budget) == ([3, 1], 50, [], [], None)
    assert read(GridSection, {"seeds": 2}, "g").seeds == [0, 1]
