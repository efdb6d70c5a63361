"""Vector envs over worker processes.

GL contexts (MuJoCo's EGL, Bullet's renderer) do not survive ``fork``, so workers start with
``forkserver`` (or ``spawn``): each builds its own engine and renderer from a picklable factory.
"""

from __future__ import annotations

import functools

import gymnasium as gym

from ifig_bench.env import ENV_ID

CONTEXTS = ("forkserver", "spawn")


def make_env(task: str = "single", backend: str = "mujoco", include_image: bool = True, **kwargs) -> gym.Env:
    """``gymnasium.make`` of the env; a module-level function so worker processes can unpickle it."""
    import ifig_bench  # noqa: F401  (registers the env id in a fresh worker)

    return gym.make(ENV_ID, task=task, backend=backend, include_image=include_image, **kwargs)


def make_vector_env(num_envs: int, task: str = "single", backend: str = "mujoco", include_image: bool = True,
                    context: str = "forkserver", **kwargs) -> gym.vector.AsyncVectorEnv:
    """``num_envs`` copies of the env stepping in parallel worker processes."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be at least 1, got {num_envs}")
    if context not in CONTEXTS:
        raise ValueError(f"unknown start method {context!r}; allowed: {', '.join(CONTEXTS)} (fork breaks GL contexts)")
    factory = functools.partial(make_env, task=task, backend=backend, include_image=include_image, **kwargs)
    return gym.vector.AsyncVectorEnv([factory] * num_envs, context=context)
