from pathlib import Path

import pytest
import yaml

from acoe.core.errors import AcoeError
from acoe.runs.config import parse_set, resolve_config


def test_mujoco_preset_matches_the_literature():
    cfg = resolve_config("Hopper-v5", "ppo")
    hp = cfg.hp
    assert (hp.n_steps, hp.n_epochs, hp.n_minibatches) == (2048, 10, 32)
    assert (hp.gamma, hp.gae_lambda, hp.clip_range) == (0.99, 0.95, 0.2)
    assert hp.lr_schedule == "linear"
    assert hp.pi_layers == [64, 64] and hp.vf_layers == [64, 64] and hp.activation == "tanh"
    assert cfg.normalize_obs and cfg.clip_obs == 10.0
    assert cfg.preset == "ppo-mujoco" and cfg.preset_version == 1
    assert cfg.steps == 1_000_000


def test_per_env_preset_section_overrides_defaults():
    assert resolve_config("InvertedPendulum-v5", "ppo").steps == 100_000
    atari = resolve_config("ALE/Pong-v5", "dqn")
    assert atari.hp.policy == "cnn" and atari.save_replay_buffer is False


def test_set_overrides_are_typed():
    cfg = resolve_config(
        "CartPole-v1",
        "ppo",
        overrides=parse_set(
            [
                "learning_rate=1e-3",
                "pi_layers=[32, 16]",
                "normalize_obs=true",
                "steps=1e4",
                "n_envs=2",
                "n_minibatches=2",
            ]
        ),
    )
    assert cfg.hp.learning_rate == 1e-3 and isinstance(cfg.hp.learning_rate, float)
    assert cfg.hp.pi_layers == [32, 16]
    assert cfg.normalize_obs is True
    assert cfg.steps == 10_000 and isinstance(cfg.steps, int)


