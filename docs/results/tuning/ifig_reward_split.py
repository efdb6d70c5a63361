"""How much of IFIG's controller reward is the hand, and how much the puck? (issue 13, session 14)

IFIG's controller is rewarded by minus the latent distance between the picture it sees and its
goal picture. On the fixed goal pictures (``ifig.picture_goal_set``) it takes the hand to about
3 cm of a hand goal but leaves a puck where it was. This script splits the reward of each puck
goal between the two things a puck goal's picture changes, with the VAE of a finished IFIG run:

* ``start``: the latent distance from the start picture to the goal picture;
* ``hand_matched``: from the picture with the hand where the goal puts it and the puck still at
  its start (what the controller gets by moving the hand only);
* ``puck_matched``: from the picture with the puck at its goal and the hand at its start (what it
  gets by pushing the puck and leaving the hand where it was).

Then it runs both controllers toward each goal for one 25-step path and records the latent
distance (that VAE) and the true puck and hand distances at the end: GT Hier's state controller
(which pushes) and IFIG's own. If the pushes of GT Hier's controller end at a smaller latent
distance than IFIG's controller reaches, the reward favours pushing and the pixel controller has
not found it; if not, the reward does not ask for the push. Layouts where the hand cannot stand at
its goal beside the puck's start are left out of ``hand_matched`` (counted): on the fixed goals that
is every one (a 10 cm push puts the picture's hand 8.5 cm behind the moved puck, 1.5 cm from where
the puck starts, closer than a valid layout allows).

    python docs/results/tuning/ifig_reward_split.py IFIG_RUN GT_HIER_RUN OUT.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.methods.goal_choosing import CONTROLLER_PATH_LENGTH, GoalReachingController
from ifig_bench.methods.gt_hier import CONTROLLER_EVAL_SEED
from ifig_bench.methods.ifig import picture_goal_set
from ifig_bench.methods.sac import load_goal_controller
from ifig_bench.methods.state_coordinates import movable_indices, movable_objects, normalise
from ifig_bench.methods.vae import BetaVAE
from tasks.layout import Layout


def picture(env, task: str, positions: dict, seed: int):
    try:
        layout = Layout.from_positions(task, positions)
        obs, _ = env.reset(seed=seed, options={"layout": layout.to_dict()})
    except ValueError:
        return None
    return obs["image"]


def main() -> None:
    ifig_run, gt_run, out_path = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    torch.set_num_threads(1)
    config = json.loads((ifig_run / "config.json").read_text())
    task, backend = config["task"], config["backend"]
    folder = ifig_run / "checkpoints" / json.loads((ifig_run / "checkpoints" / "skewfit.json").read_text())["folder"]
    vae, _ = BetaVAE.load(folder / "vae.pt")
    ifig_controller = GoalReachingController(load_goal_controller(folder / "controller.zip"))
    pointer = json.loads((gt_run / "checkpoints" / "controller.json").read_text())
    index = movable_indices(task)
    gt_model = load_goal_controller(gt_run / "checkpoints" / pointer["folder"] / "controller.zip")
    gt_controller = GoalReachingController(gt_model, achieved=lambda code: code[index])
    names = movable_objects(task)
    env = gym.make(ENV_ID, task=task, backend=backend, include_image=True)
    rows = []
    try:
        goals, pictures = picture_goal_set(env)
        goal_latents = vae.encode(pictures)
        for k, (g, zg) in enumerate(zip(goals, goal_latents)):
            if g.entity == "hand":
                continue
            start_positions = g.layout.to_dict()
            goal_xy = np.asarray(g.goal, np.float64).reshape(-1, 2)
            e = names.index(g.entity)
            hand_goal, puck_goal = goal_xy[0], goal_xy[e]
            start_image = picture(env, task, start_positions, k)
            hand_matched = picture(env, task, {**start_positions, "hand": hand_goal.tolist()}, k)
            puck_matched = picture(env, task, {**start_positions, g.entity: puck_goal.tolist()}, k)
            row = {"goal": k, "entity": g.entity,
                   "puck_start_cm": 100 * float(np.linalg.norm(np.asarray(start_positions[g.entity]) - puck_goal)),
                   "hand_start_cm": 100 * float(np.linalg.norm(np.asarray(start_positions["hand"]) - hand_goal))}
            for name, image in (("start", start_image), ("hand_matched", hand_matched),
                                ("puck_matched", puck_matched)):
                row[name] = None if image is None else float(np.linalg.norm(vae.encode(image) - zg))
            for label, controller, code, goal_code in (
                    ("gt_hier", gt_controller, lambda o: normalise(o["state"]), normalise(g.goal)),
                    ("ifig", ifig_controller, lambda o: vae.encode(o["image"]), zg)):
                obs, _ = env.reset(seed=CONTROLLER_EVAL_SEED + k, options={"layout": g.layout.to_dict()})
                latent = []
                for _ in range(CONTROLLER_PATH_LENGTH):
                    obs, _, terminated, truncated, _ = env.step(controller(code(obs), goal_code))
                    latent.append(float(np.linalg.norm(vae.encode(obs["image"]) - zg)))
                    if terminated or truncated:
                        break
                final = np.asarray(obs["state"], np.float64)[index].reshape(-1, 2)
                row[label] = {"final_latent": latent[-1], "min_latent": min(latent),
                              "puck_cm": 100 * float(np.linalg.norm(final[e] - puck_goal)),
                              "hand_cm": 100 * float(np.linalg.norm(final[0] - hand_goal))}
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        env.close()

    def mean(key, sub=None):
        values = [r[key] if sub is None else r[key][sub] for r in rows]
        values = [v for v in values if v is not None]
        return {"mean": float(np.mean(values)), "n": len(values)}

    summary = {name: mean(name) for name in ("puck_start_cm", "hand_start_cm", "start", "hand_matched", "puck_matched")}
    for label in ("gt_hier", "ifig"):
        summary[label] = {sub: mean(label, sub)["mean"] for sub in ("final_latent", "min_latent", "puck_cm", "hand_cm")}
    out = {"ifig_run": str(ifig_run), "gt_hier_run": str(gt_run), "task": task, "backend": backend,
           "summary": summary, "goals": rows}
    out_path.write_text(json.dumps(out, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
