"""Engine-side speed: our env on every backend beside the raw engines and the stock envs.

Groups compare like with like: within a group every row does the same simulated work per
call (``sim_seconds_per_call`` in extra_info), so the ratios in pytest-benchmark's table are
the ratios that matter. Rounds are fixed (pedantic) so the suite takes a few minutes on 2
cores; with ``--benchmark-disable`` each body runs once, as a test.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ifig_bench  # noqa: F401
from backends.registry import make_backend
from benchmarks.extra_info import engine_extra_info
from ifig_bench.env import ENV_ID
from ifig_bench.methods.reference import OraclePolicy
from tasks import spec

TASK = "multi"  # two pucks: the heavier scene
#: Rounds per operation; step rounds + warm-up stay under one 250-step episode, so the env
#: loop and the raw loop follow the same trajectory without a reset in between.
ROUNDS = {"reset": 20, "step": 150, "step_image": 60, "render": 60, "episode": 3, "stock": 30}


def _first_episode():
    from tasks.evaluation_set import evaluation_set

    return evaluation_set(TASK)[0]


def _actions(count: int = 500) -> np.ndarray:
    """A random walk of the hand: the same actions for our env and for the raw engine."""
    return np.random.default_rng(0).uniform(-1, 1, (count, spec.ACTION_DIM)).astype(np.float32)


class SteppingLoop:
    """One env step per call from the first evaluation episode; resets if an episode ends."""

    def __init__(self, env):
        self.env = env
        self.actions = _actions()
        self.k = 0
        self.options = _first_episode().reset_options()
        env.reset(options=self.options)

    def __call__(self):
        _, _, terminated, truncated, _ = self.env.step(self.actions[self.k % len(self.actions)])
        self.k += 1
        if terminated or truncated:
            self.env.reset(options=self.options)


class RawSteppingLoop:
    """The raw engine driven along the same commands as SteppingLoop: command, then step."""

    def __init__(self, backend, raw_step):
        layout = _first_episode().layout
        backend.set_layout(layout)
        command, self.targets = np.array(layout.hand), []
        for action in _actions():
            command = spec.HAND_WORKSPACE.clip(command + spec.ACTION_SCALE * action)
            self.targets.append(command)
        self.raw_step = raw_step
        self.k = 0

    def __call__(self):
        self.raw_step(self.targets[self.k % len(self.targets)])
        self.k += 1


@pytest.fixture
def make_env():
    made = []

    def factory(backend: str, include_image: bool):
        env = gym.make(ENV_ID, task=TASK, backend=backend, include_image=include_image)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.mark.benchmark(group="reset")
def test_reset(benchmark, backend_name, make_env):
    env = make_env(backend_name, include_image=False)
    seeds = iter(range(10**6))
    benchmark.extra_info.update(engine_extra_info(env.unwrapped.backend, "ifig_bench", "reset"))
    benchmark.pedantic(lambda: env.reset(seed=next(seeds)), rounds=ROUNDS["reset"], warmup_rounds=2)


@pytest.mark.benchmark(group="step 0.1 s, no image")
def test_step_without_image(benchmark, backend_name, make_env):
    env = make_env(backend_name, include_image=False)
    benchmark.extra_info.update(engine_extra_info(env.unwrapped.backend, "ifig_bench", "step", env_steps=1,
                                                  sim_seconds=spec.STEP_SECONDS))
    benchmark.pedantic(SteppingLoop(env), rounds=ROUNDS["step"], warmup_rounds=5)


@pytest.mark.benchmark(group="step 0.1 s, with 48x48 image")
def test_step_with_image(benchmark, backend_name, make_env):
    env = make_env(backend_name, include_image=True)
    benchmark.extra_info.update(engine_extra_info(env.unwrapped.backend, "ifig_bench", "step_image", env_steps=1,
                                                  frames=1, sim_seconds=spec.STEP_SECONDS))
    benchmark.pedantic(SteppingLoop(env), rounds=ROUNDS["step_image"], warmup_rounds=3)


@pytest.mark.benchmark(group="render 48x48")
def test_render(benchmark, backend_name, make_env):
    env = make_env(backend_name, include_image=True)
    env.reset(seed=0)
    backend = env.unwrapped.backend
    benchmark.extra_info.update(engine_extra_info(backend, "ifig_bench", "render", frames=1))
    image = benchmark.pedantic(backend.render, rounds=ROUNDS["render"], warmup_rounds=3)
    assert image.shape == (spec.CAMERA.height, spec.CAMERA.width, 3)


@pytest.mark.benchmark(group="oracle episode, 250 steps")
def test_oracle_episode(benchmark, backend_name, make_env):
    """Reset, then 250 steps under the Oracle (it holds still once the instruction is done)."""
    env = make_env(backend_name, include_image=False)
    policy = OraclePolicy(TASK)
    seeds = iter(range(10**6))

    def episode():
        observation, info = env.reset(seed=next(seeds))
        policy.reset(observation, info)
        for _ in range(spec.MAX_EPISODE_STEPS):
            observation, _, _, _, info = env.step(policy.act(observation, info))

    benchmark.extra_info.update(engine_extra_info(
        env.unwrapped.backend, "ifig_bench", "episode", env_steps=spec.MAX_EPISODE_STEPS,
        sim_seconds=spec.MAX_EPISODE_STEPS * spec.STEP_SECONDS))
    benchmark.pedantic(episode, rounds=ROUNDS["episode"], warmup_rounds=0)


# -- anchors: the raw engines on the same scenes ------------------------------------------------

@pytest.mark.benchmark(group="step 0.1 s, no image")
def test_raw_engine_step(benchmark, backend_name):
    backend = make_backend(backend_name, TASK, render=False)
    try:
        anchors = backend.anchors() if hasattr(backend, "anchors") else {}
        if "raw_step" not in anchors:
            pytest.skip(f"backend {backend_name!r} has no raw-engine anchor")
        loop = RawSteppingLoop(backend, anchors["raw_step"])
        benchmark.extra_info.update(engine_extra_info(backend, "raw", "raw_step", sim_seconds=spec.STEP_SECONDS))
        benchmark.pedantic(loop, rounds=ROUNDS["step"], warmup_rounds=5)
    finally:
        backend.close()


@pytest.mark.benchmark(group="render 48x48")
def test_raw_engine_render(benchmark, backend_name):
    backend = make_backend(backend_name, TASK, render=True)
    try:
        anchors = backend.anchors() if hasattr(backend, "anchors") else {}
        if "raw_render" not in anchors:
            pytest.skip(f"backend {backend_name!r} has no raw-render anchor")
        backend.set_layout(_first_episode().layout)
        benchmark.extra_info.update(engine_extra_info(backend, "raw", "raw_render", frames=1))
        benchmark.pedantic(anchors["raw_render"], rounds=ROUNDS["render"], warmup_rounds=3)
    finally:
        backend.close()


# -- anchors: the stock envs -----------------------------------------------------------------

@pytest.mark.benchmark(group="step 0.1 s, no image")
def test_stock_metaworld_push(benchmark):
    """metaworld's push-v3 (5 x 2.5 ms per step): 8 steps = 0.1 s of simulated time."""
    import metaworld  # noqa: F401  (registers Meta-World/*)
    import mujoco

    env = gym.make("Meta-World/MT1", env_name="push-v3")
    try:
        env.reset(seed=0)
        base = env.unwrapped
        sim_per_step = base.frame_skip * base.model.opt.timestep
        steps = int(round(spec.STEP_SECONDS / sim_per_step))
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, 4)).astype(np.float32)

        def call():
            for action in actions:
                env.step(action)

        benchmark.extra_info.update({
            "subject": "stock", "operation": "stock_step", "engine": "mujoco", "engine_version": mujoco.__version__,
            "stock_env": "metaworld push-v3", "dt": float(base.model.opt.timestep), "substeps": int(base.frame_skip),
            "sim_seconds_per_call": steps * sim_per_step, "env_steps_per_call": steps, "frames_per_call": 0,
        })
        benchmark.pedantic(call, rounds=ROUNDS["stock"], warmup_rounds=2)
    finally:
        env.close()


