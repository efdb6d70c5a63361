"""Hindsight instruction relabelling at GT Hier's high level (GT Hier + relabel,
instruction_relabel.DecisionRelabelBuffer): a decision's recorded path against the env, a relabelled
decision's reward and termination against the env replaying the same decision under that
instruction from the same layout, the configuration's checks, and a smoke run through the runner
on MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest
from test_baselines import MODELS, TEST_PRESET, _final_model, check_baseline_run, last_replay_buffer

from ifig_bench.experiment.runner import RunConfig, make_env, run_one
from ifig_bench.methods import get_method
from ifig_bench.methods.goal_choosing import PATH_STATES_KEY
from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer
from ifig_bench.methods.instruction_relabel import DecisionRelabelBuffer
from ifig_bench.methods.state_coordinates import denormalise
from tasks import spec
from tasks.instructions import instruction_set

TASK = "single"
TARGET_REACH = 0.3


def _toward(code, goal):
    """A scripted controller (deterministic, blind to the instruction): the hand toward the goal's
    first two numbers, so a decision's path depends only on the layout and the decision's action."""
    return np.clip(10.0 * (np.asarray(goal[:2]) - np.asarray(code[:2])), -1, 1).astype(np.float32)


def _env(relabel: float = 0.8):
    trainer = GTHierTrainer(GTHierConfig(high_goal_form="target", high_goal_anchor="start",
                                         high_target_reach=TARGET_REACH, high_instruction_relabel_fraction=relabel))
    return trainer.goal_choosing_env(make_env(TASK, "mujoco", False), _toward)


def _buffer(env, size: int = 64, fraction: float = 0.8) -> DecisionRelabelBuffer:
    return DecisionRelabelBuffer(size, env.observation_space, env.action_space, "cpu", task=TASK,
                                 relabel_fraction=fraction, path_length=env.goal_steps)


def _episode(env, buffer, seed: int, actions) -> list[dict]:
    """One high-level episode of the given actions (cut after the last, as a time limit would),
    stored as SB3 stores it; per decision, its reward, termination and info."""
    obs, _ = env.reset(seed=seed)
    out = []
    for j, action in enumerate(actions):
        next_obs, reward, terminated, truncated, info = env.step(action)
        truncated = truncated or j == len(actions) - 1
        done = terminated or truncated
        buffer.add(obs[None], next_obs[None], np.asarray(action)[None], np.array([reward]), np.array([done]),
                   [{**info, "TimeLimit.truncated": truncated and not terminated}])
        out.append({"reward": reward, "terminated": terminated, "info": info})
        obs = next_obs
        if done:
            break
    return out


def test_a_decision_records_the_state_after_each_of_its_env_steps():
    env = _env()
    obs, _ = env.reset(seed=4)
    action = np.zeros(env.action_space.shape, np.float32)
    action[:3] = 0.5, -0.3, 1.0  # the hand's target: 15 cm East and 9 South of its start
    _, _, terminated, _, info = env.step(action)
    path = info[PATH_STATES_KEY]
    assert path.shape == (env.goal_steps, 6) and not terminated
    np.testing.assert_allclose(denormalise(env._code), path[-1], atol=1e-9)  # the last is the next state
    assert np.ptp(path[:, :2], axis=0).max() > 1e-3  # the hand moved along the path
    env.close()
    plain = GTHierTrainer(GTHierConfig()).goal_choosing_env(make_env(TASK, "mujoco", False), _toward)
    plain.reset(seed=4)
    assert PATH_STATES_KEY not in plain.step(np.zeros(plain.action_space.shape, np.float32))[4]
    plain.close()


def test_a_relabelled_decision_scores_what_the_env_gives_under_that_instruction():
    """Each stored decision, relabelled with each instruction feasible for its layout, against the
    env replaying the episode's actions from the same layout under that instruction: the same sum of
    step rewards up to the first success, and the same termination. Under the decision's own
    instruction, that is its stored reward."""
    env = _env()
    buffer = _buffer(env)
    rng = np.random.default_rng(1)
    instructions = instruction_set(TASK)
    checked = successes = 0
    for seed in (11, 12, 13):
        # first the hand to where "ARM NORTH SELF" wants it (so that instruction succeeds mid-decision
        # and the reward is summed up to its first success), then random decisions
        north = np.zeros(env.action_space.shape, np.float32)
        north[1], north[2] = spec.GOAL_DISTANCE / TARGET_REACH, 1.0
        actions = [north] + [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(3)]
        first = buffer.pos
        stored = _episode(env, buffer, seed, actions)
        layout = env.unwrapped.layout.to_dict()
        episode = buffer.episode_of[first]
        own = instructions.index(env.unwrapped.instruction)
        indices = np.arange(first, first + len(stored))
        reward, success = buffer._reward_success(indices, None, np.full(len(indices), episode),
                                                 np.full(len(indices), own))
        np.testing.assert_allclose(reward, [d["reward"] for d in stored], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(success, [d["terminated"] for d in stored])
        for k in np.flatnonzero(buffer._feasible[episode]):
            replay = _env()
            replay.reset(seed=seed, options={"layout": layout, "instruction": instructions[k]})
            for j, action in enumerate(actions[:len(stored)]):
                _, env_reward, terminated, truncated, _ = replay.step(action)
                got_reward, got_success = buffer._reward_success(indices[j:j + 1], None, np.array([episode]),
                                                                 np.array([k]))
                assert got_reward[0] == pytest.approx(env_reward, rel=1e-6, abs=1e-6), (seed, instructions[k], j)
                assert bool(got_success[0]) == terminated, (seed, instructions[k], j)
                checked, successes = checked + 1, successes + terminated
                if terminated or truncated:
                    break
            replay.close()
    env.close()
    assert checked >= 30 and successes >= 1, (checked, successes)


def test_relabelled_samples_carry_another_feasible_instruction_and_its_reward():
    env = _env()
    buffer = _buffer(env, fraction=1.0)
    rng = np.random.default_rng(2)
    for seed in (21, 22):
        _episode(env, buffer, seed, [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
                                     for _ in range(env.goals_per_episode)])
    env.close()
    samples = buffer.sample(256)
    obs, next_obs = samples.observations.numpy(), samples.next_observations.numpy()
    encodings = obs[:, 6:]
    np.testing.assert_array_equal(encodings, next_obs[:, 6:])
    changed = 0
    for row in range(len(obs)):
        (k,) = np.flatnonzero((buffer.encodings == encodings[row]).all(axis=1))
        # the transition the sample came from: the one with the same state, action and next state
        matches = np.flatnonzero((buffer.next_observations[:buffer.size(), 0, :6] == next_obs[row, :6]).all(axis=1)
                                 & (buffer.actions[:buffer.size(), 0] == samples.actions.numpy()[row]).all(axis=1))
        index = matches[0]
        episode = buffer.episode_of[index]
        assert buffer._feasible[episode, k]
        reward, success = buffer._reward_success(np.array([index]), None, np.array([episode]), np.array([k]))
        assert samples.rewards.numpy()[row, 0] == pytest.approx(reward[0], abs=1e-5)
        assert samples.dones.numpy()[row, 0] == float(success[0])
        changed += not np.array_equal(encodings[row], buffer.observations[index, 0, 6:])
    assert changed > 50  # most were given an instruction other than their own


def test_the_buffer_refuses_a_decision_without_its_path():
    env = GTHierTrainer(GTHierConfig()).goal_choosing_env(make_env(TASK, "mujoco", False), _toward)
    buffer = _buffer(env)
    obs, _ = env.reset(seed=0)
    next_obs, reward, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    with pytest.raises(RuntimeError, match="record_path=True"):
        buffer.add(obs[None], next_obs[None], np.zeros((1, *env.action_space.shape)), np.array([reward]),
                   np.array([False]), [info])
    env.close()
    with pytest.raises(ValueError, match="path_length 0"):
        DecisionRelabelBuffer(8, env.observation_space, env.action_space, "cpu", task=TASK, relabel_fraction=0.5,
                              path_length=0)


def test_the_configuration_names_a_bad_fraction_and_a_context_it_cannot_relabel():
    with pytest.raises(ValueError, match=r"high_instruction_relabel_fraction 1.5 is outside \[0, 1\]"):
        GTHierConfig(high_instruction_relabel_fraction=1.5)
    with pytest.raises(ValueError, match="needs high_context one of 'none', 'start'.*got 'goal'"):
        GTHierConfig(high_context="goal", high_goal_form="target", high_instruction_relabel_fraction=0.8)
    # the paper's GT Hier keeps no relabelling, and its stored configuration (so its fingerprint) is as before
    assert get_method("gt-hier").trainer().config.high_instruction_relabel_fraction == 0.0
    assert "high_instruction_relabel_fraction" not in get_method("gt-hier").trainer().config.to_dict()
    relabel = get_method("gt-hier-relabel").trainer()
    assert relabel.config.high_instruction_relabel_fraction == 0.8
    assert relabel.config.to_dict() == {**get_method("gt-hier").trainer().config.to_dict(),
                                        "high_instruction_relabel_fraction": 0.8, "high_ent_coef": 0.01}


def test_a_start_context_is_kept_by_a_relabel_and_a_bad_width_is_named():
    trainer = GTHierTrainer(GTHierConfig(high_goal_form="target", high_goal_anchor="start",
                                         high_target_reach=TARGET_REACH, high_instruction_relabel_fraction=1.0,
                                         high_context="start"))
    env = trainer.goal_choosing_env(make_env(TASK, "mujoco", False), _toward)
    kwargs = trainer.config.high_replay_buffer(TASK)["replay_buffer_kwargs"]
    assert kwargs["context_width"] == 6
    buffer = DecisionRelabelBuffer(64, env.observation_space, env.action_space, "cpu", **kwargs)
    rng = np.random.default_rng(3)
    starts = []
    for seed in (31, 32):
        obs, _ = env.reset(seed=seed)
        starts.append(obs[:6].copy())
        _episode(env, buffer, seed, [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
                                     for _ in range(env.goals_per_episode)])
    env.close()
    samples = buffer.sample(128)
    obs, next_obs = samples.observations.numpy(), samples.next_observations.numpy()
    width = 6 + len(buffer.encodings[0])
    # every sample's last six columns are its episode's start state, relabelled or not
    for row in range(len(obs)):
        assert any(np.allclose(obs[row, width:], s) for s in starts)
        np.testing.assert_array_equal(obs[row, width:], next_obs[row, width:])
    assert len(np.unique(obs[:, 6:width], axis=0)) > 4  # relabelled: many instructions over two episodes
    with pytest.raises(ValueError, match=r"shape \(23,\) .* plus 0 context columns: expected \(17,\)"):
        DecisionRelabelBuffer(8, env.observation_space, env.action_space, "cpu",
                              **{**kwargs, "context_width": 0})
    with pytest.raises(ValueError, match="context_width -1 must be a whole number >= 0"):
        DecisionRelabelBuffer(8, env.observation_space, env.action_space, "cpu", **{**kwargs, "context_width": -1})


def test_the_high_levels_entropy_coefficient_is_auto_or_a_positive_number():
    for bad in (0.0, -0.1, "fixed", True):
        with pytest.raises(ValueError, match=f"high_ent_coef {bad!r} is neither 'auto' nor a positive number"):
            GTHierConfig(high_ent_coef=bad)
    # "auto" (SB3's learnt coefficient) is left out of the stored configuration: GT Hier's fingerprint
    assert "high_ent_coef" not in GTHierConfig().to_dict()
    assert GTHierConfig(high_ent_coef=0.01).to_dict()["high_ent_coef"] == 0.01


def test_gt_hier_relabel_smoke_run_learns_and_writes_a_complete_run(tmp_path):
    """The registered method through the runner: GT Hier's budget and controller, the decision
    buffer in the high level's checkpoints, every check of a baseline run."""
    method = "gt-hier-relabel"
    MODELS.setdefault(method, MODELS["gt-hier"])
    config = RunConfig(TASK, "mujoco", method, 0, TEST_PRESET, tmp_path)
    metrics = run_one(config, progress=False, echo=lambda *a: None)
    check_baseline_run(config.run_dir.root, method, TEST_PRESET, metrics)
    buffer = last_replay_buffer(config.run_dir.root, "high")
    assert isinstance(buffer, DecisionRelabelBuffer) and buffer.relabel_fraction == 0.8
    assert buffer.size() > 0 and (buffer.path_steps[:buffer.size()] > 0).all()
    # the high level's fixed entropy coefficient reached SB3's SAC (it would learn it at "auto")
    high = _final_model(config.run_dir.root, "high", "high_level.zip")
    assert high.ent_coef_optimizer is None and float(high.ent_coef_tensor) == pytest.approx(0.01)


