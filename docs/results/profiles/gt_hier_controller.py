"""cProfile of GT Hier's controller phase (SB3 SAC + HER on StateGoalEnv), as in docs/results/speed.md.

    MUJOCO_GL=egl python docs/results/profiles/gt_hier_controller.py
"""

import cProfile
import pstats
import time

import torch
from stable_baselines3 import SAC, HerReplayBuffer

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.gt_hier import StateGoalEnv

WARM_UP, PROFILED = 600, 2000


def main():
    torch.set_num_threads(1)
    env = StateGoalEnv(make_env("single", "mujoco", False), seed=0)
    model = SAC("MultiInputPolicy", env, learning_rate=1e-3, buffer_size=30_000, learning_starts=500, batch_size=64,
                gamma=0.95, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                policy_kwargs={"net_arch": [256, 256]}, seed=0, device="cpu")
    model.learn(WARM_UP)
    profile, start = cProfile.Profile(), time.time()
    profile.enable()
    model.learn(PROFILED, reset_num_timesteps=False)
    profile.disable()
    print(f"{(time.time() - start) / PROFILED * 1000:.1f} ms per env step (one update each)")
    pstats.Stats(profile).sort_stats("cumulative").print_stats(45)


if __name__ == "__main__":
    main()
