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
