"""GT Flat (the paper's observation, the frozen configuration) trained past `quick`'s 50k steps,
scored on validation episodes after every quarter: what budget would it need? MuJoCo, reset seeds
500000+ (never the fixed evaluation set), TASK_SPEC-protocol tuning (docs/methods.md).

    python docs/results/tuning/gt_flat_long.py TASK STEPS SEED [METHOD [FIELD=VALUE ...]]

METHOD: gt-flat (default), gt-flat-goal or gt-flat-relabel (the paper's observation with hindsight
instruction relabelling). FIELD=VALUE overrides a GTFlatConfig field (numbers only, e.g. gamma=0.95
instruction_relabel_fraction=0.5; demonstrations=N puts N oracle episodes in the replay before learning, as
GTFlatConfig.demonstrations does in a run, and demonstration_bc=W weights a behaviour-cloning term on
them); episode_steps=N cuts training episodes at N steps (validation keeps 250);
checkpoint_every=N validates every N steps (default a quarter of STEPS). Writes
docs/results/tuning/<method>_<task>_<steps>_s<seed>[_<field><value>...].json after every checkpoint
(a killed run keeps what it had finished).
"""

import json
import os
import sys
import time
from pathlib import Path

import torch
from gt_hier_high_level import VALIDATION_EPISODES, VALIDATION_SEED  # this folder: the same episodes
from gt_hier_high_level import validate as validate_policy
from gymnasium.wrappers import TimeLimit, TransformReward

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.demonstrations import (
    DEMONSTRATION_SEED_OFFSET,
    STEPS_PER_FLAT_DEMONSTRATION,
    store_demonstrations,
)
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.flat_sac import (
    FlatOracle,
    GTFlatConfig,
    StateInstructionGoalObservation,
    StateInstructionObservation,
    state_instruction,
    state_instruction_goal,
)
from ifig_bench.methods.instruction_relabel import StartLayoutInfo
from ifig_bench.methods.sac import act_deterministic
from tasks import spec

LEARNING_STARTS = 5_000  # quick's


def validate(task, model, select):
    """The validation score of a flat policy (gt_hier_high_level.validate: the same episodes)."""
    return validate_policy(task, lambda obs, info, reset=False: None if reset
                           else act_deterministic(model, select(obs, info)))


def record_checkpoint(out: dict, path: Path, row: dict, model) -> None:
    """``row`` appended to ``out``'s checkpoints, ``out`` written to ``path`` (a killed run keeps what it
    had finished) and printed; with $MODEL_DIR the model saved there too (outside the repository)."""
    out["checkpoints"].append(row)
    path.write_text(json.dumps(out, indent=1))
    print(json.dumps(row), flush=True)
    if os.environ.get("MODEL_DIR"):
        model.save(Path(os.environ["MODEL_DIR"]) / f"{path.stem}_{model.num_timesteps}.zip")


def main():
    task, steps, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    method = sys.argv[4] if len(sys.argv) > 4 else "gt-flat"
    wrap, select = {"gt-flat": (StateInstructionObservation, state_instruction),
                    "gt-flat-relabel": (StateInstructionObservation, state_instruction),
                    "gt-flat-goal": (StateInstructionGoalObservation, state_instruction_goal)}[method]
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    c = get_method(method).trainer().config
    overrides = dict(arg.split("=", 1) for arg in sys.argv[5:])
    suffix = "".join(f"_{k}{v}" for k, v in overrides.items())
    episode_steps = int(overrides.pop("episode_steps", spec.MAX_EPISODE_STEPS))
    checkpoint_every = int(overrides.pop("checkpoint_every", steps // 4))
    suffix = suffix.replace(f"_checkpoint_every{checkpoint_every}", "")
    numbers = {k: int(v) if k == "demonstrations" else float(v) for k, v in overrides.items()}
    c = GTFlatConfig(**{**c.to_dict(), "net_arch": tuple(c.net_arch), **numbers})
    buffer = c.replay_buffer(task)
    env = wrap(make_env(task, "mujoco", False))
    if buffer:
        env = StartLayoutInfo(env)
    env = TransformReward(env, lambda r: c.reward_scale * r)
    if episode_steps < spec.MAX_EPISODE_STEPS:  # shorter training episodes: more layouts per step
        env = TimeLimit(env, episode_steps)
    env.reset(seed=seed)
    demonstrations = min(c.demonstrations, steps // STEPS_PER_FLAT_DEMONSTRATION)
    model = FastSAC("MlpPolicy", env, learning_rate=c.learning_rate,
                    buffer_size=steps + demonstrations * spec.MAX_EPISODE_STEPS, learning_starts=LEARNING_STARTS,
                    batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, train_freq=1, gradient_steps=1,
                    policy_kwargs=c.policy_kwargs(), seed=seed, device="cpu", verbose=0,
                    demonstration_bc=c.demonstration_bc, **buffer)
    shown = ({"episodes": demonstrations,
              **store_demonstrations(model, env, FlatOracle(task), demonstrations, seed + DEMONSTRATION_SEED_OFFSET)}
             if demonstrations else None)
    model.demonstration_rows = shown["decisions"] if shown else 0
    path = Path(__file__).parent / f"{method.replace('-', '_')}_{task}_{steps}_s{seed}{suffix}.json"
    out = {"method": method, "task": task, "steps": steps, "seed": seed, "config": c.to_dict(),
           "learning_starts": LEARNING_STARTS, "training_episode_steps": episode_steps,
           "validation": f"reset seeds {VALIDATION_SEED}+, {VALIDATION_EPISODES} episodes", "demonstrations": shown,
           "checkpoints": []}
    start = time.time()
    while model.num_timesteps < steps:
        model.learn(checkpoint_every, reset_num_timesteps=False)
        row = {"env_steps": model.num_timesteps, "wall_s": round(time.time() - start), **validate(task, model, select)}
        record_checkpoint(out, path, row, model)


if __name__ == "__main__":
    main()