def test_order_file_then_cli_then_set(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text(yaml.safe_dump({"steps": 3000, "seed": 4, "learning_rate": 0.01}))
    cfg = resolve_config("CartPole-v1", "ppo", f, parse_set(["seed=7"]), extra={"steps": 5000})
    assert (cfg.steps, cfg.seed, cfg.hp.learning_rate) == (5000, 7, 0.01)


@pytest.mark.parametrize(
    "args, message",
    [
        (dict(env="CartPol-v1", algo="ppo"), "unknown env 'CartPol-v1' (did you mean: CartPole-v1"),
        (dict(env="CartPole-v1", algo="ppp"), "unknown algorithm 'ppp'"),
        (
            dict(env="CartPole-v1", algo="ppo", overrides={"lerning_rate": "1"}),
            "unknown config key 'lerning_rate' for ppo (did you mean: learning_rate",
        ),
        (dict(env="CartPole-v1", algo="ppo", overrides={"steps": "0"}), "steps must be positive"),
        (dict(env="CartPole-v1", algo="ppo", overrides={"steps": "-5"}), "steps must be positive"),
        (dict(env="CartPole-v1", algo="ppo", overrides={"steps": "many"}), "'steps' must be int"),
        (dict(env="CartPole-v1", algo="ppo", overrides={"n_minibatches": "3"}), "not divisible"),
        (dict(env="CartPole-v1", algo="ppo", overrides={"preset": "x"}), "set automatically"),
    ],
)
def test_bad_config_is_one_line_error(args, message):
    with pytest.raises(AcoeError) as exc:
        resolve_config(**args)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_unknown_key_in_yaml_names_the_file(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("n_stepz: 64\n")
    with pytest.raises(AcoeError, match=r"config file .*bad.yaml: unknown config key 'n_stepz'.*n_steps"):
        resolve_config("CartPole-v1", "ppo", f)


def test_config_file_for_another_env_is_refused(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("env: Hopper-v5\n")
    with pytest.raises(AcoeError, match="is for env 'Hopper-v5'"):
        resolve_config("CartPole-v1", "ppo", f)


def test_parse_set_requires_key_value():
    with pytest.raises(AcoeError, match="key=value"):
        parse_set(["learning_rate"])


@pytest.mark.parametrize(
    "value, expected",
    [
        ("1e6", 1_000_000),
        ("2.5e5", 250_000),
        ("256", 256),
        ("1_000", 1000),
        (3.0, 3),
        (7, 7),
        ("-2", -2),
    ],
)
def test_integers_take_scientific_notation(value, expected):
    from acoe.runs.config import parse_int

    assert parse_int(value, "--steps") == expected and isinstance(parse_int(value, "--steps"), int)


@pytest.mark.parametrize("value", ["1.5", "abc", "1e400", "nan", True, 2.5, ""])
def test_non_integers_are_refused(value):
    from acoe.runs.config import parse_int

    with pytest.raises(AcoeError, match="--steps must be an integer"):
        parse_int(value, "--steps")


def test_set_takes_scientific_notation_for_integer_keys():
    cfg = resolve_config("CartPole-v1", "dqn", overrides=parse_set(["buffer_size=2.5e5", "steps=1e6"]))
    assert (cfg.hp.buffer_size, cfg.steps) == (250_000, 1_000_000)
    with pytest.raises(AcoeError, match="'buffer_size' must be int, got 1.5"):
        resolve_config("CartPole-v1", "dqn", overrides=parse_set(["buffer_size=1.5"]))


@pytest.mark.parametrize(
    "algo, key, value, message",
    [
        ("ppo", "gamma", "5", "gamma must be in (0, 1], got 5.0"),
        ("ppo", "gamma", "0", "gamma must be in (0, 1], got 0.0"),
        ("ppo", "gae_lambda", "1.01", "gae_lambda must be in (0, 1], got 1.01"),
        ("ppo", "learning_rate", "0", "learning_rate must be positive, got 0.0"),
        ("ppo", "learning_rate", "nan", "learning_rate must be a finite number, got nan"),
        ("ppo", "n_epochs", "0", "n_epochs must be positive, got 0"),
        ("ppo", "seed", "4294967296", "seed must be in [0, 4294967295], got 4294967296"),
        ("ppo", "seed", "-1", "seed must be in [0, 4294967295], got -1"),
        ("ppo", "device", "gpu", "unknown device 'gpu' (use auto, cpu, cuda or cuda:N)"),
        ("ppo", "vf_layers", "[0]", "vf_layers must list positive layer sizes, got [0]"),
        ("dqn", "exploration_final_eps", "-0.1", "exploration_final_eps must be in [0, 1], got -0.1"),
        ("dqn", "gradient_steps", "0", "gradient_steps must be positive (or -1: one per env step), got 0"),
        ("a3b-ppo", "pgd_step", "0", "pgd_step must be positive, got 0.0"),
        ("a3b-ppo", "smoothness_warmup", "2", "smoothness_warmup must be in [0, 1], got 2.0"),
        ("a3b-ppo", "reward_epochs", "0", "reward_epochs must be positive, got 0"),
        ("a2b-dqn", "belief_fraction", "0", "belief_fraction must be in (0, 1], got 0.0"),
        ("ppo-lstm", "lstm_hidden_size", "0", "lstm_hidden_size must be positive, got 0"),
        ("a3b-lstm-ppo", "history_topk", "0", "history_topk must be positive, got 0"),
    ],
)
def test_out_of_range_values_are_refused_with_the_range(algo, key, value, message):
    with pytest.raises(AcoeError) as exc:
        resolve_config("CartPole-v1", algo, overrides={key: value})
    assert str(exc.value) == message


@pytest.mark.parametrize(
    "key, value",
    [
        ("gamma", "1"),
        ("gae_lambda", "1"),
        ("seed", "4294967295"),
        ("ent_coef", "0"),
        ("device", "cuda:0"),
        ("device", "cpu"),
    ],
)
def test_range_bounds_that_are_allowed(key, value):
    resolve_config("CartPole-v1", "ppo", overrides={key: value})


def test_dqn_gradient_steps_may_be_minus_one():
    assert resolve_config("CartPole-v1", "dqn", overrides={"gradient_steps": "-1"}).hp.gradient_steps == -1


@pytest.mark.parametrize("env", ["CartPole-v1", "Pendulum-v1", "Hopper-v5", "ALE/Pong-v5", "highway-fast-v0"])
def test_every_shipped_preset_is_within_the_ranges(env):
    from acoe.algorithms import ALGORITHMS
    from acoe.runs.config import RANGES, validate

    for algo in ALGORITHMS:
        if env.startswith("ALE/") and "lstm" in algo:
            continue  # the LSTM variants take vector observations
        cfg = resolve_config(env, algo)  # validates
        validate(cfg)
        assert set(RANGES) & set(cfg.to_dict())  # the ranges name keys that exist


# Each training preset's version and a digest of its values (its parsed YAML and every file it
# inherits from, versions left out). A training cell's key holds its preset's version from 2 on
# (`experiments.cells.preset_revision`), not the values: a preset whose values change without a
# version bump would silently give committed cells' keys to runs of other settings.
PRESET_PINS = {
    "at-dqn-atari": (1, "8e0650691128"),
    "at-dqn-classic": (1, "f8d6ea828821"),
    "at-dqn-highway": (1, "d67d5efdba47"),
    "bcl-dqn-atari": (1, "216543ec90b2"),
    "bcl-dqn-classic": (1, "d4a0d069d970"),
    "car-dqn-atari": (1, "8d59ca1c11a7"),
    "car-dqn-classic": (1, "5c498c06e420"),
    "car-dqn-highway": (1, "d676f1965449"),
    "carrl-atari": (1, "3fec75022d6e"),
    "carrl-classic": (1, "47dd6b7e0a58"),
    "carrl-highway": (1, "c71840fda028"),
    "carrl-ppo-atari": (1, "38ad621ff507"),
    "carrl-ppo-classic": (1, "df293134ae80"),
    "carrl-ppo-highway": (1, "40e53bc40768"),
    "delta-dqn-atari": (1, "c3353dab0e70"),
    "delta-dqn-classic": (1, "2cd713d7d59b"),
    "delta-dqn-highway": (1, "a3105e2537a0"),
    "dqn-atari": (1, "3ed59ae767d4"),
    "dqn-classic": (1, "c99d91fcc3a2"),
    "dqn-highway": (1, "2c0a27365a2e"),
    "ppo-atari": (1, "0c924f88e09d"),
    "ppo-classic": (1, "68ce393a50c5"),
    "ppo-highway": (1, "5d4f30a3a2ce"),
    "ppo-mujoco": (1, "fa2dbc3daedb"),
    "protected-ppo-classic": (1, "df3f328c1c9a"),
    "protected-ppo-highway": (1, "6c6a91a8a065"),
    "protected-ppo-mujoco": (1, "f45f75b01c85"),
    "rad-dqn-atari": (1, "561cb70bbf76"),
    "rad-dqn-classic": (1, "cb9d7cc93607"),
    "rad-dqn-highway": (1, "84f4f24f3bc9"),
    "rad-ppo-classic": (1, "7cc9673cce40"),
    "rad-ppo-highway": (1, "8f460d3d9179"),
    "rad-ppo-mujoco": (2, "5bb6ddbef3af"),
    "radial-dqn-atari": (1, "764f3bd4e1e0"),
    "radial-dqn-classic": (1, "1c8e96809ac2"),
    "radial-dqn-highway": (1, "a5717d62d42f"),
    "radial-ppo-atari": (1, "81d3e9cf5f26"),
    "radial-ppo-classic": (1, "99b104faf522"),
    "radial-ppo-highway": (1, "e9fdcb056aeb"),
    "radial-ppo-mujoco": (1, "f003a93db712"),
    "sa-dqn-atari": (1, "a5a0b8015348"),
    "sa-dqn-classic": (1, "bcb10c1382fc"),
    "sa-dqn-highway": (1, "b7848d90deef"),
    "sa-ppo-atari": (1, "af5d1e8544c8"),
    "sa-ppo-classic": (1, "99b104faf522"),
    "sa-ppo-highway": (1, "e9fdcb056aeb"),
    "sa-ppo-mujoco": (1, "df3ddeeff7c3"),
    "wocar-dqn-atari": (1, "a392b45e2db5"),
    "wocar-dqn-classic": (1, "dc32461a5b87"),
    "wocar-dqn-highway": (1, "f280fd82e060"),
    "wocar-ppo-classic": (1, "7cc9673cce40"),
    "wocar-ppo-highway": (1, "8f460d3d9179"),
    "wocar-ppo-mujoco": (2, "f1083b8821af"),
}


def _preset_chain(path):
    data = yaml.safe_load(path.read_text()) or {}
    own = {k: v for k, v in data.items() if k != "version"}
    return [own, _preset_chain(path.parent / f"{data['inherit']}.yaml") if data.get("inherit") else None]


def test_a_training_preset_whose_values_change_changes_its_version():
    import hashlib
    import json
    from importlib import resources

    root = Path(str(resources.files("acoe") / "presets" / "train"))
    seen = {}
    for path in sorted(root.glob("*.yaml")):
        version = int((yaml.safe_load(path.read_text()) or {}).get("version", 0))
        digest = hashlib.sha256(json.dumps(_preset_chain(path), sort_keys=True, default=str).encode()).hexdigest()
        seen[path.stem] = (version, digest[:12])
    assert set(seen) == set(PRESET_PINS), "a training preset was added or removed: pin it here"
    changed = [n for n in seen if seen[n][1] != PRESET_PINS[n][1] and seen[n][0] == PRESET_PINS[n][0]]
    assert not changed, (
        f"{changed}: values changed (here or in a preset it inherits) at the same version; bump "
        "`version` (≥ 2 enters the runs' cell keys), say why in its header, then re-pin"
    )
    assert seen == PRESET_PINS
