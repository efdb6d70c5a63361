"""Does IFIG's latent code say where the hand and the puck are? (issue 13, session 12)

The controller's reward is the latent distance to its goal picture. It can learn to push a puck to
a goal only if the latent code moves when the puck moves. This script collects exploration frames
as IFIG's explore phase does (uniformly random actions, a fresh seeded training layout every 25
frames; reset seeds from a generator of ``--seed``, so never the fixed evaluation set) together with
the true state (``--layout-steps`` sets how many frames a layout gets), trains the `quick`
preset's beta-VAE on them, and measures on held-out frames of other layouts how well the latent
code z (the encoder mean) predicts each entity's xy:

* a least-squares probe from [1, z, z z^T] (quadratic features) to the xy, fitted on the training
  frames: R^2 per entity and its error in cm on held-out frames; and a k-nearest-neighbour probe
  (the mean xy of the 10 nearest training codes), which a code that is not quadratic in the
  position still passes;
* the same probe from the pixels' colour-mask centroid of that object, as a ceiling where the
  picture shows the object (the probe's error when the picture alone is read perfectly);
* the per-object reconstruction error (ifig_bench.methods.vae.object_reconstruction_errors);
* (session 14) how far the code moves when one object moves: on held-out layouts, the latent
  distance between the picture of a layout and the picture of the same layout with the hand
  moved by ``MOVE`` (10 cm, an instruction's distance), and with the puck moved by as much
  (``latent_shift``). The controller's reward is that distance: if a puck's move shifts the code
  far less than the hand's, the reward cannot see a push.

    python docs/results/tuning/ifig_latent_probe.py OUT.json [--task single] [--frames 5000]
        [--updates 3000,10000] [--betas 1] [--latent-dims 6]

Results go to OUT.json keyed by "beta=..,latent=..,updates=..", written after each VAE (a killed
run keeps what it finished; a rerun skips the keys already there).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ifig_bench.env import PuckArrangementEnv
from ifig_bench.methods.latent_probe import knn_probe
from ifig_bench.methods.vae import FOREGROUND_THRESHOLD, BetaVAE, VAEConfig, object_reconstruction_errors, train_vae
from tasks import spec
from tasks.colours import colour_masks
from tasks.layout import Layout

LAYOUT_STEPS = 25  # IFIGConfig.explore_layout_steps (session 7's choice)


def collect(task: str, backend: str, frames: int, seed: int,
            layout_steps: int = LAYOUT_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` (image, state) pairs of random exploration, a fresh training layout every
    ``layout_steps`` frames."""
    env = PuckArrangementEnv(task=task, backend=backend, include_image=True)
    rng = np.random.default_rng([seed, 1])
    images = np.zeros((frames, 48, 48, 3), np.uint8)
    states = np.zeros((frames, 6), np.float32)
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    since = 0
    for k in range(frames):
        images[k], states[k] = obs["image"], obs["state"]
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        since += 1
        if terminated or truncated or since >= layout_steps:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            since = 0
    env.close()
    return images, states


def quadratic(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, np.float64)
    i, j = np.triu_indices(z.shape[1])
    return np.concatenate([np.ones((len(z), 1)), z, z[:, i] * z[:, j]], axis=1)


def probe(train_x, train_y, test_x, test_y) -> dict:
    """Least squares from quadratic features of x to y (xy of one entity): R^2 and error in cm."""
    coef, *_ = np.linalg.lstsq(quadratic(train_x), train_y, rcond=None)
    pred = quadratic(test_x) @ coef
    residual = ((pred - test_y) ** 2).sum()
    total = ((test_y - test_y.mean(0)) ** 2).sum()
    return {"r2": float(1 - residual / total),
            "error_cm": float(100 * np.linalg.norm(pred - test_y, axis=1).mean()),
            "spread_cm": float(100 * np.linalg.norm(test_y - test_y.mean(0), axis=1).mean())}


