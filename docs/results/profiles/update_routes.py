"""Session 17: one SAC update (FastSAC) per network size of the project, the exact float32 route
(MKL) against oneDNN's (``matmul_precision="bf16"``, float32-grade on this CPU: fast_sac.py),
interleaved in one process: the fastest and the median of 7 rounds of 100 updates per route. A toy
env of each network's observation width stands in for the engine (only the update is timed).

    python docs/results/profiles/update_routes.py OUT.json
"""

import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from ifig_bench.methods.fast_sac import FastSAC


class Box(gym.Env):
    """Random observations of width ``d``, actions of width ``a``, zero reward."""

    def __init__(self, d: int, a: int):
        self.observation_space = spaces.Box(-1, 1, (d,), np.float32)
        self.action_space = spaces.Box(-1, 1, (a,), np.float32)

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


#: name -> (observation width, action width, hidden layers, batch)
CASES = {"gt-flat (256-256, batch 64)": (20, 2, [256, 256], 64),
         "gt-hier controller (256-256, batch 64)": (18, 2, [256, 256], 64),
         "gt-hier high level (128-128, batch 64)": (22, 4, [128, 128], 64),
         "ifig controller (400-300, batch 256)": (48, 2, [400, 300], 256),
         "ifig meta-controller (128-128, batch 64)": (27, 16, [128, 128], 64)}


def main() -> None:
    torch.set_num_threads(1)
    out = {}
    for name, (d, a, net, batch) in CASES.items():
        model = FastSAC("MlpPolicy", Box(d, a), batch_size=batch, learning_starts=0, buffer_size=2000,
                        policy_kwargs={"net_arch": net}, seed=0, device="cpu")
        model.learn(300)
        times = {"ieee": [], "bf16": []}
        for _ in range(7):
            for precision in times:
                model.matmul_precision = precision
                started = time.perf_counter()
                model.train(100, batch)
                times[precision].append((time.perf_counter() - started) * 10)  # ms per update
        out[name] = {p: {"min_ms": min(v), "median_ms": float(np.median(v))} for p, v in times.items()}
        out[name]["speed_up_min"] = out[name]["ieee"]["min_ms"] / out[name]["bf16"]["min_ms"]
        print(name, json.dumps(out[name]), flush=True)
    with open(sys.argv[1], "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
