"""Does IFIG's latent reward fall as a push goes on? (issue 13, session 15)

A controller rewarded by minus the latent distance to a goal picture learns a push only if that
distance falls, step by step, as the puck nears its goal. This script follows ideal pushes with a
finished IFIG run's VAE: on ``LAYOUTS`` layouts of a seeded training stream (never the evaluation
set), the blue puck's goal 10 cm away in a random direction (spec.GOAL_DISTANCE) with the hand
PICTURE_HAND_BEHIND_PUCK behind it (the goal picture, ifig.goal_picture_layout); then pictures of
the push at its stages: the puck ``d`` cm short of its goal along the push line, the hand behind
it as it would stand while pushing, for d = 10 (the start) down to 0 (the goal picture). For each
d: the mean latent distance to the goal picture, its spread over layouts, and the share of layouts
where it is below the distance one stage earlier (a reward that pays each step of the push); the
true distance of [hand; puck] for comparison (linear in d by construction). A second series moves
only the hand away from its goal by d (the puck at its goal), to compare what a centimetre of hand
and of puck is worth, and a third moves only the puck, past its goal along the push by d (the hand
at its goal; up to 16 cm): does a centimetre of puck still count when the puck is far off?

    python docs/results/tuning/ifig_reward_profile.py RUN OUT.json [LAYOUTS]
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
from ifig_bench.methods.ifig import PICTURE_HAND_BEHIND_PUCK
from ifig_bench.methods.vae import BetaVAE
from tasks import spec
from tasks.layout import Layout, sample_layout

STAGES_CM = (10, 8, 6, 4, 3, 2, 1, 0)
PUCK_ONLY_CM = (16, 12, 10, 8, 6, 4, 2, 1, 0)
PROFILE_SEED = 31_415


def picture(env, task: str, positions: dict, seed: int):
    try:
        layout = Layout.from_positions(task, positions)
        return env.reset(seed=seed, options={"layout": layout.to_dict()})[0]["image"]
    except ValueError:  # not a valid layout (an object out of its region, the hand on a puck)
        return None


def main() -> None:
    run, out_path = Path(sys.argv[1]), Path(sys.argv[2])
    layouts = int(sys.argv[3]) if len(sys.argv) > 3 else 60
    torch.set_num_threads(1)
    config = json.loads((run / "config.json").read_text())
    task, backend = config["task"], config["backend"]
    pointer = json.loads((run / "checkpoints" / "vae.json").read_text())["folder"]
    vae, _ = BetaVAE.load(run / "checkpoints" / pointer / "vae.pt")
    env = gym.make(ENV_ID, task=task, backend=backend, include_image=True)
    rng = np.random.default_rng(PROFILE_SEED)
    push_rows, hand_rows, puck_rows = [], [], []
    tried = 0
    while len(push_rows) < layouts and tried < 20 * layouts:
        tried += 1
        layout = sample_layout(task, rng)
        angle = rng.uniform(0.0, 2 * np.pi)
        direction = np.array([np.cos(angle), np.sin(angle)])
        start = np.asarray(layout.position("blue"), np.float64)
        goal_puck = start + spec.GOAL_DISTANCE * direction
        base = layout.to_dict()

        def at(puck, hand):
            return {**base, "blue": np.asarray(puck).tolist(), "hand": spec.HAND_WORKSPACE.clip(hand).tolist()}

        goal_hand = goal_puck - PICTURE_HAND_BEHIND_PUCK * direction
        pictures = [picture(env, task, at(goal_puck - d / 100 * direction,
                                          goal_puck - d / 100 * direction - PICTURE_HAND_BEHIND_PUCK * direction),
                            seed=tried) for d in STAGES_CM]
        if any(p is None for p in pictures):
            continue
        hand_pictures = [picture(env, task, at(goal_puck, goal_hand - d / 100 * direction), seed=tried)
                         for d in STAGES_CM]
        puck_pictures = [picture(env, task, at(goal_puck + d / 100 * direction, goal_hand), seed=tried)
                         for d in PUCK_ONLY_CM]
        z = vae.encode(np.stack(pictures))
        push_rows.append(np.linalg.norm(z - z[-1], axis=1))
        if all(p is not None for p in hand_pictures):
            zh = vae.encode(np.stack(hand_pictures))
            hand_rows.append(np.linalg.norm(zh - z[-1], axis=1))
        if all(p is not None for p in puck_pictures):
            zp = vae.encode(np.stack(puck_pictures))
            puck_rows.append(np.linalg.norm(zp - z[-1], axis=1))
    env.close()
    push, hand, puck = np.array(push_rows), np.array(hand_rows), np.array(puck_rows)
    falls = (push[:, 1:] < push[:, :-1]).mean(axis=0)
    out = {"run": str(run), "task": task, "backend": backend, "layouts": len(push_rows),
           "hand_only_layouts": len(hand_rows), "stages_cm": list(STAGES_CM),
           "vae": {"latent_dim": vae.config.latent_dim, "foreground_weight": vae.config.foreground_weight,
                   "object_weight": getattr(vae.config, "object_weight", 1.0)},
           "push_latent_distance_mean": push.mean(axis=0).tolist(),
           "push_latent_distance_std": push.std(axis=0).tolist(),
           "push_true_distance_cm": [float(np.sqrt(2) * d) for d in STAGES_CM],
           "push_falls_from_previous_stage": [None] + falls.tolist(),
           "hand_only_latent_distance_mean": hand.mean(axis=0).tolist() if len(hand) else None,
           "puck_only_layouts": len(puck_rows), "puck_only_cm": list(PUCK_ONLY_CM),
           "puck_only_latent_distance_mean": puck.mean(axis=0).tolist() if len(puck) else None,
           "puck_only_latent_distance_std": puck.std(axis=0).tolist() if len(puck) else None}
    out_path.write_text(json.dumps(out, indent=1))
    for k, d in enumerate(STAGES_CM):
        print(f"{d:>3} cm  push {push[:, k].mean():6.2f} +- {push[:, k].std():5.2f}"
              f"  falls {'' if k == 0 else f'{falls[k - 1]:.2f}':>5}"
              f"  hand-only {hand[:, k].mean() if len(hand) else float('nan'):6.2f}")
    for k, d in enumerate(PUCK_ONLY_CM):
        print(f"{d:>3} cm  puck only {puck[:, k].mean():6.2f} +- {puck[:, k].std():5.2f}  ({len(puck)} layouts)")


if __name__ == "__main__":
    main()
