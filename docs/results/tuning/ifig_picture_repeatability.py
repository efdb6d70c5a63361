"""How far apart in IFIG's latent code are two pictures of the same state? (issue 13, session 15)

The latent reward is a function of the picture, the critic's input of the state. Where two
pictures of one state (hand and pucks at the same place) differ, the reward varies in a way a
state cannot tell, and a goal picture (rendered from a reset) and the same state reached by
moving differ. This script measures it with a finished IFIG run's VAE: on ``LAYOUTS`` layouts of
a seeded training stream (never the evaluation set), the picture of the layout as reset (the hand
placed), against the picture after the hand was reset 12 cm away and driven back by the env's own
actions (one route that keeps 8 cm from every puck), both at the same hand target; the latent
distance between the two, the hand's true offset between them (mm), and for scale the latent
distance for the hand moved 1 cm and 2 cm (from resets). Writes OUT.png beside OUT.json: the four
pairs farthest apart in latent distance (reset picture above, driven picture below).

``pixels_differ``: the share of pixels whose colour differs by more than 0.1 (of 1) in some channel
between the two pictures, needing no VAE; BACKEND (optional) renders on another engine than the
run's (the latent figures then use a MuJoCo-trained VAE on that engine's pictures: read the
pixel figure there).

    python docs/results/tuning/ifig_picture_repeatability.py RUN OUT.json [LAYOUTS] [BACKEND]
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
from ifig_bench.methods.vae import BetaVAE
from tasks import spec
from tasks.layout import Layout, sample_layout

SEED = 27_182
DETOUR = 0.12


def reset_to(env, task, positions, seed):
    try:
        layout = Layout.from_positions(task, positions)
        return env.reset(seed=seed, options={"layout": layout.to_dict()})[0]
    except ValueError:
        return None


def main() -> None:
    run, out_path = Path(sys.argv[1]), Path(sys.argv[2])
    layouts = int(sys.argv[3]) if len(sys.argv) > 3 else 40
    torch.set_num_threads(1)
    config = json.loads((run / "config.json").read_text())
    task = config["task"]
    backend = sys.argv[4] if len(sys.argv) > 4 else config["backend"]
    pointer = json.loads((run / "checkpoints" / "vae.json").read_text())["folder"]
    vae, _ = BetaVAE.load(run / "checkpoints" / pointer / "vae.pt")
    env = gym.make(ENV_ID, task=task, backend=backend, include_image=True)
    rng = np.random.default_rng(SEED)
    pucks = spec.get_task(task).pucks
    rows, pairs, tried = [], [], 0
    while len(rows) < layouts and tried < 50 * layouts:
        tried += 1
        layout = sample_layout(task, rng)
        hand = np.asarray(layout.hand, np.float64)
        angle = rng.uniform(0.0, 2 * np.pi)
        away = spec.HAND_WORKSPACE.clip(hand + DETOUR * np.array([np.cos(angle), np.sin(angle)]))
        route = np.linspace(away, hand, 20)
        if min(np.linalg.norm(route - np.asarray(layout.position(p)), axis=1).min() for p in pucks) < 0.09:
            continue
        base = layout.to_dict()
        placed = reset_to(env, task, base, tried)
        near = [reset_to(env, task, {**base, "hand": (hand + d * np.array([1.0, 0.0])).tolist()}, tried)
                for d in (0.01, 0.02)]
        start = reset_to(env, task, {**base, "hand": away.tolist()}, tried)
        if placed is None or start is None or any(n is None for n in near):
            continue
        obs = start
        for _ in range(40):  # drive the hand back: each action moves the command by 0.02 * a m
            delta = hand - np.asarray(obs["state"][:2], np.float64)
            obs, _, terminated, truncated, _ = env.step(np.clip(delta / 0.02, -1.0, 1.0).astype(np.float32))
            if terminated or truncated:
                break
        if terminated or truncated:
            continue
        z = vae.encode(np.stack([placed["image"], obs["image"], near[0]["image"], near[1]["image"]]))
        state_gap = np.asarray(obs["state"], np.float64) - np.asarray(placed["state"], np.float64)
        pairs.append((placed["image"], obs["image"]))
        differ = np.abs(placed["image"].astype(np.int16) - obs["image"].astype(np.int16)).max(axis=-1) > 25.5
        rows.append({"latent_same_state": float(np.linalg.norm(z[1] - z[0])), "pixels_differ": float(differ.mean()),
                     "hand_offset_mm": 1000 * float(np.linalg.norm(state_gap[:2])),
                     "objects_offset_mm": 1000 * float(np.abs(state_gap[2:]).max()),
                     "latent_hand_1cm": float(np.linalg.norm(z[2] - z[0])),
                     "latent_hand_2cm": float(np.linalg.norm(z[3] - z[0]))})
    env.close()
    keys = rows[0].keys()
    out = {"run": str(run), "task": task, "backend": backend, "layouts": len(rows),
           "vae": {"latent_dim": vae.config.latent_dim, "foreground_weight": vae.config.foreground_weight,
                   "object_weight": getattr(vae.config, "object_weight", 1.0)},
           "mean": {k: float(np.mean([r[k] for r in rows])) for k in keys},
           "median": {k: float(np.median([r[k] for r in rows])) for k in keys},
           "rows": rows}
    out_path.write_text(json.dumps(out, indent=1))
    worst = np.argsort([r["latent_same_state"] for r in rows])[::-1][:4]
    grid = np.concatenate([np.concatenate(pairs[k], axis=0) for k in worst], axis=1)
    import matplotlib.pyplot as plt
    plt.imsave(out_path.with_suffix(".png"), np.kron(grid, np.ones((4, 4, 1), np.uint8)))
    print(json.dumps({"layouts": len(rows), "mean": out["mean"], "median": out["median"]}, indent=1))


if __name__ == "__main__":
    main()