def centroids(images: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Colour-mask centroid (row, col) of object ``name`` per image, and whether it is visible."""
    masks = colour_masks(images)[name]
    out = np.zeros((len(images), 2))
    seen = masks.reshape(len(images), -1).sum(1) >= 5
    for k in np.flatnonzero(seen):
        out[k] = np.argwhere(masks[k]).mean(0)
    return out, seen


#: How far latent_shift moves one object (m): the distance an instruction moves its entity.
MOVE = spec.GOAL_DISTANCE


def moved_pairs(task: str, backend: str, count: int, seed: int) -> np.ndarray:
    """(count, 3, 48, 48, 3) uint8: per held-out layout, its picture, the picture with the hand
    moved by MOVE and the picture with the task's first object (the blue puck) moved by MOVE (a
    random direction each, redrawn until the layout is valid)."""
    env = PuckArrangementEnv(task=task, backend=backend, include_image=True)
    rng = np.random.default_rng([seed, 9])
    puck = spec.get_task(task).objects[0]
    out = []
    while len(out) < count:
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        names = spec.get_task(task).state_names
        base = {n: obs["state"][2 * i: 2 * i + 2].tolist() for i, n in enumerate(names)}
        images = [obs["image"]]
        for name in ("hand", puck):
            for _ in range(50):
                angle = rng.uniform(0, 2 * np.pi)
                xy = np.asarray(base[name]) + MOVE * np.array([np.cos(angle), np.sin(angle)])
                try:
                    layout = Layout.from_positions(task, {**base, name: xy.tolist()})
                    moved, _ = env.reset(seed=0, options={"layout": layout.to_dict()})
                except ValueError:
                    continue
                images.append(moved["image"])
                break
        if len(images) == 3:
            out.append(np.stack(images))
    env.close()
    return np.stack(out)


def latent_shift(vae, pairs: np.ndarray) -> dict:
    """Mean latent distance from each layout's code to its hand-moved and puck-moved codes, and
    their ratio (puck / hand)."""
    z = vae.encode(pairs.reshape(-1, *pairs.shape[2:])).reshape(len(pairs), 3, -1)
    hand = np.linalg.norm(z[:, 1] - z[:, 0], axis=1)
    puck = np.linalg.norm(z[:, 2] - z[:, 0], axis=1)
    return {"hand": float(hand.mean()), "puck": float(puck.mean()), "puck_over_hand": float(puck.mean() / hand.mean()),
            "pairs": len(pairs)}


class SymmetricForegroundVAE(BetaVAE):
    """The foreground-weighted beta-VAE (VAEConfig.foreground_weight) whose weight also covers the
    pixels where the reconstruction, not the picture, differs from the background: painting puck
    colour on the table costs as much as leaving a puck out. Tried in session 12, not adopted."""

    def reconstruction_loss(self, recon, x):
        squared = (recon - x).pow(2)
        foreground = (x - self.background).abs().amax(1, keepdim=True) > FOREGROUND_THRESHOLD
        foreground |= (recon.detach() - self.background).abs().amax(1, keepdim=True) > FOREGROUND_THRESHOLD
        return (squared * (1.0 + (self.config.foreground_weight - 1.0) * foreground.float())).flatten(1).sum(1)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("--task", default="single")
    parser.add_argument("--backend", default="mujoco")
    parser.add_argument("--frames", type=int, default=5000)
    parser.add_argument("--held-out", type=int, default=1000)
    parser.add_argument("--updates", default="3000")
    parser.add_argument("--betas", default="1")
    parser.add_argument("--latent-dims", default="6")
    parser.add_argument("--symmetric", action="store_true",
                        help="weight also the pixels where the reconstruction, not the picture, is foreground")
    parser.add_argument("--foreground-weights", default="1",
                        help="weights of the pixels that differ from the table (1: the plain loss)")
    parser.add_argument("--layout-steps", type=int, default=LAYOUT_STEPS,
                        help="training frames per layout (held-out frames keep 25)")
    parser.add_argument("--object-weight", type=float, default=1.0,
                        help="extra weight of the pixels that show a puck or the landmark (VAEConfig.object_weight)")
    parser.add_argument("--encoder-readout", default="paper",
                        help="what the latent heads read (VAEConfig.encoder_readout): paper or keypoints")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    started = time.time()
    cache = args.out.with_suffix(".frames.npz")  # the frames, reused by a rerun with more settings
    if cache.exists():
        saved = np.load(cache)
        images, states, test_images, test_states = (saved[k] for k in ("images", "states", "test_images",
                                                                       "test_states"))
    else:
        images, states = collect(args.task, args.backend, args.frames, args.seed, args.layout_steps)
        test_images, test_states = collect(args.task, args.backend, args.held_out, args.seed + 1000)
        np.savez_compressed(cache, images=images, states=states, test_images=test_images,
                            test_states=test_states)
    print(f"collected {len(images)} + {len(test_images)} frames in {time.time() - started:.0f} s", flush=True)
    pairs_cache = args.out.with_suffix(".pairs.npz")
    if pairs_cache.exists():
        pairs = np.load(pairs_cache)["pairs"]
    else:
        pairs = moved_pairs(args.task, args.backend, 100, args.seed + 2000)
        np.savez_compressed(pairs_cache, pairs=pairs)
    objects = spec.get_task(args.task).objects
    entities = {"hand": slice(0, 2), objects[0]: slice(2, 4), objects[1]: slice(4, 6)}
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    ceiling = {}
    for name, cols in entities.items():
        mask_name = "arm" if name == "hand" else name
        c_train, seen_train = centroids(images, mask_name)
        c_test, seen_test = centroids(test_images, mask_name)
        ceiling[name] = {**probe(c_train[seen_train], states[seen_train, cols], c_test[seen_test],
                                 test_states[seen_test, cols]),
                         "visible_fraction": float(seen_test.mean())}
    results["pixels_ceiling"] = ceiling
    results["data"] = {"task": args.task, "backend": args.backend, "frames": args.frames,
                       "held_out": args.held_out, "layout_steps": args.layout_steps, "seed": args.seed}
    args.out.write_text(json.dumps(results, indent=1))
    print("ceiling", json.dumps(ceiling), flush=True)
    for beta in [float(b) for b in args.betas.split(",")]:
        for latent in [int(d) for d in args.latent_dims.split(",")]:
            for updates, weight in [(int(u), float(w)) for u in args.updates.split(",")
                                    for w in args.foreground_weights.split(",")]:
                key = f"beta={beta},latent={latent},updates={updates}"
                if weight != 1.0:
                    key += f",foreground_weight={weight}" + (",symmetric" if args.symmetric else "")
                if args.object_weight != 1.0:
                    key += f",object_weight={args.object_weight}"
                if args.encoder_readout != "paper":
                    key += f",encoder_readout={args.encoder_readout}"
                if key in results and "latent_shift" in results[key]:
                    continue
                torch.manual_seed(args.seed)
                config = replace(VAEConfig(), beta=beta, latent_dim=latent, foreground_weight=weight,
                                 object_weight=args.object_weight, encoder_readout=args.encoder_readout)
                vae = (SymmetricForegroundVAE if args.symmetric and weight != 1.0 else BetaVAE)(config)
                vae.set_background(images)
                t0 = time.time()
                train_vae(vae, images, updates, np.random.default_rng([args.seed, 2]))
                z, z_test = vae.encode(images), vae.encode(test_images)
                results[key] = {
                    "seconds": time.time() - t0,
                    "probe": {name: probe(z, states[:, cols], z_test, test_states[:, cols])
                              for name, cols in entities.items()},
                    "knn_probe": {name: knn_probe(z, states[:, cols], z_test, test_states[:, cols])
                                  for name, cols in entities.items()},
                    "reconstruction": object_reconstruction_errors(vae, test_images[:256], objects),
                    "latent_shift": latent_shift(vae, pairs),
                }
                args.out.write_text(json.dumps(results, indent=1))
                print(key, json.dumps(results[key]["probe"]), json.dumps(results[key]["knn_probe"]),
                      json.dumps(results[key]["latent_shift"]), flush=True)


if __name__ == "__main__":
    main()
