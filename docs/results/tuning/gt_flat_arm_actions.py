"""Where a flat policy on [state; L(l)] sends the hand under the ARM instructions: for each of
the four, 8 validation layouts (reset seeds 500000 + 37 k, never the evaluation set), its
deterministic action over the first 10 steps and where the episode ends (docs/methods.md,
session 23).

    MODEL_DIR=... python docs/results/tuning/gt_flat_long.py ...    (saves a model per checkpoint)
    python docs/results/tuning/gt_flat_arm_actions.py MODEL.zip [TASK]
"""

import sys

import numpy as np
import torch
from gt_hier_high_level import VALIDATION_SEED  # this folder: the validation episodes' reset seeds
from stable_baselines3 import SAC

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.flat_sac import state_instruction
from ifig_bench.methods.sac import act_deterministic
from tasks import spec

LAYOUTS = 8
FIRST_STEPS = 10


def main():
    torch.set_num_threads(1)
    model = SAC.load(sys.argv[1], device="cpu", custom_objects={"buffer_size": 1})
    env = make_env(sys.argv[2] if len(sys.argv) > 2 else "single", "mujoco", False)
    for direction in ["NORTH", "SOUTH", "EAST", "WEST"]:
        first, outcomes = [], []
        for k in range(LAYOUTS):
            obs, info = env.reset(seed=VALIDATION_SEED + 37 * k, options={"instruction": f"ARM {direction} SELF"})
            actions = []
            for t in range(spec.MAX_EPISODE_STEPS):
                action = act_deterministic(model, state_instruction(obs, info))
                actions.append(action)
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            first.append(np.mean(actions[:FIRST_STEPS], axis=0))
            outcomes.append((t + 1, info["success"], {o: round(100 * v, 1) for o, v in info["distances"].items()}))
        print(f"ARM {direction} SELF: mean action over the first {FIRST_STEPS} steps {np.round(np.mean(first, 0), 2)}; "
              f"per layout {np.round(np.asarray(first, np.float64), 2).tolist()}")
        for steps, success, dist in outcomes:
            print(f"   {steps} steps, success {success}, final distance cm {dist}")
    env.close()


if __name__ == "__main__":
    main()