def test_the_progress_fraction_needs_relabelling_and_leaves_the_stored_configuration_alone():
    with pytest.raises(ValueError,
                       match=r"high_relabel_progress_fraction 0.5 needs high_instruction_relabel_fraction > 0"):
        GTHierConfig(high_relabel_progress_fraction=0.5)
    with pytest.raises(ValueError, match=r"high_relabel_progress_fraction -0.1 is outside \[0, 1\]"):
        GTHierConfig(high_instruction_relabel_fraction=0.8, high_relabel_progress_fraction=-0.1)
    assert "high_relabel_progress_fraction" not in get_method("gt-hier-relabel").trainer().config.to_dict()
    config = GTHierConfig(high_goal_form="target", high_goal_anchor="start", high_instruction_relabel_fraction=0.8,
                          high_relabel_progress_fraction=0.5)
    assert config.to_dict()["high_relabel_progress_fraction"] == 0.5
    assert config.high_replay_buffer("multi")["replay_buffer_kwargs"]["progress_fraction"] == 0.5


def test_a_progress_relabelled_decision_carries_the_instruction_its_path_brought_closest():
    """A decision that takes the hand to where "ARM NORTH SELF" wants it (the scripted controller
    moves only the hand), relabelled by progress, is shown as that instruction with its reward."""
    env = _env()
    buffer = DecisionRelabelBuffer(64, env.observation_space, env.action_space, "cpu", task=TASK, relabel_fraction=1.0,
                                   path_length=env.goal_steps, progress_fraction=1.0)
    north = np.zeros(env.action_space.shape, np.float32)
    north[1], north[2] = spec.GOAL_DISTANCE / TARGET_REACH, 1.0
    own = [str(i) for i in instruction_set(TASK)].index("ARM NORTH SELF")
    for seed in range(30, 40):
        _episode(env, buffer, seed, [north])
    env.close()
    np.random.seed(0)
    samples = buffer._get_samples(np.arange(buffer.size()))
    rows = np.flatnonzero(buffer._feasible[buffer.episode_of[:buffer.size()], own])
    assert len(rows) >= 3  # layouts where the instruction is feasible (its hand goal on the table)
    for row in rows:
        np.testing.assert_array_equal(samples.observations.numpy()[row, 6:], buffer.encodings[own])
        reward, success = buffer._reward_success(np.array([row]), None, buffer.episode_of[[row]], np.array([own]))
        assert samples.rewards.numpy()[row, 0] == pytest.approx(reward[0], abs=1e-5)
        assert samples.dones.numpy()[row, 0] == float(success[0])
