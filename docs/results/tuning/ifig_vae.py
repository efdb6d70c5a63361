"""IFIG's beta-VAE on exploration frames: does it draw the pucks? (issue 13, session 7)

Trains the VAE of the `quick` preset (3,000 updates, latent 6, batch 64) on the 5,000 exploration
frames of an IFIG run (its explore checkpoint, training layouts only) for each beta given, and
writes per beta the per-object reconstruction error on the held-out frames the VAE phase uses,
and how often the reconstruction shows the blue puck (>= 5 blue pixels) where the frame shows it,
with the distance between the two blue centroids (pixels).

    python docs/results/tuning/ifig_vae.py RUN_DIR OUT.json --betas 20,5,2,1 [--updates 3000]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ifig_bench.methods.vae import BetaVAE, VAEConfig, object_reconstruction_errors, train_vae
from tasks.colours import colour_masks


def blue_agreement(vae: BetaVAE, images: np.ndarray) -> dict:
    recon = vae.decode(vae.encode(images))
    shown, drawn, gaps = 0, 0, []
    for real, fake in zip(images, recon):
        a, b = colour_masks(real)["blue"], colour_masks(fake)["blue"]
        if a.sum() < 5:
            continue
        shown += 1
        if b.sum() >= 5:
            drawn += 1
            ca, cb = np.argwhere(a).mean(0), np.argwhere(b).mean(0)
            gaps.append(float(np.linalg.norm(ca - cb)))
    return {"frames_showing_blue": shown, "reconstructions_drawing_blue": drawn,
            "blue_centroid_gap_px": float(np.mean(gaps)) if gaps else None}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--betas", default="20,5,2,1")
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    images = np.load(next((args.run_dir / "checkpoints").glob("explore-*")) / "images.npz")["images"]
    rng = np.random.default_rng([args.seed, 2])  # the VAE phase's held-out frames
    held_out = images[rng.choice(len(images), size=min(256, len(images) // 5), replace=False)]
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    for beta in [float(b) for b in args.betas.split(",")]:
        if str(beta) in results:
            continue
        torch.manual_seed(args.seed)
        vae = BetaVAE(replace(VAEConfig(), beta=beta))
        started = time.time()
        train_vae(vae, images, args.updates, np.random.default_rng([args.seed, 2]))
        results[str(beta)] = {"updates": args.updates, "seconds": time.time() - started,
                              "objects": object_reconstruction_errors(vae, held_out),
                              "blue": blue_agreement(vae, held_out)}
        args.out.write_text(json.dumps(results, indent=1))
        print(beta, json.dumps(results[str(beta)]["blue"]), flush=True)


if __name__ == "__main__":
    main()
