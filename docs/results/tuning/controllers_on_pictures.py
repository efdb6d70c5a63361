"""GT Hier's and IFIG's controllers on the same fixed goals (issue 13: the paper compares IFIG's
controller error with GT Hier's, 0.9 times).

IFIG's controller is measured at the end of its Skew-Fit phase on `ifig.picture_goal_set`: GT
Hier's fixed controller goals that a picture can show (the hand 8.5 cm behind a moved puck, not
6 cm). This script measures a finished GT Hier run's controller on those same goals, in the same
true centimetres, and prints both rows side by side.

    python docs/results/tuning/controllers_on_pictures.py GT_HIER_RUN IFIG_RUN [OUT.json]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.methods.goal_choosing import GoalReachingController
from ifig_bench.methods.gt_hier import evaluate_controller
from ifig_bench.methods.ifig import picture_goal_set
from ifig_bench.methods.sac import load_goal_controller
from ifig_bench.methods.state_coordinates import movable_indices


def main() -> None:
    gt_run, ifig_run = Path(sys.argv[1]), Path(sys.argv[2])
    config = json.loads((gt_run / "config.json").read_text())
    task, backend = config["task"], config["backend"]
    pointer = json.loads((gt_run / "checkpoints" / "controller.json").read_text())
    model = load_goal_controller(gt_run / "checkpoints" / pointer["folder"] / "controller.zip")
    index = movable_indices(task)
    controller = GoalReachingController(model, achieved=lambda code: code[index])
    env = gym.make(ENV_ID, task=task, backend=backend, include_image=True)
    try:
        goals, _ = picture_goal_set(env)
        gt = evaluate_controller(controller, env, goals)
    finally:
        env.close()
    ifig = json.loads((ifig_run / "controller_evaluation.json").read_text())
    out = {"task": task, "backend": backend, "gt_hier_run": str(gt_run), "ifig_run": str(ifig_run),
           "gt_hier": gt, "ifig": ifig,
           "ratio_ifig_over_gt_hier": {k: ifig[k]["final_distance_cm"] / gt[k]["final_distance_cm"]
                                       for k in gt if k in ifig}}
    text = json.dumps(out, indent=1)
    print(text)
    if len(sys.argv) > 3:
        Path(sys.argv[3]).write_text(text)


if __name__ == "__main__":
    main()
