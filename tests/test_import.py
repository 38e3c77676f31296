"""`acoe import`: policies trained by plain stable-baselines3 code become acoe runs.

The models here are trained by SB3 itself (not by acoe) for a few hundred steps; what is
checked is that acoe acts, evaluates and attacks exactly the policy SB3 would run.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import acoe
from acoe.core.errors import AcoeError
from acoe.envs.factory import episode_seed
from acoe.policy.victim import DETERMINISTIC_SIGMA, kl
from acoe.runs.importing import detect_algo, import_policy, read_zip_data, resolve_algo, space_mismatch
from acoe.runs.store import ResultsDB


def _train(tmp_path_factory, name, algo_cls, env_id, steps, normalize=False, **kw):
    """Train `algo_cls` with SB3 alone; returns (model, zip path, vecnormalize path or None)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    folder = tmp_path_factory.mktemp(name)
    venv = make_vec_env(env_id, n_envs=1, seed=0)
    if normalize:
        venv = VecNormalize(venv)
    model = algo_cls("MlpPolicy", venv, seed=0, device="cpu", **kw)
    model.learn(steps)
    model.save(folder / "model.zip")
    norm = None
    if normalize:
        norm = folder / "vecnormalize.pkl"
        venv.save(norm)
    return model, folder / "model.zip", norm


@pytest.fixture(scope="module")
def ppo_cartpole(tmp_path_factory):
    from stable_baselines3 import PPO

    return _train(tmp_path_factory, "ppo-cartpole", PPO, "CartPole-v1", 256, n_steps=128, batch_size=64, n_epochs=2)


@pytest.fixture(scope="module")
def ppo_pendulum_vn(tmp_path_factory):
    from stable_baselines3 import PPO

    return _train(
        tmp_path_factory,
        "ppo-pendulum",
        PPO,
        "Pendulum-v1",
        256,
        normalize=True,
        n_steps=128,
        batch_size=64,
        n_epochs=2,
    )


@pytest.fixture(scope="module")
def a2c_cartpole(tmp_path_factory):
    from stable_baselines3 import A2C

    return _train(tmp_path_factory, "a2c-cartpole", A2C, "CartPole-v1", 100, n_steps=5)


@pytest.fixture(scope="module")
def dqn_cartpole(tmp_path_factory):
    from stable_baselines3 import DQN

    return _train(
        tmp_path_factory,
        "dqn-cartpole",
        DQN,
        "CartPole-v1",
        300,
        learning_starts=100,
        policy_kwargs={"net_arch": [32, 32]},
    )


@pytest.fixture(scope="module")
def sac_pendulum(tmp_path_factory):
    from stable_baselines3 import SAC

    return _train(
        tmp_path_factory,
        "sac-pendulum",
        SAC,
        "Pendulum-v1",
        150,
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
    )


@pytest.fixture(scope="module")
def td3_pendulum(tmp_path_factory):
    from stable_baselines3 import TD3

    return _train(
        tmp_path_factory,
        "td3-pendulum",
        TD3,
        "Pendulum-v1",
        150,
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
    )


