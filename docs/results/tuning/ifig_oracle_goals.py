"""What IFIG's frozen controller does when it is given the right goal picture (issue 13, session 7).

The meta-controller's job is to imagine the picture an instruction asks for. This script replaces
it by the truth, to split IFIG's error between its two levels: on validation episodes (reset seeds
500000+, never the fixed evaluation set), a second env renders the instruction's goal layout (the
instructed object at its goal, the other puck where it started; for a moved puck the hand 8.5 cm
behind it along the push, as ifig.goal_picture_layout; for ARM the hand at its goal), and the
controller of a finished IFIG run drives toward that picture's encoding for the whole episode.
Two rows:

* ``oracle``: the goal picture for every instruction;
* ``oracle-arm``: the goal picture for ARM instructions, the start picture for the others (what a
  meta-controller that learnt only the ARM instructions and "leave the pucks" could do).

    python docs/results/tuning/ifig_oracle_goals.py IFIG_RUN OUT.json [--episodes 60]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from ifig_bench.evaluation import family_scores
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.goal_choosing import GoalReachingController
from ifig_bench.methods.gt_hier import ControllerGoal
from ifig_bench.methods.ifig import goal_picture_layout
from ifig_bench.methods.sac import load_goal_controller
from ifig_bench.methods.state_coordinates import movable_objects
from ifig_bench.methods.vae import BetaVAE
from tasks import spec
from tasks.layout import Layout

VALIDATION_SEED = 500_000


def goal_layout(env) -> Layout | None:
    """The layout an instruction asks for, as a picture can show it (ifig.goal_picture_layout: the
    instructed object at its goal, the other movable ones where they started); None if no valid
    layout shows it."""
    base = env.unwrapped
    goal = np.concatenate([base.goals[n] if n == base.instruction.moved_object else base.layout.position(n)
                           for n in movable_objects(base.task)])
    return goal_picture_layout(ControllerGoal(base.layout, base.instruction.moved_object, goal), base.task)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--episodes", type=int, default=60)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = json.loads((args.run_dir / "config.json").read_text())
    task, backend = config["task"], config["backend"]
    pointer = json.loads((args.run_dir / "checkpoints" / "skewfit.json").read_text())
    folder = args.run_dir / "checkpoints" / pointer["folder"]
    vae, _ = BetaVAE.load(folder / "vae.pt")
    model = load_goal_controller(folder / "controller.zip")
    controller = GoalReachingController(model)
    env, painter = make_env(task, backend, True), make_env(task, backend, True)
    rows = {"still": [], "oracle": [], "oracle-arm": []}
    skipped = 0
    for k in range(args.episodes):
        obs, _ = env.reset(seed=VALIDATION_SEED + k)
        layout, instruction = env.unwrapped.layout, str(env.unwrapped.instruction)
        target = goal_layout(env)
        if target is None:
            skipped += 1
            continue
        goal_picture = painter.reset(seed=k, options={"layout": target.to_dict()})[0]["image"]
        for row in rows:
            obs, info = env.reset(seed=VALIDATION_SEED + k, options={"layout": layout.to_dict(),
                                                                      "instruction": instruction})
            start = obs["image"]
            arm = instruction.split()[0] == "ARM"
            picture = goal_picture if row == "oracle" or (row == "oracle-arm" and arm) else start
            z_goal = vae.encode(picture)
            for _ in range(spec.MAX_EPISODE_STEPS):
                action = np.zeros(2, np.float32) if row == "still" else controller(vae.encode(obs["image"]), z_goal)
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            rows[row].append((info["instruction"], info["error_cm"], info["success"]))
    env.close()
    painter.close()
    out = {"run": str(args.run_dir), "task": task, "backend": backend,
           "validation": f"reset seeds {VALIDATION_SEED}+, {args.episodes} episodes ({skipped} without a goal picture)"}
    for row, episodes in rows.items():
        out[row] = {"error_cm": round(float(np.mean([e for _, e, _ in episodes])), 2),
                    "success": round(100 * float(np.mean([s for *_, s in episodes])), 1),
                    "per_family": {f: [round(v["error_cm"], 2), round(v["success_rate"], 1), v["episodes"]]
                                   for f, v in family_scores(task, episodes).items()}}
    args.out.write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
