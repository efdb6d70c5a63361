"""IFIG's parts added for issue 13, against what they promise: Skew-Fit's relabelling proportions
on a small buffer, the meta-controller's start-anchored relative goals (zero action = the
episode's first encoding), the colour masks and per-object reconstruction error, and the fixed
goal pictures the controller is measured on (real MuJoCo renders)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.methods.goal_choosing import GoalChoosingEnv, HierarchicalPolicy, RelativeGoals
from ifig_bench.methods.gt_hier import controller_goal_set
from ifig_bench.methods.ifig import IFIGConfig, goal_picture_layout, meta_controller_env, picture_goal_set
from ifig_bench.methods.skewfit import SkewFitReplayBuffer
from ifig_bench.methods.vae import BetaVAE, object_reconstruction_errors
from tasks import spec
from tasks.colours import colour_masks


class LatentPointEnv(gym.Env):
    """A goal env in a 3-d 'latent' space, 10-step episodes, reward -|achieved - desired|."""

    observation_space = spaces.Dict({k: spaces.Box(-50.0, 50.0, (3,), np.float32)
                                     for k in ("observation", "achieved_goal", "desired_goal")})
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        return {k: np.zeros(3, np.float32) for k in self.observation_space.spaces}, {}

    def step(self, action):
        raise NotImplementedError  # the buffer is filled by hand

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)


def _skewfit_buffer(rollout=0.2, prior=0.5, size=200):
    env = DummyVecEnv([LatentPointEnv])
    return SkewFitReplayBuffer(size, env.observation_space, env.action_space, env=env, device="cpu",
                               rollout_fraction=rollout, prior_fraction=prior)


def _fill(buffer, episodes=8, length=10):
    """Episode e, step t: achieved goal (100 e + t + 1, 0, 0) after the step, rollout goal (-7 - e, 0, 0)
    (far from everything achieved or drawn from N(0, I)), stored reward 123 (never a real one)."""
    for e in range(episodes):
        for t in range(length):
            goal = np.array([[-7.0 - e, 0, 0]], np.float32)
            obs = {"observation": np.array([[100 * e + t, 0, 0]], np.float32),
                   "achieved_goal": np.array([[100 * e + t, 0, 0]], np.float32), "desired_goal": goal}
            nxt = {"observation": np.array([[100 * e + t + 1, 0, 0]], np.float32),
                   "achieved_goal": np.array([[100 * e + t + 1, 0, 0]], np.float32), "desired_goal": goal}
            buffer.add(obs, nxt, np.zeros((1, 2), np.float32), np.array([123.0], np.float32),
                       np.array([t == length - 1]), [{}])


def test_skewfit_relabelling_has_rollout_prior_and_future_goals_in_proportion():
    buffer = _skewfit_buffer()
    _fill(buffer)
    np.random.seed(0)
    batch = buffer.sample(1000)
    n_rollout, n_prior, n_future = buffer.split(1000)
    assert (n_rollout, n_prior, n_future) == (200, 500, 300)
    goals = batch.observations["desired_goal"].numpy()
    achieved = batch.next_observations["achieved_goal"].numpy()
    rewards = batch.rewards.numpy()[:, 0]
    np.testing.assert_array_equal(goals, batch.next_observations["desired_goal"].numpy())
    # rollout: the stored goal (episode e's -7 - e) and the stored reward
    episode = np.floor(achieved[:n_rollout, 0] / 100)
    np.testing.assert_array_equal(goals[:n_rollout, 0], -7.0 - episode)
    assert np.all(rewards[:n_rollout] == 123.0)
    # prior: N(0, I) draws, nothing from the buffer
    prior = goals[n_rollout:n_rollout + n_prior]
    assert abs(prior.mean()) < 0.1 and abs(prior.std() - 1.0) < 0.1 and np.all(np.abs(prior) < 6)
    # future: an achieved goal of the same episode at or after the transition
    future, now = goals[n_rollout + n_prior:, 0], achieved[n_rollout + n_prior:, 0]
    assert np.all(np.floor((future - 1) / 100) == np.floor((now - 1) / 100)) and np.all(future >= now)
    # every relabelled reward is recomputed from the new goal
    expected = -np.linalg.norm(achieved[n_rollout:] - goals[n_rollout:], axis=-1)
    np.testing.assert_allclose(rewards[n_rollout:], expected, rtol=1e-6)


def test_skewfit_relabelling_is_reproducible_under_a_seed_and_checks_its_fractions():
    a, b = _skewfit_buffer(), _skewfit_buffer()
    _fill(a)
    _fill(b)
    np.random.seed(3)
    x = a.sample(64)
    np.random.seed(3)
    y = b.sample(64)
    np.testing.assert_array_equal(x.observations["desired_goal"].numpy(), y.observations["desired_goal"].numpy())
    assert _skewfit_buffer(rollout=1.0, prior=0.0).split(10) == (10, 0, 0)
    with pytest.raises(ValueError, match="prior_fraction = 1.5"):
        _skewfit_buffer(prior=1.5)
    with pytest.raises(ValueError, match="rollout_fraction \\+ prior_fraction = 1.2"):
        _skewfit_buffer(rollout=0.7, prior=0.5)


def test_relative_goals_zero_action_keeps_the_anchor():
    low, high = -np.ones(3, np.float32), np.ones(3, np.float32)
    code, start = np.array([0.2, -0.1, 0.4], np.float32), np.array([0.5, 0.5, -0.5], np.float32)
    current = RelativeGoals(np.arange(3), 0.5, low, high)
    anchored = RelativeGoals(np.arange(3), np.array([0.5, 1.0, 0.25]), low, high, anchor="start")
    np.testing.assert_array_equal(current(code, np.zeros(3), start=start), code)
    np.testing.assert_array_equal(anchored(code, np.zeros(3), start=start), start)
    np.testing.assert_allclose(anchored(code, np.ones(3), start=start), [1.0, 1.0, -0.25])  # clipped to the box
    with pytest.raises(ValueError, match="needs the episode's first code"):
        anchored(code, np.zeros(3))
    with pytest.raises(ValueError, match="unknown goal anchor 'middle'; allowed: current, start"):
        RelativeGoals(np.arange(3), 0.5, low, high, anchor="middle")


def test_meta_controller_zero_action_asks_for_the_first_encoding_at_every_decision():
    vae = BetaVAE()
    low, high = -3 * np.ones(6, np.float32), 3 * np.ones(6, np.float32)
    goals_seen = []

    def controller(z, goal):
        goals_seen.append(goal.copy())
        return np.array([1.0, 0.0], np.float32)  # the hand moves East: the encoding changes

    config = IFIGConfig()
    base = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    env = meta_controller_env(base, vae, controller, low, high, goal_map=config.goal_map(low, high))
    try:
        assert isinstance(env, GoalChoosingEnv) and "_start" in env.resume_fields
        np.testing.assert_array_equal(env.action_space.low, -np.ones(6))
        obs, _ = env.reset(seed=4)
        first = obs[:6].copy()
        env.step(np.zeros(6, np.float32))
        obs, *_ = env.step(np.zeros(6, np.float32))
        assert not np.allclose(obs[:6], first, atol=1e-4)  # the scene changed
        for goal in goals_seen:
            np.testing.assert_allclose(goal, np.clip(first, low, high), atol=1e-6)
    finally:
        env.close()
    with pytest.raises(ValueError, match="unknown meta_goals 'sideways'; allowed: relative, absolute"):
        IFIGConfig(meta_goals="sideways")
    with pytest.raises(ValueError, match="explore_layout_steps = 0"):
        IFIGConfig(explore_layout_steps=0)


def test_hierarchical_policy_anchors_at_the_episode_start():
    class Zero:
        pass

    config = IFIGConfig()
    low, high = -np.ones(2, np.float32), np.ones(2, np.float32)
    codes = iter([np.array([0.1, 0.2], np.float32), np.array([0.1, 0.2], np.float32),
                  np.array([0.5, 0.5], np.float32)] + [np.array([0.5, 0.5], np.float32)] * 30)
    policy = HierarchicalPolicy(lambda obs: next(codes), lambda code, goal: goal, Zero(), config.goal_map(low, high),
                                goal_steps=2)
    import ifig_bench.methods.goal_choosing as gc
    original = gc.act_deterministic
    gc.act_deterministic = lambda model, obs: np.zeros(2, np.float32)
    try:
        observation = {"instruction": np.zeros(3, np.float32)}
        policy.reset(observation, {})
        for _ in range(6):
            policy.act(observation, {})
    finally:
        gc.act_deterministic = original
    assert len(policy.goals) == 3
    for goal in policy.goals:  # the code moved to (0.5, 0.5); the zero action still asks for the start
        np.testing.assert_allclose(goal, [0.1, 0.2])


def test_colour_masks_find_each_object_by_its_colour():
    image = np.full((4, 4, 3), 220, np.uint8)  # the light table
    image[0, 0] = (0, 0, 255)
    image[0, 1] = (0, 255, 0)
    image[1, 0] = (10, 10, 10)
    image[1, 1] = (150, 5, 5)
    image[2, 2] = (70, 0, 0)  # dark-shaded arm
    masks = colour_masks(image)
    assert {k: int(v.sum()) for k, v in masks.items()} == {"arm": 2, "blue": 1, "green": 1, "landmark": 1}
    assert masks["blue"][0, 0] and masks["green"][0, 1] and masks["landmark"][1, 0] and masks["arm"][2, 2]
    with pytest.raises(ValueError, match="3 colour channels"):
        colour_masks(np.zeros((4, 4), np.uint8))


@pytest.fixture(scope="module")
def single_env():
    env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    yield env
    env.close()


def test_object_reconstruction_errors_partition_the_picture(single_env):
    frames = np.stack([single_env.reset(seed=s)[0]["image"] for s in range(6)])
    vae = BetaVAE()
    report = object_reconstruction_errors(vae, frames)
    assert "green" not in report and {"arm", "blue", "landmark", "table", "whole"} <= set(report)
    parts = [report[k] for k in report if k != "whole"]
    assert np.isclose(sum(p["pixels_per_image"] for p in parts), 48 * 48)
    weighted = sum(p["pixel_error"] * p["pixels_per_image"] for p in parts) / (48 * 48)
    assert np.isclose(weighted, report["whole"]["pixel_error"], rtol=1e-5)
    assert 30 < report["blue"]["pixels_per_image"] < 120  # a puck, seen from above
    # only the arm and the named objects are reported; the table is still what no mask covers
    named = object_reconstruction_errors(vae, frames, objects=("blue",))
    assert set(named) == {"arm", "blue", "table", "whole"} and named["table"] == report["table"]


def test_goal_pictures_show_the_goal_and_are_fixed(single_env):
    goals, pictures = picture_goal_set(single_env)
    again, pictures_again = picture_goal_set(single_env)
    assert len(goals) >= 20 and pictures.shape == (len(goals), 48, 48, 3)
    np.testing.assert_array_equal(pictures, pictures_again)
    assert [g.goal.tolist() for g in goals] == [g.goal.tolist() for g in again]
    for g in goals:
        hand, blue = g.goal[:2], g.goal[2:4]
        assert np.linalg.norm(hand - blue) >= spec.HAND_PUCK_CLEARANCE - 1e-9
        if g.entity == "blue":  # the hand stands behind the puck, along the push
            push = blue - g.layout.position("blue")
            assert np.dot(blue - hand, push) > 0
    kinds = {g.entity for g in goals}
    assert kinds == {"hand", "blue"}
    # a goal outside the puck region has no picture
    far = controller_goal_set("single")[1]
    far = type(far)(far.layout, "blue", np.array([0.0, 0.6, 0.5, 0.6]))
    assert goal_picture_layout(far, "single") is None