def _states(env_id: str, n: int = 64) -> np.ndarray:
    """Raw observations ``[n, *obs]`` visited by random actions (seeded)."""
    env = gym.make(env_id)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    out = []
    while len(out) < n:
        out.append(obs)
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            obs, _ = env.reset()
    return np.array(out, dtype=env.observation_space.dtype)


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.mark.parametrize(
    "which, env_id, algo, normalized, policy_class",
    [
        ("ppo_cartpole", "CartPole-v1", "sb3-ppo", False, "stable_baselines3.common.policies.ActorCriticPolicy"),
        ("ppo_pendulum_vn", "Pendulum-v1", "sb3-ppo", True, "stable_baselines3.common.policies.ActorCriticPolicy"),
        ("a2c_cartpole", "CartPole-v1", "sb3-a2c", False, "stable_baselines3.common.policies.ActorCriticPolicy"),
        ("dqn_cartpole", "CartPole-v1", "sb3-dqn", False, "stable_baselines3.dqn.policies.DQNPolicy"),
        ("sac_pendulum", "Pendulum-v1", "sb3-sac", False, "stable_baselines3.sac.policies.SACPolicy"),
        ("td3_pendulum", "Pendulum-v1", "sb3-td3", False, "stable_baselines3.td3.policies.TD3Policy"),
    ],
)
def test_imported_run_acts_as_sb3_predicts(request, tmp_path, which, env_id, algo, normalized, policy_class):
    model, zip_path, norm = request.getfixturevalue(which)
    done = import_policy(env_id, model=zip_path, vecnormalize=norm, out=tmp_path / "run")  # --algo from the zip
    assert done.algo == algo and done.normalized is normalized
    run = done.run
    assert run.meta["status"] == "finished" and run.meta["algo"] == algo
    assert run.meta["steps_done"] == run.meta["steps"] == model.num_timesteps
    src = run.meta["imported_from"]
    assert src["model_sha256"] == _sha(zip_path) and src["model"] == str(zip_path.resolve())
    assert src["vecnormalize_sha256"] == (_sha(norm) if norm else None)
    assert src["policy_class"] == policy_class  # the class, not only its module ("MlpPolicy" is an alias)
    assert run.config.normalize_obs is normalized
    ckpt = run.latest_checkpoint()  # verified against its manifest
    assert ckpt.steps == model.num_timesteps and _sha(ckpt.model) == _sha(zip_path)

    agent = acoe.load(tmp_path / "run", device="cpu")
    raw = _states(env_id)
    if normalized:  # the policy input is SB3's own normalization of the raw observations
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        vn = VecNormalize.load(norm, DummyVecEnv([lambda: gym.make(env_id)]))
        x = vn.normalize_obs(raw)
        ours = agent.make_env(n_envs=1, seed=0)
        np.testing.assert_array_equal(ours.normalize_obs(raw), x)
        ours.close()
    else:
        x = raw
    expected, _ = model.predict(x, deterministic=True)
    np.testing.assert_array_equal(agent.act(x), expected)
    victim = agent.victim()
    got = victim.env_actions(victim.act(victim.to_input(x)))
    if got.dtype.kind == "f":
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    else:
        np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("which", ["sac_pendulum", "td3_pendulum"])
def test_off_policy_victim_value_and_distribution(request, tmp_path, which):
    model, zip_path, _ = request.getfixturevalue(which)
    import_policy("Pendulum-v1", model=zip_path, out=tmp_path / "run")
    victim = acoe.load(tmp_path / "run", device="cpu").victim()
    assert victim.kind == "gaussian" and victim.has_value and not victim.has_q
    x = victim.to_input(_states("Pendulum-v1", 32))
    with torch.no_grad():
        if which == "sac_pendulum":
            unit = model.policy.actor(x, deterministic=True)  # tanh(mean), in [−1, 1]
        else:
            unit = model.policy.actor(x)
        q = torch.cat(model.policy.critic(x, unit), dim=1).min(dim=1).values
        torch.testing.assert_close(victim.value(x), q)
        d = victim.dist(x)
        if which == "sac_pendulum":
            mean, log_std, _ = model.policy.actor.get_action_dist_params(x)
            torch.testing.assert_close(d.mean, mean)
            torch.testing.assert_close(d.log_std, log_std)
        else:  # a fixed σ: KL is the squared distance of the actor outputs over 2σ²
            torch.testing.assert_close(d.mean, unit)
            assert torch.all(d.log_std == torch.tensor(np.log(DETERMINISTIC_SIGMA), dtype=d.log_std.dtype))
            y = x + 0.05
            d2 = victim.dist(y)
            manual = ((d.mean - d2.mean) ** 2).sum(-1) / (2 * DETERMINISTIC_SIGMA**2)
            torch.testing.assert_close(kl(d, d2), manual)
    # the value is differentiable in the input (the critic attack's gradient exists)
    xg = x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(victim.value(xg).sum(), xg)
    assert torch.count_nonzero(grad) > 0


def _rollout(model, env_id: str, seed: int, episodes: int, normalizer=None) -> list[tuple[float, int]]:
    """(return, length) of SB3's deterministic policy on episodes reset with acoe's episode seeds."""
    env = gym.make(env_id)
    out = []
    for k in range(episodes):
        obs, _ = env.reset(seed=episode_seed(seed, k))
        ret, length, over = 0.0, 0, False
        while not over:
            inp = obs if normalizer is None else normalizer.normalize_obs(obs[None])[0]
            action, _ = model.predict(inp, deterministic=True)
            obs, r, term, trunc, _ = env.step(action)
            # SB3's DummyVecEnv hands acoe each reward as float32; the sum is float64 in both
            ret, length, over = ret + float(np.float32(r)), length + 1, term or trunc
        out.append((ret, length))
    return out


