"""The gymnasium env on the MuJoCo reference backend: API, episode ends, faults, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ifig_bench  # noqa: F401
from backends.base import BackendUnavailable
from ifig_bench.env import ENV_ID
from tasks import spec

SINGLE_LAYOUT = {"hand": [0.0, 0.42], "blue": [-0.05, 0.60], "landmark": [0.10, 0.60]}


@pytest.fixture(scope="module")
def env():
    env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=False)
    yield env
    env.close()


def test_registered_with_spec_time_limit():
    assert gym.spec(ENV_ID).max_episode_steps == spec.MAX_EPISODE_STEPS


def test_spaces_and_info(env):
    observation, info = env.reset(seed=0)
    assert set(observation) == {"state", "instruction"}  # no image asked, none rendered
    assert observation in env.observation_space
    assert env.unwrapped.backend._renderers.sizes == []
    for key in ("success", "is_success", "distances", "goals", "error_cm", "instruction", "physics_fault",
                "physics_fault_reason", "step"):
        assert key in info
    assert set(info["distances"]) == set(info["goals"])


def test_image_observation_is_48x48_rgb():
    with gym.make(ENV_ID, task="multi", backend="mujoco") as image_env:
        observation, _ = image_env.reset(seed=0)
        assert observation["image"].shape == (48, 48, 3) and observation["image"].dtype == np.uint8
        assert observation["instruction"].shape == (12,)
        assert observation["image"].std() > 10  # a picture, not a blank buffer


def test_explicit_layout_and_instruction(env):
    observation, info = env.reset(options={"layout": SINGLE_LAYOUT, "instruction": "blue north self"})
    assert info["instruction"] == "BLUE NORTH SELF"
    np.testing.assert_allclose(info["goals"]["blue"], [-0.05, 0.70])
    np.testing.assert_allclose(observation["state"][2:], [-0.05, 0.60, 0.10, 0.60], atol=1e-6)
    # Layout only: the instruction is drawn among the feasible ones.
    _, info = env.reset(seed=3, options={"layout": SINGLE_LAYOUT})
    assert info["instruction"] != "ARM SOUTH SELF"  # infeasible here: the goal leaves the workspace
    # Instruction only: a layout is drawn on which it is feasible.
    _, info = env.reset(seed=3, options={"instruction": "BLUE NEAR LANDMARK"})
    assert info["instruction"] == "BLUE NEAR LANDMARK"


def test_actions_are_clipped_and_move_the_command(env):
    env.reset(options={"layout": SINGLE_LAYOUT, "instruction": "ARM NORTH SELF"})
    env.step(np.array([5.0, 0.0]))
    np.testing.assert_allclose(env.unwrapped.command, [spec.ACTION_SCALE, 0.42])


def test_success_terminates_and_reward_is_negative_distance(env):
    _, info = env.reset(options={"layout": SINGLE_LAYOUT, "instruction": "ARM NORTH SELF"})
    terminated, steps = False, 0
    while not terminated:
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0]))
        steps += 1
        assert reward == pytest.approx(-sum(info["distances"].values()))
        assert not truncated
    assert info["success"] and steps == 4  # within 0.025 m of a goal 0.10 m away after 4 x 0.02 m


def test_truncates_after_max_steps(env):
    env.reset(options={"layout": SINGLE_LAYOUT, "instruction": "BLUE NORTH SELF"})
    for step in range(spec.MAX_EPISODE_STEPS):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated
        assert truncated == (step == spec.MAX_EPISODE_STEPS - 1)


def test_physics_fault_truncates_with_flag_instead_of_crashing(env):
    env.reset(options={"layout": SINGLE_LAYOUT, "instruction": "BLUE NORTH SELF"})
    backend = env.unwrapped.backend
    # Tip the puck over on the real engine: rotate it 90 degrees about x, on its side.
    adr = backend._puck_qpos["blue"]
    backend.data.qpos[adr + 2] = spec.PUCK_RADIUS
    backend.data.qpos[adr + 3 : adr + 7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]
    observation, _, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and not terminated
    assert info["physics_fault"] and "tipped" in info["physics_fault_reason"]
    assert observation in env.observation_space


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"backend": "bullet"}, "unknown backend 'bullet'; allowed: mujoco"),
        ({"task": "triple"}, "unknown task 'triple'; allowed: multi, single"),
        ({"render_mode": "ansi"}, "unknown render_mode 'ansi'; allowed: None, rgb_array"),
    ],
)
def test_bad_construction_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        gym.make(ENV_ID, **{"include_image": False, **kwargs})


@pytest.mark.parametrize(
    "options, message",
    [
        ({"instruction": "BLUE NORTH GREEN"}, "unknown instruction 'BLUE NORTH GREEN' for task 'single'"),
        ({"layout": SINGLE_LAYOUT, "instruction": "ARM SOUTH SELF"}, "'ARM SOUTH SELF' is infeasible"),
        ({"layout": {**SINGLE_LAYOUT, "blue": [0.30, 0.6]}}, "blue \\[0.3, 0.6\\] is outside its region"),
        ({"layout": {**SINGLE_LAYOUT, "blue": [0.06, 0.6]}}, "at least 0.1 m apart"),
        ({"seed": 1}, "unknown reset option\\(s\\) \\['seed'\\]; allowed: layout, instruction"),
    ],
)
def test_bad_reset_options(env, options, message):
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(3), r"shape \(3,\); expected \(2,\)"),
        (np.zeros((1, 2)), r"shape \(1, 2\)"),
        (np.array([np.nan, 0.0]), "not finite"),
        (np.array([0.0, np.inf]), "not finite"),
    ],
)
def test_bad_actions(env, action, message):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_render_mode_gives_a_large_picture():
    with gym.make(ENV_ID, task="single", include_image=False, render_mode="rgb_array", render_size=(96, 80)) as e:
        e.reset(seed=0)
        frame = e.render()
        assert frame.shape == (80, 96, 3)


def test_missing_engine_is_reported_with_the_package(monkeypatch):
    from backends import registry

    monkeypatch.setitem(registry.BACKENDS, "nosuch", ("backends.nosuch_engine_backend", "X", "nosuch-engine"))
    with pytest.raises(BackendUnavailable, match="needs the 'nosuch-engine' package"):
        registry.make_backend("nosuch", "single")


def test_describe_reports_engine_and_physics(env):
    info = env.unwrapped.backend.describe()
    assert info["engine"] == "mujoco" and info["version"]
    assert info["dt"] * info["substeps"] == pytest.approx(spec.STEP_SECONDS)
    assert info["multiccd"] is True
    assert info["friction"]["effective_puck_table"] == spec.PUCK_TABLE_FRICTION
