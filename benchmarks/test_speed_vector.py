"""Vector-env throughput: gymnasium's AsyncVectorEnv with 2 workers against 1, per engine.

Workers start with forkserver (GL contexts do not survive fork); each renders its own image.
On a 2-core machine the ideal speed-up is 2x; the gap is inter-process transfer and the
engines' own threads.
"""

from __future__ import annotations

import numpy as np
import pytest

from ifig_bench.vector import make_vector_env
from tasks import spec


@pytest.mark.parametrize("num_envs", [1, 2])
@pytest.mark.benchmark(group="vector env step, 48x48 image")
def test_async_vector_env_step(benchmark, backend_name, num_envs):
    envs = make_vector_env(num_envs, task="multi", backend=backend_name, include_image=True)
    try:
        envs.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (400, num_envs, spec.ACTION_DIM)).astype(np.float32)
        counter = iter(range(10**9))

        def call():
            observation, *_ = envs.step(actions[next(counter) % len(actions)])
            return observation

        benchmark.extra_info.update({
            "subject": "ifig_bench", "operation": "vector_step", "engine": backend_name, "num_envs": num_envs,
            "env_steps_per_call": num_envs, "frames_per_call": num_envs,
            "sim_seconds_per_call": num_envs * spec.STEP_SECONDS, "context": "forkserver",
        })
        observation = benchmark.pedantic(call, rounds=60, warmup_rounds=3)
        assert observation["image"].shape == (num_envs, spec.CAMERA.height, spec.CAMERA.width, 3)
    finally:
        envs.close()
