"""How far apart in IFIG's latent code are two pictures of the same state? (issue 13, session 15)

The latent reward is a function of the picture, the critic's input of the state. Where two
pictures of one state (hand and pucks at the same place) differ, the reward varies in a way a
state cannot tell, and a goal picture (rendered from a reset) and the same state reached by
moving differ. This script measures it with a finished IFIG run's VAE: on ``LAYOUTS`` layouts of
a seeded training stream (never the evaluation set), the picture of the layout as reset (the hand
placed), against the picture after the hand was reset 12 cm away and driven back by the env's own
actions (ifig_bench.experiment.picture_repeatability, the conformance test's pairs); the latent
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
import matplotlib.pyplot as plt
import numpy as np
import torch

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.picture_repeatability import DETOUR, differing_pixel_share, pictures_of_one_state
from ifig_bench.methods.vae import BetaVAE
from tasks import spec
from tasks.layout import Layout

SEED = 27_182


def hand_moved_picture(env, placed: dict, dx: float):
    """The picture (from a reset) of ``placed``'s state with the hand ``dx`` m further East, or None
    where that is no valid layout."""
    task = env.unwrapped.task
    definition = spec.get_task(task)
    xy = dict(zip(definition.state_names, np.asarray(placed["state"], np.float64).reshape(-1, 2).tolist()))
    xy["hand"] = [xy["hand"][0] + dx, xy["hand"][1]]
    try:
        layout = Layout.from_positions(task, {name: xy[name] for name in ("hand", *definition.objects)})
    except ValueError:
        return None
    return env.reset(seed=0, options={"layout": layout.to_dict()})[0]["image"]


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
    rows, pairs = [], pictures_of_one_state(env, layouts, SEED, DETOUR)
    for placed, driven in pairs:
        z = vae.encode(np.stack([placed["image"], driven["image"]]))
        zn = [None if (image := hand_moved_picture(env, placed, dx)) is None else vae.encode(image)
              for dx in (0.01, 0.02)]
        state_gap = np.asarray(driven["state"], np.float64) - np.asarray(placed["state"], np.float64)
        rows.append({"latent_same_state": float(np.linalg.norm(z[1] - z[0])),
                     "pixels_differ": differing_pixel_share(placed["image"], driven["image"]),
                     "hand_offset_mm": 1000 * float(np.linalg.norm(state_gap[:2])),
                     "objects_offset_mm": 1000 * float(np.abs(state_gap[2:]).max()),
                     "latent_hand_1cm": None if zn[0] is None else float(np.linalg.norm(zn[0] - z[0])),
                     "latent_hand_2cm": None if zn[1] is None else float(np.linalg.norm(zn[1] - z[0]))})
    env.close()
    keys = rows[0].keys()
    out = {"run": str(run), "task": task, "backend": backend, "layouts": len(rows),
           "vae": {"latent_dim": vae.config.latent_dim, "foreground_weight": vae.config.foreground_weight,
                   "object_weight": getattr(vae.config, "object_weight", 1.0)},
           "mean": {k: float(np.mean([r[k] for r in rows if r[k] is not None])) for k in keys},
           "median": {k: float(np.median([r[k] for r in rows if r[k] is not None])) for k in keys},
           "rows": rows}
    out_path.write_text(json.dumps(out, indent=1))
    worst = np.argsort([r["latent_same_state"] for r in rows])[::-1][:4]
    grid = np.concatenate([np.concatenate([pairs[k][0]["image"], pairs[k][1]["image"]], axis=0) for k in worst], axis=1)
    plt.imsave(out_path.with_suffix(".png"), np.kron(grid, np.ones((4, 4, 1), np.uint8)))
    print(json.dumps({"layouts": len(rows), "mean": out["mean"], "median": out["median"]}, indent=1))


if __name__ == "__main__":
    main()
