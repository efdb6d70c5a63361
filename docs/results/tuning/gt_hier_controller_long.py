"""GT Hier's controller (the frozen configuration) trained past `quick`'s 30k steps: does it learn
to push pucks with more experience, and at what budget? MuJoCo; the controller is scored after
every chunk on gt_hier.controller_goal_set (the fixed goals `metrics.json` reports: final distance
of the moved object, hand goals and puck goals apart; a measurement, no choice is made on it).

    python docs/results/tuning/gt_hier_controller_long.py TASK STEPS SEED [CHUNK] [SAVE_DIR]

Trains as GTHierTrainer._phase_controller does (StateGoalEnv, FastSAC + HER "future", the
GTHierConfig values, quick's learning starts and update-to-data ratio), with a replay buffer as
large as STEPS. Writes docs/results/tuning/gt_hier_controller_<task>_<steps>_s<seed>.json after every
CHUNK steps (default 30,000), so a killed run keeps what it had finished. After every chunk it also
scores the controller under the oracle high level on validation episodes (gt_hier_high_level.py,
form "oracle": reset seeds 500000+, never the fixed evaluation set; what a perfect high level
could get from this controller, next to Still's score on the same episodes), and with SAVE_DIR
saves the controller there (controller_<steps>.zip; not committed: large).
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from gt_hier_high_level import oracle_policy, validate  # this folder: the validation episodes

from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.fast_sac import FastHerReplayBuffer, FastSAC
from ifig_bench.methods.goal_choosing import GoalReachingController
from ifig_bench.methods.gt_hier import (
    GTHierConfig,
    GTHierTrainer,
    StateGoalEnv,
    controller_goal_set,
    evaluate_controller,
)
from ifig_bench.methods.sac import utd_schedule
from tasks import spec


def main():
    task, steps, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    chunk = int(sys.argv[4]) if len(sys.argv) > 4 else 30_000
    save_dir = Path(sys.argv[5]) if len(sys.argv) > 5 else None
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    c, quick = GTHierConfig(), get_preset("quick").budget("gt-hier", task).controller
    env = StateGoalEnv(make_env(task, "mujoco", False), seed=int(np.random.default_rng([seed, 12, 0]).integers(2**31)),
                       path_length=c.path_length, paths_per_reset=c.goals_per_episode,
                       max_goal_distance=c.controller_goal_distance)
    train_freq, gradient_steps = utd_schedule(quick.utd)
    model = FastSAC("MultiInputPolicy", env, learning_rate=c.learning_rate, buffer_size=steps,
                    learning_starts=quick.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.controller_gamma,
                    train_freq=train_freq, gradient_steps=gradient_steps, replay_buffer_class=FastHerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition,
                                          "goal_selection_strategy": "future"},
                    policy_kwargs={"net_arch": list(c.controller_net)}, seed=seed, device="cpu", verbose=0)
    achieved = GTHierTrainer(c).achieved(task)
    evaluation_env, goals = make_env(task, "mujoco", False), controller_goal_set(task)
    path = Path(__file__).parent / f"gt_hier_controller_{task}_{steps}_s{seed}.json"
    out = {"task": task, "steps": steps, "seed": seed, "config": c.to_dict(),
           "learning_starts": quick.learning_starts, "utd": quick.utd,
           "measured_on": f"gt_hier.controller_goal_set({task!r}): {len(goals)} goals",
           "oracle_validation": "gt_hier_high_level.py form oracle: reset seeds 500000+, 60 episodes",
           "still_validation": validate(task, lambda obs, info, reset=False: None if reset
                                        else np.zeros(spec.ACTION_DIM, np.float32)),
           "checkpoints": []}
    start = time.time()
    while model.num_timesteps < steps:
        model.learn(min(chunk, steps - model.num_timesteps), reset_num_timesteps=False)
        controller = GoalReachingController(model, achieved=achieved)
        figures = evaluate_controller(controller, evaluation_env, goals, c.path_length)
        row = {"env_steps": model.num_timesteps, "wall_s": round(time.time() - start),
               **{kind: {k: round(v, 2) if isinstance(v, float) else v for k, v in f.items()}
                  for kind, f in figures.items()},
               "oracle": validate(task, oracle_policy(task, controller, c))}
        if save_dir is not None:
            save_dir.mkdir(parents=True, exist_ok=True)
            model.save(save_dir / f"controller_{model.num_timesteps}.zip")
        out["checkpoints"].append(row)
        path.write_text(json.dumps(out, indent=1))
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
