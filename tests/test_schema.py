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
