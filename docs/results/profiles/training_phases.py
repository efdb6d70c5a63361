"""cProfile split of each method's main SAC phase, stock SB3 vs ours, as in docs/results/speed.md.

    MUJOCO_GL=egl python docs/results/profiles/training_phases.py [STEPS] [METHOD ...]

The models, envs and per-step hooks are benchmarks/test_speed_training.py's (the ``quick``
preset's networks, batch size and update-to-data ratio). Each is warmed up past
``learning_starts``, then ``STEPS`` env steps (default 300) of ``learn`` are profiled. The parts
are cumulative times of the functions that do them (a part nested in another is subtracted from
it); "Python overhead" is what is left of the total.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository root, for benchmarks/

import torch  # noqa: E402

from benchmarks.test_speed_training import CASES, WARM_UP  # noqa: E402

#: part -> function names (file suffix, function) whose cumulative time is the part.
PARTS = {
    "env step": [("dummy_vec_env.py", "step_wait")],
    "render": [("backends/base.py", "render")],
    "VAE encode": [("vae.py", "encode")],
    "acting": [("off_policy_algorithm.py", "_sample_action"), ("fast_sac.py", "_sample_action")],
    "replay sampling": [("buffers.py", "_get_samples"), ("her_replay_buffer.py", "sample"), ("fast_sac.py", "sample")],
    "HER relabel": [("her_replay_buffer.py", "_sample_goals"), ("dummy_vec_env.py", "env_method")],
    "gradient step": [("sac.py", "train"), ("fast_sac.py", "train")],
    "callback": [("callbacks.py", "on_step")],
}
#: part -> parts nested inside it (subtracted so that the parts add up).
NESTED = {"env step": ["render", "VAE encode"], "replay sampling": ["HER relabel"],
          "gradient step": ["replay sampling"]}


def _cumulative(stats: pstats.Stats, names) -> float:
    total = 0.0
    for (filename, _, function), (_, _, _, cumulative, _) in stats.stats.items():
        if any(filename.endswith(suffix) and function == name for suffix, name in names):
            total += cumulative
    return total


def split(stats: pstats.Stats, wall: float) -> dict[str, float]:
    raw = {part: _cumulative(stats, names) for part, names in PARTS.items()}
    # FastSAC.train calls SAC.train only off its fast path, FastSAC._sample_action SB3's only in
    # warm-up (not profiled): no function below is counted twice
    parts = dict(raw)
    for outer, inner in NESTED.items():
        parts[outer] = raw[outer] - sum(raw[i] for i in inner)
    parts["Python overhead"] = wall - sum(parts.values())
    return parts


def profile(method: str, impl: str, steps: int) -> tuple[dict[str, float], float]:
    _, build, _ = CASES[method]
    with tempfile.TemporaryDirectory() as tmp:
        model, env, callback = build(impl, Path(tmp))
        hook = callback if impl == "ours" else None
        try:
            model.learn(WARM_UP, callback=hook)
            profiler = cProfile.Profile()
            start = time.perf_counter()
            profiler.enable()
            model.learn(steps, reset_num_timesteps=False, callback=hook)
            profiler.disable()
            wall = time.perf_counter() - start
        finally:
            env.close()
    return split(pstats.Stats(profiler), wall), wall


def main() -> None:
    torch.set_num_threads(1)
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 300
    methods = sys.argv[2:] or list(CASES)
    parts = list(PARTS) + ["Python overhead"]
    print("| method (phase) | impl | ms per env step | " + " | ".join(parts) + " |")
    print("|---|---|---:|" + "---:|" * len(parts))
    for method in methods:
        for impl in ("stock-sb3", "ours"):
            split_, wall = profile(method, impl, steps)
            cells = " | ".join(f"{1000 * split_[p] / steps:.2f}" for p in parts)
            print(f"| {method} ({CASES[method][0]}) | {impl} | {1000 * wall / steps:.1f} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
