"""What a GT Hier high level sees besides the paper's [state; L(l)] (``GTHierConfig.high_context``,
GoalChoosingEnv's ``context``): the episode's start state, or GT Flat + goal's goal offsets. The
training env and the evaluation policy must build the same observation, and the paper's GT Hier
must keep its configuration (and fingerprint)."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3 import SAC

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.goal_choosing import HierarchicalPolicy
from ifig_bench.methods.gt_hier import HIGH_CONTEXTS, GTHierConfig, GTHierTrainer, ground_truth
from ifig_bench.methods.sac import act_deterministic
from ifig_bench.methods.state_coordinates import SCALE, goal_offsets
from tasks import spec
from tasks.instructions import encoding_dim


def _toward(code, goal):
    """A scripted controller: the hand toward the goal's hand entries."""
    return np.clip(10.0 * (np.asarray(goal[:2]) - np.asarray(code[:2])), -1, 1).astype(np.float32)


def _env(context: str, task: str = "single"):
    trainer = GTHierTrainer(GTHierConfig(high_context=context))
    return trainer, trainer.goal_choosing_env(make_env(task, "mujoco", False), _toward)


def test_the_start_context_is_the_episode_start_and_stays_while_the_state_moves():
    _, env = _env("start")
    first, _ = env.reset(seed=3, options={"instruction": "ARM NORTH SELF"})
    n = 6 + encoding_dim("single")
    assert first.shape == (n + 6,) and env.observation_space.contains(first)
    np.testing.assert_array_equal(first[n:], first[:6])
    after, *_ = env.step(np.array([0.0, 0.8, 0.0, 0.0], np.float32))  # the hand 12 cm North
    assert np.abs(after[:2] - first[:2]).max() > 0.2  # the hand moved (normalised units)
    np.testing.assert_array_equal(after[n:], first[:6])
    env.close()


@pytest.mark.parametrize("task", ["single", "multi"])
def test_the_goal_context_is_the_goal_offset_at_the_current_state(task):
    _, env = _env("goal", task)
    obs, info = env.reset(seed=5, options={"instruction": "ARM EAST SELF"})
    n = 6 + encoding_dim(task)
    state = np.asarray(env.unwrapped.backend.state().vector(task), np.float64)
    np.testing.assert_allclose(obs[n:], goal_offsets(state, info["goals"]), atol=1e-5)
    # 10 cm East in normalised units (the hand settles within a millimetre of its layout position)
    np.testing.assert_allclose(obs[n:n + 2], [spec.GOAL_DISTANCE / SCALE, 0.0], atol=5e-3)
    np.testing.assert_allclose(obs[n + 2:], 0.0, atol=5e-3)  # every puck at its goal ("stay") at the start
    obs, _, _, _, info = env.step(np.array([0.4, 0.0] + [0.0] * (env.action_space.shape[0] - 2), np.float32))
    state = np.asarray(env.unwrapped.backend.state().vector(task), np.float64)
    np.testing.assert_allclose(obs[n:], goal_offsets(state, info["goals"]), atol=1e-5)
    assert abs(obs[n]) < spec.GOAL_DISTANCE / SCALE  # the hand went East, so less of the offset is left
    env.close()


@pytest.mark.parametrize("context", ["start", "goal"])
def test_the_evaluation_policy_sees_what_the_training_env_shows(context):
    """The same high level, once through the training env and once as the evaluation policy on a
    raw env, chooses the same goals from the same episode."""
    trainer, env = _env(context)
    high = SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16]}, buffer_size=1)
    obs, _ = env.reset(seed=11)
    trained_goals = []
    for _ in range(3):
        obs, _, terminated, truncated, info = env.step(act_deterministic(high, obs))
        trained_goals.append(info["goal"])
        if terminated or truncated:
            break
    env.close()

    raw = make_env("single", "mujoco", False)
    policy = HierarchicalPolicy(ground_truth, _toward, high, trainer.goal_map("single"), trainer.config.path_length,
                                context=HIGH_CONTEXTS[context])
    obs, info = raw.reset(seed=11)
    policy.reset(obs, info)
    for _ in range(trainer.config.path_length * len(trained_goals)):
        obs, _, terminated, truncated, info = raw.step(policy.act(obs, info))
        if terminated or truncated:
            break
    raw.close()
    np.testing.assert_array_equal(np.array(policy.goals), np.array(trained_goals))


def test_an_unknown_context_is_refused_naming_the_allowed_ones():
    with pytest.raises(ValueError, match=r"high_context 'goals' is not one of 'none', 'start', 'goal'"):
        GTHierConfig(high_context="goals")


def test_the_paper_gt_hier_keeps_its_configuration_and_a_variant_records_its_context():
    assert "high_context" not in GTHierConfig().to_dict()  # so its fingerprint is the one of earlier runs
    assert GTHierConfig(high_context="start").to_dict()["high_context"] == "start"
    paper = get_method("gt-hier").trainer()
    assert paper.config.high_context == "none"
    counts = paper.parameter_counts("single")["high_level"]["trained_total"]
    start = GTHierTrainer(GTHierConfig(high_context="start")).parameter_counts("single")["high_level"]["trained_total"]
    assert start - counts == 6 * 128 * 3  # six more inputs to the actor and both critics' first layers


def test_gt_hier_steps_from_the_start_and_gt_hier_goal_from_the_current_state():
    assert get_method("gt-hier").trainer().goal_map("single").anchor == "start"
    assert get_method("gt-hier-goal").trainer().goal_map("single").anchor == "current"
    # the field is recorded only where it is not the value it had before it existed (fingerprints)
    assert get_method("gt-hier").trainer().config.to_dict()["high_goal_anchor"] == "start"
    assert "high_goal_anchor" not in get_method("gt-hier-goal").trainer().config.to_dict()
    with pytest.raises(ValueError, match=r"high_goal_anchor 'begin' is not one of 'current', 'start'"):
        GTHierConfig(high_goal_anchor="begin")


def test_a_start_anchored_self_instruction_asks_for_the_same_goal_at_every_decision():
    """ARM NORTH SELF: the same action at every decision sends the hand to the same goal, its
    start plus the step (from the current state it would push the goal on at every decision)."""
    trainer = GTHierTrainer(GTHierConfig(high_goal_anchor="start"))
    env = trainer.goal_choosing_env(make_env("single", "mujoco", False), _toward)
    first, _ = env.reset(seed=3, options={"instruction": "ARM NORTH SELF"})
    north = np.array([0.0, 0.5, 0.0, 0.0], np.float32)
    goals = []
    for _ in range(3):
        obs, *_, info = env.step(north)
        goals.append(info["goal"])
    np.testing.assert_allclose(goals[0], goals[1])
    np.testing.assert_allclose(goals[1], goals[2])
    np.testing.assert_allclose(goals[0][:2], first[:2] + [0.0, 0.5 * trainer.config.high_goal_step / SCALE],
                               atol=1e-6)
    np.testing.assert_allclose(obs[:2], goals[0][:2], atol=0.05)  # the hand got there and stayed
    env.close()
