"""Which object a trained GT Hier high level moves, by instruction family, and how far the
instructed object's targets lie from its goal: a diagnosis on validation episodes (reset seeds
500000+, never the fixed evaluation set), on the engine the run trained on.

    python docs/results/tuning/gt_hier_entity_choices.py RUN_DIR [RUN_DIR ...]

RUN_DIR: a finished GT Hier or GT Hier + relabel run of either task (its controller and final high
level checkpoints). Prints one JSON line per run: per family, the share of decisions that picked
each movable object; per episode and family, the mean distance (cm) from the instructed object's
goal of the targets the decisions that picked it asked for (NaN: none did), and the final error:
the episode's, the mean over the instruction's scored objects, so under an ARM instruction with
the pucks untouched the hand's distance is twice it (single task) or three times it (multi).
Outputs kept: gt_hier_entity_choices_single.jsonl, gt_hier_entity_choices_multi.jsonl.
"""

import json
import sys
from pathlib import Path

import numpy as np
import torch

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.goal_choosing import GoalReachingController, HierarchicalPolicy
from ifig_bench.methods.gt_hier import ground_truth
from ifig_bench.methods.sac import load_goal_controller
from ifig_bench.methods.state_coordinates import movable_objects
from tasks import spec
from tasks.instructions import parse_instruction

VALIDATION_SEED = 500_000
VALIDATION_EPISODES = 60


class RecordingGoals:
    """A TargetGoals that records, per decision, the object it moves and that object's target."""

    def __init__(self, goals):
        self.goals, self.choices = goals, []
        self.uses_start = goals.uses_start

    def __call__(self, code, action, start=None):
        self.choices.append(self.goals.target(code, action, start))
        return self.goals(code, action, start=start)


def diagnose(run_dir: Path) -> dict:
    config = json.loads((run_dir / "config.json").read_text())
    task, method = config["task"], config["method"]
    trainer = get_method(method).trainer()
    folder = run_dir / "checkpoints"
    controller_zip = sorted(folder.glob("controller-*"))[-1] / "controller.zip"
    controller = GoalReachingController(load_goal_controller(controller_zip), achieved=trainer.achieved(task))
    high = FastSAC.load(sorted(folder.glob("high-*"))[-1] / "high_level.zip", device="cpu")
    goals = RecordingGoals(trainer.goal_map(task))
    policy = HierarchicalPolicy(ground_truth, controller, high, goals, trainer.config.path_length)
    names = movable_objects(task)
    picks, targets, finals = {}, {}, {}
    env = make_env(task, config["backend"], False)
    for k in range(VALIDATION_EPISODES):
        obs, info = env.reset(seed=VALIDATION_SEED + k)
        policy.reset(obs, info)
        goals.choices = []
        for _ in range(spec.MAX_EPISODE_STEPS):
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            if terminated or truncated:
                break
        instruction = parse_instruction(info["instruction"], task)
        counts = picks.setdefault(instruction.family, dict.fromkeys(names, 0))
        for entity, _ in goals.choices:
            counts[names[entity]] += 1
        moved = names.index(instruction.moved_object)
        goal = np.asarray(info["goals"][instruction.moved_object], np.float64)
        asked = [100 * float(np.linalg.norm(t - goal)) for e, t in goals.choices if e == moved]
        targets.setdefault(instruction.family, []).append(round(float(np.mean(asked)), 2) if asked else float("nan"))
        finals.setdefault(instruction.family, []).append(round(float(info["error_cm"]), 2))
    env.close()
    shares = {f: {n: round(c / max(1, sum(v.values())), 3) for n, c in v.items()} for f, v in picks.items()}
    return {"run": str(run_dir), "method": method, "backend": config["backend"], "seed": config["seed"],
            "picks": shares, "target_cm": targets, "final_cm": finals}


if __name__ == "__main__":
    torch.set_num_threads(1)
    for folder in sys.argv[1:]:
        print(json.dumps(diagnose(Path(folder))), flush=True)
