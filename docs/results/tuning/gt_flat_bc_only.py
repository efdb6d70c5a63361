"""Diagnostic (session 32): can the paper's observation [state; L(l)] imitate the scripted oracle?
GT Flat's actor (256-256, the frozen learning rate) trained by behaviour cloning alone (squared error
of its deterministic action against the oracle's) on EPISODES oracle episodes on training layouts
(reset seeds from 1,000,000, as a run's seed 0 draws them), scored on the validation episodes (reset
seeds 500000+, never the evaluation set) after half and all of UPDATES updates. No RL, no critic.

    python docs/results/tuning/gt_flat_bc_only.py TASK EPISODES UPDATES

Writes docs/results/tuning/gt_flat_bc_only_<task>_<episodes>_<updates>.json.
"""

import json
import sys
import time
from pathlib import Path

import torch
from gt_flat_long import validate  # this folder: the same validation episodes

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.behaviour_cloning import CLONING_BATCH as BATCH
from ifig_bench.methods.behaviour_cloning import clone_actor
from ifig_bench.methods.demonstrations import DEMONSTRATION_SEED_OFFSET, store_demonstrations
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.flat_sac import FlatOracle, StateInstructionObservation, state_instruction
from tasks import spec


def main():
    task, episodes, updates = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(1)
    torch.manual_seed(0)
    c = get_method("gt-flat").trainer().config
    env = StateInstructionObservation(make_env(task, "mujoco", False))
    model = FastSAC("MlpPolicy", env, buffer_size=episodes * spec.MAX_EPISODE_STEPS, learning_rate=c.learning_rate,
                    policy_kwargs=c.policy_kwargs(), seed=0, device="cpu")
    shown = store_demonstrations(model, env, FlatOracle(task), episodes, DEMONSTRATION_SEED_OFFSET)
    path = Path(__file__).parent / f"gt_flat_bc_only_{task}_{episodes}_{updates}.json"
    out = {"task": task, "episodes": episodes, "demonstrations": shown, "batch": BATCH,
           "learning_rate": c.learning_rate, "checkpoints": []}
    start = time.time()

    def checkpoint(k, loss):  # the clock runs on through validation, as it always did here
        row = {"updates": k, "bc_loss": round(loss, 4), "wall_s": round(time.time() - start),
               **validate(task, model, state_instruction)}
        out["checkpoints"].append(row)
        path.write_text(json.dumps(out, indent=1))
        print(json.dumps(row), flush=True)

    # behaviour_cloning's own Adam at the model's learning rate: the same steps as the actor's (FastSAC's
    # foreach Adam is bit-identical to the per-tensor one: tests/test_fast_sac.py)
    clone_actor(model, shown["decisions"], updates, c.learning_rate, every=updates // 2, on_every=checkpoint)


if __name__ == "__main__":
    main()
