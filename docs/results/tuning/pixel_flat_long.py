"""Pixel Flat (the paper's observation: the 48x48 image and the instruction) with the oracle's
demonstrations and the cloning term, scored on validation episodes after every quarter. MuJoCo,
reset seeds 500000+ (never the fixed evaluation set), TASK_SPEC-protocol tuning (docs/methods.md,
"Pixel Flat + demos + BC: tuning on validation episodes").

    python docs/results/tuning/pixel_flat_long.py TASK STEPS SEED [FIELD=VALUE ...]
    python docs/results/tuning/pixel_flat_long.py score TASK MODEL_ZIP

The first form trains as `run --method pixel-flat-demo-bc` does at `quick` (the same config, env
wrappers, demonstrations and FastSAC), with overrides: FIELD=VALUE sets a PixelFlatConfig field
(numbers only, e.g. learning_rate=1e-3, image_shift=4), utd=U the updates per env step (quick: 0.25),
reward_scale=R multiplies the reward SAC learns from (the paper's Pixel Flat: 1), learning_starts=N
(quick: 1,000), checkpoint_every=N (default a quarter of STEPS), pretrain_bc=N: before SAC, the
actor (its CNN and FC) trained by cloning alone for N updates on the demonstrations
(behaviour_cloning.clone_actor, as pixel_flat_bc_only.py; learning rate pretrain_lr=L, default 1e-3,
images shifted as the config's image_shift says), then scored as a checkpoint at 0 env steps. The
oracle's episodes are rendered once per (task, seed, episodes) and cached in $DEMO_CACHE (default
/tmp): every variant of one seed learns from the same ones. Writes
docs/results/tuning/pixel_flat_<task>_<steps>_s<seed>[_<field><value>...].json after every
checkpoint (a killed run keeps what it had finished). The second form scores a saved model (e.g. a
run's checkpoint) on the same validation episodes and prints the row.
"""

import json
import os
import pickle
import sys
import time
from pathlib import Path

import torch
from gt_flat_long import record_checkpoint  # this folder
from gt_hier_high_level import VALIDATION_EPISODES, VALIDATION_SEED  # this folder: the same episodes
from gt_hier_high_level import validate as validate_policy
from gymnasium.wrappers import TransformReward

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.behaviour_cloning import clone_actor
from ifig_bench.methods.demonstrations import (
    DEMONSTRATION_SEED_OFFSET,
    STEPS_PER_FLAT_DEMONSTRATION,
    add_demonstrations,
    collect_demonstrations,
)
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, FlatOracle, PixelFlatConfig
from ifig_bench.methods.sac import act_deterministic, utd_schedule

METHOD = "pixel-flat-demo-bc"
LEARNING_STARTS = 1_000  # quick's Pixel Flat
UTD = 0.25  # quick's Pixel Flat


def validate(task, model, first_seed=VALIDATION_SEED):
    """The validation score of a Pixel Flat policy (gt_hier_high_level.validate: the same episodes),
    or its score on the episodes from another reset seed."""
    observe = IMAGE_INSTRUCTION.select
    return validate_policy(task, lambda obs, info, reset=False: None if reset
                           else act_deterministic(model, observe(obs, info)), include_image=True,
                           first_seed=first_seed)


def demonstrations(env, task, seed, episodes):
    """The oracle's episodes for (task, seed), rendered once and cached outside the repository."""
    cache = Path(os.environ.get("DEMO_CACHE", "/tmp")) / f"pixel_flat_demos_{task}_s{seed}_{episodes}.pkl"
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    shown = collect_demonstrations(env, FlatOracle(task, IMAGE_INSTRUCTION.state_from), episodes,
                                   seed + DEMONSTRATION_SEED_OFFSET)
    cache.write_bytes(pickle.dumps(shown, protocol=pickle.HIGHEST_PROTOCOL))
    return shown


