"""IFIG's meta-controller trained past `quick`'s 1,000 decisions on a finished run's frozen VAE and
controller: does it learn with more decisions, and at what budget? MuJoCo, validation episodes
(reset seeds 500000+, never the fixed evaluation set; gt_hier_high_level.validate), the frozen
configuration (IFIGConfig, quick's learning starts and update-to-data ratio for the meta phase).

    python docs/results/tuning/ifig_meta_long.py IFIG_RUN DECISIONS SEED [CHUNK] [JSON_EXTRA]

JSON_EXTRA (optional): {"lr": x} the meta-controller's SAC learning rate (IFIGConfig: the paper's
5e-3); {"gamma": g} its discount; {"step": s} IFIGConfig.meta_goal_step (the largest latent step
from the episode's first encoding, a fraction of the latent box's width per dimension); {"subspace": k}
(session 14) the goal is the episode's first encoding plus a step in the span of the k principal
directions of the controller's own goal steps (SubspaceGoals). Writes
docs/results/tuning/ifig_meta_<task>_<decisions>_s<seed>[_extra].json after every CHUNK decisions
(default 1,000), so a killed run keeps what it had finished.
"""

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from gt_hier_high_level import VALIDATION_EPISODES, VALIDATION_SEED, validate  # this folder: the same episodes
from gymnasium import spaces

from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.goal_choosing import GoalReachingController, HierarchicalPolicy
from ifig_bench.methods.ifig import IFIGConfig, latent_encoder, meta_controller_env
from ifig_bench.methods.sac import load_goal_controller, utd_schedule
from ifig_bench.methods.vae import BetaVAE


class SubspaceGoals:
    """goal = clip(start + sum_j scale_j a_j v_j, low, high), a in [-1, 1]^k: v_j the k principal
    directions of the controller's training goal steps (goal picture's code minus the code of the
    frame its path started from, every Skew-Fit path with a picture goal), scale_j twice the
    spread of those steps along v_j. The zero action keeps the scene as it began; every action is
    a step of the kind the controller learnt to make (one object moved)."""

    uses_start = True

    def __init__(self, steps: np.ndarray, k: int, low, high):
        _, _, vt = np.linalg.svd(np.asarray(steps, np.float64), full_matrices=False)
        self.basis = vt[:k].astype(np.float32)
        self.scale = (2.0 * (steps @ vt[:k].T).std(axis=0)).astype(np.float32)
        self.low, self.high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (k,), np.float32)

    def __call__(self, code, action, start=None) -> np.ndarray:
        step = (self.scale * np.clip(np.asarray(action, np.float32), -1.0, 1.0)) @ self.basis
        return np.clip(np.asarray(start, np.float32) + step, self.low, self.high).astype(np.float32)


def controller_goal_steps(folder: Path) -> np.ndarray:
    """Each Skew-Fit path's goal step in the final VAE's code (pool.npz: its re-encoded latents and
    the (frame, next frame, goal) log; a path's first row is where its goal index changes)."""
    saved = np.load(folder / "pool.npz")
    log, z = saved["transitions"], saved["latents"]
    first = np.r_[True, log[1:, 2] != log[:-1, 2]]
    return z[log[first, 2]] - z[log[first, 0]]


def main():
    run, decisions, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    chunk = int(sys.argv[4]) if len(sys.argv) > 4 else 1_000
    extra = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    torch.set_num_threads(1)
    config = json.loads((run / "config.json").read_text())
    task = config["task"]
    pointer = json.loads((run / "checkpoints" / "skewfit.json").read_text())
    folder = run / "checkpoints" / pointer["folder"]
    vae, bounds = BetaVAE.load(folder / "vae.pt")  # (before session 12 this overwrote ``extra``)
    low, high = np.asarray(bounds["low"], np.float32), np.asarray(bounds["high"], np.float32)
    controller = GoalReachingController(load_goal_controller(folder / "controller.zip"))
    c, quick = IFIGConfig(), get_preset("quick").budget("ifig").meta
    if "step" in extra:
        c = replace(c, meta_goal_step=float(extra["step"]))
    goal_map = c.goal_map(low, high)
    if "subspace" in extra:
        goal_map = SubspaceGoals(controller_goal_steps(folder), int(extra["subspace"]), low, high)
    torch.manual_seed(seed)
    env = meta_controller_env(make_env(task, "mujoco", True), vae, controller, low, high, goal_steps=c.path_length,
                              goals_per_episode=c.goals_per_episode, goal_map=goal_map)
    env.reset(seed=int(np.random.default_rng([seed, 6]).integers(2**31)))
    train_freq, gradient_steps = utd_schedule(quick.utd)
    meta = FastSAC("MlpPolicy", env, learning_rate=extra.get("lr", c.learning_rate), buffer_size=decisions + 1,
                   learning_starts=quick.learning_starts, batch_size=c.batch_size, tau=c.tau,
                   gamma=extra.get("gamma", c.gamma),
                   train_freq=train_freq, gradient_steps=gradient_steps, policy_kwargs={"net_arch": list(c.meta_net)},
                   seed=seed, device="cpu", verbose=0)
    suffix = "".join(f"_{k}{v}" for k, v in extra.items())
    path = Path(__file__).parent / f"ifig_meta_{task}_{decisions}_s{seed}{suffix}.json"
    out = {"run": str(run), "task": task, "decisions": decisions, "seed": seed, "extra": extra, "config": c.to_dict(),
           "learning_starts": quick.learning_starts, "utd": quick.utd,
           "validation": f"reset seeds {VALIDATION_SEED}+, {VALIDATION_EPISODES} episodes", "checkpoints": []}
    start = time.time()
    while meta.num_timesteps < decisions:
        meta.learn(min(chunk, decisions - meta.num_timesteps), reset_num_timesteps=False)
        policy = HierarchicalPolicy(latent_encoder(vae), controller, meta, goal_map, c.path_length)

        def act(obs, info, reset=False):
            if reset:
                policy.reset(obs, info)
                return None
            return policy.act(obs, info)

        row = {"decisions": meta.num_timesteps, "wall_s": round(time.time() - start),
               **validate(task, act, include_image=True)}
        out["checkpoints"].append(row)
        path.write_text(json.dumps(out, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