def _robosuite_lift(camera: bool):
    import robosuite

    kwargs = dict(robots="Sawyer", has_renderer=False, use_camera_obs=camera, reward_shaping=True,
                  has_offscreen_renderer=camera, control_freq=20, ignore_done=True)
    if camera:
        kwargs.update(camera_names="agentview", camera_heights=spec.CAMERA.height, camera_widths=spec.CAMERA.width)
    return robosuite.make("Lift", **kwargs)


@pytest.mark.parametrize("camera", [False, True], ids=["no-image", "48x48-camera"])
def test_stock_robosuite_lift(benchmark, camera):
    """robosuite's stock Lift with the Sawyer at 20 Hz: 2 steps = 0.1 s of simulated time."""
    import mujoco
    import robosuite

    benchmark.group = "step 0.1 s, with 48x48 image" if camera else "step 0.1 s, no image"
    env = _robosuite_lift(camera)
    try:
        env.reset()
        steps = int(round(spec.STEP_SECONDS * env.control_freq))
        low, high = env.action_spec
        actions = np.random.default_rng(0).uniform(low, high, (steps, len(low)))

        def call():
            for action in actions:
                env.step(action)

        benchmark.extra_info.update({
            "subject": "stock", "operation": "stock_step_image" if camera else "stock_step", "engine": "robosuite",
            "engine_version": robosuite.__version__, "mujoco_version": mujoco.__version__,
            "stock_env": "robosuite Lift (Sawyer)",
            "dt": float(env.model_timestep), "substeps": int(round(1 / (env.control_freq * env.model_timestep))),
            "sim_seconds_per_call": steps / env.control_freq, "env_steps_per_call": steps,
            "frames_per_call": steps if camera else 0,
            "image_size": f"{spec.CAMERA.width}x{spec.CAMERA.height}" if camera else None,
            "render": "robosuite defaults" if camera else None,
        })
        benchmark.pedantic(call, rounds=ROUNDS["stock"] // (2 if camera else 1), warmup_rounds=2)
    finally:
        env.close()
