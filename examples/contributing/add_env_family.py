"""Adding an env family: `toytext`, gymnasium's toy-text grids (FrozenLake, CliffWalking).

They observe a cell index, ``Discrete(n)``. Without a family of their own they are ``classic``:
PPO trains (SB3 one-hot encodes the index inside the network), but the policy input is the index
itself, a scalar no ε-ball fits, and attacks are refused. The `toytext` family gives the policy
the one-hot vector, ``float32 [n]`` in [0, 1], so attacks perturb it inside the unit box.

`acoe.envs.factory.register_family` adds the family from any module: which ids it claims, the
wrapper its envs get (right inside ``Monitor``) and its short names. ``policy_input_bounds``
needs nothing more (an unnormalized input's bounds are its observation space's, here [0, 1]),
and ``eps_presets`` gives every family the paper's ε. Inside the package the family would also
get preset files, ``src/acoe/presets/train/ppo-toytext.yaml`` and ``dqn-toytext.yaml``; this
script passes its settings as overrides instead. It registers the family, checks the policy
input (in this process and in subprocess envs), trains PPO and A2B-DQN for a few hundred steps, attacks them and checks that the attacks
stay in the box. Run: ``python examples/contributing/add_env_family.py``.
"""

from __future__ import annotations

import os
import tempfile

import gymnasium as gym
import numpy as np
import torch

from acoe.core.errors import AcoeError
from acoe.envs.factory import register_family


class OneHot(gym.ObservationWrapper):
    """A ``Discrete(n)`` observation as its one-hot vector: float32 ``[n]``, in [0, 1]."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Discrete):
            raise AcoeError(f"the toytext family needs Discrete observations, not {space}")
        self.n, self.start = int(space.n), int(space.start)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.n,), np.float32)

    def observation(self, obs) -> np.ndarray:
        out = np.zeros(self.n, dtype=np.float32)
        out[int(obs) - self.start] = 1.0
        return out


def is_toy_text(spec) -> bool:
    """Whether the gymnasium ``EnvSpec`` is one of gymnasium's toy-text envs."""
    return "gymnasium.envs.toy_text" in str(spec.entry_point)


register_family("toytext", is_toy_text, OneHot, aliases={"FrozenLake": "FrozenLake-v1"})

#: What ppo-toytext.yaml / dqn-toytext.yaml would hold (shortened: a few hundred steps check the plumbing)
SETTINGS = {
    "ppo": {"n_envs": "4", "n_steps": "64", "n_minibatches": "4", "n_epochs": "4", "pi_layers": "[64]"},
    "a2b-dqn": {"learning_starts": "100", "net_arch": "[64]", "buffer_size": "10000"},
}


def main() -> None:
    from acoe.attacks import make_attack
    from acoe.envs.factory import env_info, eps_presets, make_vec_env, policy_input_bounds
    from acoe.runs.config import resolve_config
    from acoe.runs.training import train

    torch.set_num_threads(1)
    info = env_info("FrozenLake")
    assert (info.id, info.family) == ("FrozenLake-v1", "toytext")
    assert env_info("CliffWalking-v1").family == "toytext" and env_info("CartPole-v1").family == "classic"
    venv = make_vec_env("FrozenLake-v1", n_envs=2, seed=0)
    obs = venv.reset()
    assert obs.shape == (2, 16) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs.sum(1), [1.0, 1.0])
    assert obs[0, 0] == 1.0  # FrozenLake starts in cell 0
    subproc = make_vec_env("FrozenLake-v1", n_envs=2, seed=0, vec_env="subproc")  # its processes import this script
    np.testing.assert_array_equal(subproc.reset(), obs)
    subproc.close()
    low, high = policy_input_bounds("FrozenLake-v1", normalize_obs=False)
    assert float(np.min(low)) == 0.0 and float(np.max(high)) == 1.0
    assert eps_presets("FrozenLake-v1")["paper"]["pgd"] == 0.1
    try:
        make_vec_env("Blackjack-v1")  # toy text too, but a Tuple observation
    except AcoeError as exc:
        assert "needs Discrete observations" in str(exc), exc
    else:
        raise AssertionError("Blackjack's Tuple observation was accepted")

    for algo, overrides in SETTINGS.items():
        cfg = resolve_config("FrozenLake", algo, overrides=overrides, extra={"steps": 512, "seed": 0})
        assert cfg.preset == ""  # no preset file for the family: the settings' defaults + overrides
        agent = train(cfg, f"runs/frozenlake-{algo}", progress=False).agent
        victim, threat = agent.victim(), agent.threat(0.3)
        x = victim.to_input(agent.make_env(n_envs=4, seed=1).reset())
        assert x.shape == (4, 16)
        for spec in ("random", "pgd", "mad"):
            out = make_attack(spec, threat, seed=0)(victim, x)
            assert threat.contains(out, x) and out.min() >= 0 and out.max() <= 1
            assert torch.equal(make_attack(spec, agent.threat(0.0), seed=0)(victim, x), x)
        result = agent.evaluate(episodes=2, seed=0, attack=make_attack("mad", threat, seed=0))
        print(f"{algo}: mad ε 0.3, returns {result.returns.tolist()}")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        os.environ.setdefault("ACOE_DB", os.path.join(tmp, "acoe.db"))
        main()
