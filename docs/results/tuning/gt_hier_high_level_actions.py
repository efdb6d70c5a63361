"""The deterministic actions of a trained GT Hier high level per instruction, on the validation
episodes (reset seeds 500000+, never the fixed evaluation set): mean and std over layouts of each
action coordinate (RelativeGoals order: hand x, y, then each puck's x, y; units of high_goal_step).

    python docs/results/tuning/gt_hier_high_level_actions.py RUN_DIR [CHECKPOINT]

RUN_DIR: a finished gt-hier run (e.g. runs/single/mujoco/gt-hier/seed0); CHECKPOINT: a folder
under its checkpoints/ (default: the last high-level one).
"""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.methods.gt_hier import ground_truth
from ifig_bench.methods.sac import act_deterministic

VALIDATION_SEED, VALIDATION_EPISODES = 500_000, 60


def main():
    torch.set_num_threads(1)
    run = Path(sys.argv[1])
    checkpoints = run / "checkpoints"
    folder = checkpoints / sys.argv[2] if len(sys.argv) > 2 else sorted(checkpoints.glob("high-*"))[-1]
    high = SAC.load(folder / "high_level.zip", device="cpu", custom_objects={"buffer_size": 1})
    task = run.parts[-4]
    env = gym.make("ifig_bench/PuckArrangement-v0", task=task, backend="mujoco", include_image=False)
    actions: dict[str, list] = {}
    for k in range(VALIDATION_EPISODES):
        obs, info = env.reset(seed=VALIDATION_SEED + k)
        high_obs = np.concatenate([ground_truth(obs), obs["instruction"]]).astype(np.float32)
        actions.setdefault(info["instruction"], []).append(act_deterministic(high, high_obs))
    np.set_printoptions(precision=2, suppress=True)
    print(f"{folder}: {task}, {VALIDATION_EPISODES} validation episodes")
    for instruction in sorted(actions):
        a = np.array(actions[instruction])
        print(f"{instruction:22s} n={len(a):2d} mean={a.mean(0)} std={a.std(0)}")


if __name__ == "__main__":
    main()
