"""What GT Hier's target-form high level asks for on ARM instructions (session 12): on the
validation layouts (reset seeds 500000+, never the fixed evaluation set) whose instruction is an
ARM one, its deterministic first action: how often it picks the hand, and the offset from the
hand's start it asks for (reach 0.3 m times the action's first two coordinates), mean +- std over
layouts, beside the instruction's true offset. The right action is the same on every layout.

    python docs/results/tuning/gt_hier_arm_actions.py RUN_DIR [BACKEND]

RUN_DIR: a finished single-task gt-hier run with its checkpoints (the last high-level one is read).
"""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.methods import get_method
from ifig_bench.methods.gt_hier import ground_truth
from ifig_bench.methods.sac import act_deterministic
from ifig_bench.methods.state_coordinates import movable_objects

VALIDATION_SEED, LAYOUTS = 500_000, 300


def main():
    torch.set_num_threads(1)
    run, backend = Path(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "mujoco"
    reach = get_method("gt-hier").trainer().config.high_target_reach
    folder = sorted((run / "checkpoints").glob("high-*"))[-1]
    high = SAC.load(folder / "high_level.zip", device="cpu", custom_objects={"buffer_size": 1})
    env = gym.make("ifig_bench/PuckArrangement-v0", task="single", backend=backend, include_image=False)
    movable = len(movable_objects("single"))
    rows: dict[str, list] = {}
    for k in range(LAYOUTS):
        obs, info = env.reset(seed=VALIDATION_SEED + k)
        if not info["instruction"].startswith("ARM"):
            continue
        action = act_deterministic(high, np.concatenate([ground_truth(obs), obs["instruction"]]).astype(np.float32))
        true = np.asarray(info["goals"]["hand"]) - obs["state"][:2]
        rows.setdefault(info["instruction"], []).append(
            [float(np.argmax(action[2:2 + movable]) == 0), *(reach * action[:2]), *true])
    print(f"{folder}: {backend}, ARM instructions of {LAYOUTS} validation layouts")
    for instruction, r in sorted(rows.items()):
        r = np.asarray(r)
        print(f"{instruction:16s} {len(r):3d} layouts  picks the hand {100 * r[:, 0].mean():5.1f} %  "
              f"asks ({100 * r[:, 1].mean():6.1f}, {100 * r[:, 2].mean():6.1f}) +- "
              f"({100 * r[:, 1].std():4.1f}, {100 * r[:, 2].std():4.1f}) cm  "
              f"true ({100 * r[:, 3].mean():6.1f}, {100 * r[:, 4].mean():6.1f}) cm")


if __name__ == "__main__":
    main()
