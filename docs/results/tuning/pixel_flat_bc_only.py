"""Diagnostic (session 34): can the paper's Pixel Flat observation (48x48 image; instruction) imitate
the scripted oracle? Pixel Flat's actor (its CNN 32/64/64 and FC 64-64) trained by behaviour cloning
alone (squared error of its deterministic action against the oracle's) on EPISODES oracle episodes on
training layouts (reset seeds from 1,000,000, as a run's seed 0 draws them), scored on the validation
episodes (reset seeds 500000+, never the evaluation set) after half and all of UPDATES updates. No
RL, no critic: the pixel twin of gt_flat_bc_only.py (same batch, learning rate 1e-3 unless given).
At the end it is also scored on 60 episodes from reset seeds 1,000,000+k: more training-distribution
layouts, not the demonstrated ones (the demonstrations follow the env's seeded stream from
1,000,000, so only the first episode is shared), a second sample beside validation's.

    python docs/results/tuning/pixel_flat_bc_only.py TASK EPISODES UPDATES [FIELD=VALUE ...]

FIELD=VALUE: lr=L (learning rate), shift=P (each sampled image shifted by up to P pixels, DrQ's
random shift: padded by P with its edge pixels, then a random 48x48 crop; 0, the default, is none).
The oracle's episodes come from pixel_flat_long.py's cache ($DEMO_CACHE), rendered once per seed.
Writes docs/results/tuning/pixel_flat_bc_only_<task>_<episodes>_<updates>[_<field><value>...].json.
"""

import json
import sys
import time
from pathlib import Path

import torch
from pixel_flat_long import demonstrations, validate  # this folder: the same episodes and cache

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.behaviour_cloning import CLONING_BATCH as BATCH
from ifig_bench.methods.behaviour_cloning import clone_actor
from ifig_bench.methods.demonstrations import DEMONSTRATION_SEED_OFFSET, add_demonstrations
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION


def main():
    task, episodes, updates = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    options = dict(arg.split("=", 1) for arg in sys.argv[4:])
    learning_rate, shift = float(options.get("lr", 1e-3)), int(options.get("shift", 0))
    torch.set_num_threads(1)
    torch.manual_seed(0)
    c = get_method("pixel-flat").trainer().config
    env = IMAGE_INSTRUCTION.training_env(make_env(task, "mujoco", True), demonstrations=True)
    shown = demonstrations(env, task, 0, episodes)
    model = FastSAC(IMAGE_INSTRUCTION.sb3_policy, env, buffer_size=shown.decisions + 1, learning_rate=learning_rate,
                    policy_kwargs=c.policy_kwargs(), seed=0, device="cpu")
    add_demonstrations(model, shown)  # images channel-first, as the learner's buffer holds them
    suffix = "".join(f"_{k}{v}" for k, v in options.items())
    path = Path(__file__).parent / f"pixel_flat_bc_only_{task}_{episodes}_{updates}{suffix}.json"
    out = {"task": task, "episodes": episodes, "demonstrations": shown.summary(), "batch": BATCH,
           "learning_rate": learning_rate, "shift": shift,
           "checkpoints": []}
    clock = {"trained_s": 0.0, "start": time.time()}  # trained_s: cloning only, not validation

    def checkpoint(k, loss):
        clock["trained_s"] += time.time() - clock["start"]
        row = {"updates": k, "bc_loss": round(loss, 4), "wall_s": round(clock["trained_s"]),
               **validate(task, model)}
        out["checkpoints"].append(row)
        path.write_text(json.dumps(out, indent=1))
        print(json.dumps(row), flush=True)
        clock["start"] = time.time()

    clone_actor(model, shown.decisions, updates, learning_rate, shift, every=updates // 2, on_every=checkpoint)
    out["reset_seeds_1000000"] = validate(task, model, first_seed=DEMONSTRATION_SEED_OFFSET)
    path.write_text(json.dumps(out, indent=1))
    print(json.dumps({"reset_seeds_1000000": out["reset_seeds_1000000"]}), flush=True)


if __name__ == "__main__":
    main()
