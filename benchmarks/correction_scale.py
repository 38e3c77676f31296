"""How much C-ACoE moves a trained δ-PPO run's advantages: one fresh rollout from its last checkpoint.

For each run (a2b-ppo, a3b-ppo, their LSTM variants) this loads the last checkpoint with its
normalization statistics, collects one rollout on the training env, and runs the C-ACoE step
(beliefs, δ_R, δ̂, A_c) exactly as training does. It prints |δ_R|, the spread of δ̂ and of Â, and
`correction_scale` = std(λ·δ̂) / std(Â) (both normalized first where `normalize_terms` is on):
a value near 0 means the policy gradient is PPO's, whatever the beliefs say. Nothing is written
to the run.

    python benchmarks/correction_scale.py runs/bench/cacoe-hopper/hopper-v5_a3b_s0_4ba600 [RUN ...]
"""

from __future__ import annotations

import argparse

import torch

from acoe.runs.rundir import RunDir
from acoe.runs.training import load_for_training

KEYS = ("lambda", "delta_r_abs", "delta_hat_std", "advantage_std", "correction_scale", "belief_ess")


def correction_stats(path: str, seed: int = 0) -> dict[str, float]:
    """The C-ACoE statistics of one fresh rollout of the run at `path` (``cacoe/*`` keys, stripped)."""
    run = RunDir.open(path)
    cfg = run.config
    cfg.device = "cpu"
    model = load_for_training(cfg, run.latest_checkpoint())
    cacoe = [p for p in getattr(model, "parts", ()) if p.prefix == "cacoe"]
    if not cacoe:
        raise SystemExit(f"{path}: {cfg.algo} has no C-ACoE part")
    model.tensorboard_log = None
    model.set_random_seed(seed)
    _, callback = model._setup_learn(model.n_steps, None, reset_num_timesteps=False)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    cacoe[0].after_collect(model)
    cacoe[0].advantages(model, torch.as_tensor(model.rollout_buffer.advantages, dtype=torch.float64))
    logged = model.logger.name_to_value
    return {k.split("/", 1)[1]: float(v) for k, v in logged.items() if k.startswith("cacoe/")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{'run':<58}" + "".join(f"{k:>18}" for k in KEYS))
    for path in args.runs:
        stats = correction_stats(path, args.seed)
        print(f"{path[-58:]:<58}" + "".join(f"{stats.get(k, float('nan')):>18.3g}" for k in KEYS))


if __name__ == "__main__":
    main()