def test_cli_import_evaluate_matches_direct_rollout(cli, tmp_path, ppo_cartpole):
    model, zip_path, _ = ppo_cartpole
    code, out, err = cli("import", "--env", "CartPole-v1", "--model", zip_path, "--out", "mine")
    assert code == 0, err
    assert "sb3-ppo" in out and "raw observations" in out
    code, out, err = cli("evaluate", "mine", "--attack", "none", "--attack", "pgd", "--episodes", "2", "--seed", "3")
    assert code == 0, err
    uid = json.loads((tmp_path / "mine" / "run.json").read_text())["uid"]
    with ResultsDB(tmp_path / "acoe.db") as db:
        evals = {e["attack"]: e for e in db.evaluations(uid)}
        assert set(evals) == {"none", "pgd"}
        clean = [(e["return"], e["length"]) for e in db.episodes(evals["none"]["id"])]
        assert len(db.episodes(evals["pgd"]["id"])) == 2
        (run_row,) = [r for r in db.runs() if r["uid"] == uid]
        assert run_row["algo"] == "sb3-ppo" and run_row["status"] == "finished"
    assert clean == _rollout(model, "CartPole-v1", seed=3, episodes=2)


def test_normalized_evaluation_matches_direct_rollout(tmp_path, ppo_pendulum_vn):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    model, zip_path, norm = ppo_pendulum_vn
    import_policy("Pendulum-v1", model=zip_path, vecnormalize=norm, out=tmp_path / "run")
    res = acoe.load(tmp_path / "run", device="cpu").evaluate(episodes=2, seed=5)
    vn = VecNormalize.load(norm, DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    vn.training = False
    direct = _rollout(model, "Pendulum-v1", seed=5, episodes=2, normalizer=vn)
    assert [e.length for e in res.episodes] == [n for _, n in direct] == [200, 200]
    assert res.returns.tolist() == [r for r, _ in direct]


def test_without_statistics_the_run_reads_raw_observations(tmp_path, ppo_pendulum_vn):
    """No vecnormalize.pkl: raw observations, recorded in the config and honoured by evaluation."""
    model, zip_path, _ = ppo_pendulum_vn
    done = import_policy("Pendulum-v1", model=zip_path, out=tmp_path / "run")
    assert done.run.config.normalize_obs is False
    agent = acoe.load(tmp_path / "run", device="cpu")
    venv = agent.make_env(n_envs=1, seed=0, episodes=1)
    obs = venv.reset()
    venv.close()
    raw, _ = gym.make("Pendulum-v1").reset(seed=episode_seed(0, 0))
    np.testing.assert_array_equal(obs[0], raw)
    low, high = agent.input_bounds()  # the raw observation box, not ±clip_obs
    np.testing.assert_array_equal(high, gym.make("Pendulum-v1").observation_space.high)


def test_mujoco_import_without_statistics_is_raw(tmp_path, tmp_path_factory):
    """acoe's own MuJoCo runs normalize; an imported one without statistics must not."""
    from stable_baselines3 import PPO

    model, zip_path, _ = _train(
        tmp_path_factory, "ppo-hopper", PPO, "Hopper-v5", 64, n_steps=64, batch_size=64, n_epochs=1
    )
    import_policy("Hopper-v5", model=zip_path, out=tmp_path / "run")
    agent = acoe.load(tmp_path / "run", device="cpu")
    assert agent.config.normalize_obs is False and agent.input_bounds() == (None, None)
    venv = agent.make_env(n_envs=1, seed=0, episodes=1)
    obs = venv.reset()
    venv.close()
    raw, _ = gym.make("Hopper-v5").reset(seed=episode_seed(0, 0))
    np.testing.assert_array_equal(obs[0], raw)
    np.testing.assert_array_equal(agent.act(obs), model.predict(obs, deterministic=True)[0])


def _zoo(tmp_path: Path, zip_path: Path, norm: Path) -> Path:
    """An RL Baselines3 Zoo run folder: logs/ppo/Pendulum-v1_1/{Pendulum-v1.zip, best_model.zip,
    Pendulum-v1/{vecnormalize.pkl, config.yml}}."""
    folder = tmp_path / "logs" / "ppo" / "Pendulum-v1_1"
    (folder / "Pendulum-v1").mkdir(parents=True)
    shutil.copy(zip_path, folder / "Pendulum-v1.zip")
    shutil.copy(zip_path, folder / "best_model.zip")
    shutil.copy(zip_path, folder / "rl_model_128_steps.zip")
    shutil.copy(norm, folder / "Pendulum-v1" / "vecnormalize.pkl")
    (folder / "Pendulum-v1" / "config.yml").write_text("!!python/object/apply:collections.OrderedDict\n- []\n")
    return folder


@pytest.mark.parametrize("flag", ["--zoo", "--model"])
def test_zoo_folder_is_found(cli, tmp_path, ppo_pendulum_vn, flag):
    model, zip_path, norm = ppo_pendulum_vn
    folder = _zoo(tmp_path, zip_path, norm)
    code, out, err = cli("import", "--env", "Pendulum-v1", flag, folder, "--out", "zoo-run")
    assert code == 0, err
    meta = json.loads((tmp_path / "zoo-run" / "run.json").read_text())
    src = meta["imported_from"]
    assert src["model"] == str((folder / "Pendulum-v1.zip").resolve())
    assert src["vecnormalize"] == str((folder / "Pendulum-v1" / "vecnormalize.pkl").resolve())
    assert src["zoo_folder"] == str(folder.resolve()) and meta["algo"] == "sb3-ppo"
    agent = acoe.load(tmp_path / "zoo-run", device="cpu")
    assert agent.config.normalize_obs is True
    # without ENV.zip the Zoo's best model is taken
    (folder / "Pendulum-v1.zip").unlink()
    code, _, err = cli("import", "--env", "Pendulum-v1", "--zoo", folder, "--out", "best")
    assert code == 0, err
    assert json.loads((tmp_path / "best" / "run.json").read_text())["imported_from"]["model"].endswith("best_model.zip")


def test_algo_detection(ppo_cartpole, a2c_cartpole, dqn_cartpole, sac_pendulum, td3_pendulum, tmp_path):
    for (_, path, _), name in (
        (ppo_cartpole, "ppo"),
        (a2c_cartpole, "a2c"),
        (dqn_cartpole, "dqn"),
        (sac_pendulum, "sac"),
        (td3_pendulum, "td3"),
    ):
        assert resolve_algo(None, read_zip_data(path), path) == name
    # an actor-critic zip without PPO's or TRPO's keys: ambiguous unless --algo or a Zoo folder says
    data = {"policy_class": {"__module__": "stable_baselines3.common.policies"}}
    assert detect_algo(data)[0] == ["ppo", "a2c", "trpo"]
    with pytest.raises(AcoeError, match="pass --algo"):
        resolve_algo(None, data, Path("m.zip"))
    assert resolve_algo(None, data, Path("m.zip"), hint="a2c") == "a2c"
    assert resolve_algo("A2C", data, Path("m.zip")) == "a2c"
    tqc = {"policy_class": {"__module__": "sb3_contrib.tqc.policies"}}
    with pytest.raises(AcoeError, match="TQC policies cannot be imported; supported: ppo"):
        resolve_algo(None, tqc, Path("m.zip"))


def test_space_mismatch_names_the_difference():
    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert space_mismatch(box, gym.spaces.Box(-1.0, 1.0, (2,), np.float32)) is None
    assert space_mismatch(box, gym.spaces.Box(-1.0, 1.0, (3,), np.float32)) == "shape (2,) vs (3,)"
    assert space_mismatch(box, gym.spaces.Box(-1.0, 1.0, (2,), np.float64)) == "dtype float32 vs float64"
    assert (
        space_mismatch(box, gym.spaces.Box(-1.0, np.array([1.0, 2.0], np.float32), (2,), np.float32))
        == "high bound 1 vs 2 (coordinate 1)"
    )
    assert space_mismatch(gym.spaces.Discrete(2), gym.spaces.Discrete(3)) == "Discrete(2) vs Discrete(3)"
    assert space_mismatch(gym.spaces.Discrete(2), box) == "Discrete(2) vs Box(2,) float32"


@pytest.fixture(scope="module")
def cartpole_stats(tmp_path_factory):
    """A VecNormalize of CartPole (4-dim statistics): the wrong shape for Pendulum models."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    path = tmp_path_factory.mktemp("stats") / "cartpole-vn.pkl"
    VecNormalize(make_vec_env("CartPole-v1", n_envs=1, seed=0)).save(path)
    return path


def _refusal_args(case, tmp_path, ppo_cartpole, ppo_pendulum_vn, cartpole_stats):
    cart, pend = ppo_cartpole[1], ppo_pendulum_vn[1]
    if case == "wrong env":
        return ["--env", "Acrobot-v1", "--model", cart], "does not fit Acrobot-v1: its observation space differs"
    if case == "stats shape":
        return (
            ["--env", "Pendulum-v1", "--model", pend, "--vecnormalize", cartpole_stats],
            "holds statistics of shape (4,), but the env's observations have shape (3,)",
        )
    if case == "missing zip":
        return ["--env", "CartPole-v1", "--model", tmp_path.parent / "nope.zip"], "model file not found"
    if case == "not a zip":
        bad = tmp_path.parent / f"{tmp_path.name}-bad.zip"
        bad.write_text("hello")
        return ["--env", "CartPole-v1", "--model", bad], "is not a readable stable-baselines3 model zip"
    if case == "zip without data":
        bad = tmp_path.parent / f"{tmp_path.name}-nodata.zip"
        with zipfile.ZipFile(bad, "w") as z:
            z.writestr("other", "x")
        return ["--env", "CartPole-v1", "--model", bad], "is not a stable-baselines3 model (no 'data'"
    if case == "unknown algo":
        return ["--env", "CartPole-v1", "--model", cart, "--algo", "ppp"], "unknown --algo 'ppp' (did you mean: ppo"
    if case == "algo mismatch":
        return ["--env", "CartPole-v1", "--model", cart, "--algo", "dqn"], "looks like a ppo model"
    if case == "out exists":
        (tmp_path / "taken").mkdir()
        return ["--env", "CartPole-v1", "--model", cart, "--out", "taken"], "taken exists already"
    if case == "missing stats":
        return [
            "--env",
            "CartPole-v1",
            "--model",
            cart,
            "--vecnormalize",
            "none.pkl",
        ], "normalization statistics not found: none.pkl"
    raise AssertionError(case)


@pytest.mark.parametrize(
    "case",
    [
        "wrong env",
        "stats shape",
        "missing zip",
        "not a zip",
        "zip without data",
        "unknown algo",
        "algo mismatch",
        "out exists",
        "missing stats",
    ],
)
def test_refusals_are_one_line_and_write_nothing(cli, tmp_path, case, ppo_cartpole, ppo_pendulum_vn, cartpole_stats):
    args, message = _refusal_args(case, tmp_path, ppo_cartpole, ppo_pendulum_vn, cartpole_stats)
    if "--out" not in args:
        args = [*args, "--out", "new/run"]
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    code, out, err = cli("import", *args)
    assert code == 2, (out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], err
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before


def test_action_space_mismatch_is_refused(cli, tmp_path, sac_pendulum, tmp_path_factory):
    """Same observations, other action bounds: a model saved with torque bounds ±1 for Pendulum (±2)."""
    from stable_baselines3 import SAC

    model, _, _ = sac_pendulum
    model.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    bad = tmp_path_factory.mktemp("bad-actions") / "model.zip"
    model.save(bad)
    model.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
    assert SAC.load(bad).action_space.high[0] == 1.0
    code, _, err = cli("import", "--env", "Pendulum-v1", "--model", bad, "--out", "x")
    assert code == 2
    assert "does not fit Pendulum-v1: its action space differs (low bound -1 vs -2 (coordinate 0))" in err
    assert not (tmp_path / "x").exists()


def test_attack_train_and_render_work_on_an_imported_run(cli, tmp_path, ppo_cartpole):
    _, zip_path, _ = ppo_cartpole
    import_policy("CartPole-v1", model=zip_path, out=tmp_path / "run")
    code, out, err = cli(
        "attack",
        "train",
        "--victim",
        "run",
        "--kind",
        "rs",
        "--steps",
        "200",
        "--eps",
        "0.1",
        "--out",
        "adv",
        "--no-progress",
    )
    assert code == 0, err
    code, _, err = cli("evaluate", "run", "--episodes", "1", "--attack", "rs:path=adv", "--eps", "0.1")
    assert code == 0, err
    code, out, err = cli("render", "run", "--out", tmp_path / "clip.gif", "--max-steps", "5")
    assert code == 0, err
    assert (tmp_path / "clip.gif").stat().st_size > 0