def score(task, model_zip):
    torch.set_num_threads(1)
    model = FastSAC.load(model_zip, device="cpu", custom_objects={"buffer_size": 1})
    start = time.time()
    row = {"model": str(model_zip), "validation": f"reset seeds {VALIDATION_SEED}+, {VALIDATION_EPISODES} episodes",
           **validate(task, model), "wall_s": round(time.time() - start)}
    print(json.dumps(row), flush=True)


def main():
    if sys.argv[1] == "score":
        return score(sys.argv[2], sys.argv[3])
    task, steps, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    c = get_method(METHOD).trainer().config
    overrides = dict(arg.split("=", 1) for arg in sys.argv[4:])
    suffix = "".join(f"_{k}{v}" for k, v in overrides.items())
    utd = float(overrides.pop("utd", UTD))
    reward_scale = float(overrides.pop("reward_scale", 1.0))
    learning_starts = int(overrides.pop("learning_starts", LEARNING_STARTS))
    checkpoint_every = int(overrides.pop("checkpoint_every", steps // 4))
    pretrain_bc = int(overrides.pop("pretrain_bc", 0))
    pretrain_lr = float(overrides.pop("pretrain_lr", 1e-3))
    suffix = suffix.replace(f"_checkpoint_every{checkpoint_every}", "")
    numbers = {k: int(v) if k in ("demonstrations", "image_shift") else float(v) for k, v in overrides.items()}
    c = PixelFlatConfig(**{**c.to_dict(), **numbers})
    env = IMAGE_INSTRUCTION.training_env(make_env(task, "mujoco", True), demonstrations=True)
    episodes = min(c.demonstrations, steps // STEPS_PER_FLAT_DEMONSTRATION)
    start = time.time()
    shown = demonstrations(env, task, seed, episodes)  # the task's own rewards, as cached
    if reward_scale != 1.0:  # as the run's TransformReward gives them to the buffer
        env = TransformReward(env, lambda r: reward_scale * r)
        shown.transitions = [(o, n, a, reward_scale * r, d, i) for o, n, a, r, d, i in shown.transitions]
    env.reset(seed=seed)
    train_freq, gradient_steps = utd_schedule(utd)
    model = FastSAC(IMAGE_INSTRUCTION.sb3_policy, env, learning_rate=c.learning_rate,
                    buffer_size=steps + shown.decisions, learning_starts=learning_starts,
                    batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, train_freq=train_freq,
                    gradient_steps=gradient_steps, policy_kwargs=c.policy_kwargs(), seed=seed, device="cpu",
                    verbose=0, demonstration_bc=c.demonstration_bc, image_shift=c.image_shift)
    add_demonstrations(model, shown)
    model.demonstration_rows = shown.decisions
    path = Path(__file__).parent / f"pixel_flat_{task}_{steps}_s{seed}{suffix}.json"
    out = {"method": METHOD, "task": task, "steps": steps, "seed": seed, "config": c.to_dict(), "utd": utd,
           "reward_scale": reward_scale, "learning_starts": learning_starts,
           "pretrain_bc": pretrain_bc, "pretrain_lr": pretrain_lr,
           "validation": f"reset seeds {VALIDATION_SEED}+, {VALIDATION_EPISODES} episodes",
           "demonstrations": {"episodes": episodes, **shown.summary(), "wall_s": round(time.time() - start)},
           "checkpoints": []}
    trained_s = 0.0  # training only (cloning included), not validation
    if pretrain_bc:
        start = time.time()
        loss = clone_actor(model, shown.decisions, pretrain_bc, pretrain_lr, c.image_shift)
        trained_s += time.time() - start
        row = {"env_steps": 0, "updates": 0, "cloning_updates": pretrain_bc, "bc_loss": round(loss, 4),
               "wall_s": round(trained_s), **validate(task, model)}
        record_checkpoint(out, path, row, model)
    while model.num_timesteps < steps:
        start = time.time()
        model.learn(checkpoint_every, reset_num_timesteps=False)
        trained_s += time.time() - start
        row = {"env_steps": model.num_timesteps, "updates": int(model._n_updates), "wall_s": round(trained_s),
               **validate(task, model)}
        record_checkpoint(out, path, row, model)


if __name__ == "__main__":
    main()
