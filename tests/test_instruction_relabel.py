"""Hindsight instruction relabelling (GT Flat + relabel, ifig_bench/methods/instruction_relabel.py):
the batch scoring against the task's own functions, the goal table against tasks.goals, the buffer
against SB3's ReplayBuffer (fraction 0: the same samples, draw for draw) and against the env (a
relabelled reward and termination are what the env gives under that instruction), and a smoke run
through the runner on MuJoCo."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from gymnasium.wrappers import TransformReward
from stable_baselines3.common.buffers import ReplayBuffer
from test_baselines import MODELS, TEST_PRESET, check_baseline_run, last_replay_buffer

from ifig_bench.experiment.runner import RunConfig, make_env, run_one
from ifig_bench.methods import get_method
from ifig_bench.methods.flat_sac import GTFlatConfig, StateInstructionObservation
from ifig_bench.methods.instruction_relabel import (
    START_LAYOUT_KEY,
    InstructionRelabelBuffer,
    StartLayoutInfo,
    goal_table,
)
from ifig_bench.methods.state_coordinates import denormalise, scene_objects
from tasks import spec
from tasks.goals import goals, is_feasible
from tasks.instructions import decode, instruction_set
from tasks.layout import sample_layout
from tasks.scoring import batch_reward_success, distances, is_success, reward

REWARD_SCALE = 10.0


def test_batch_scoring_is_the_tasks_reward_and_success():
    rng = np.random.default_rng(0)
    n, m = 400, 3
    goal_xy = rng.uniform(-0.2, 0.2, (n, m, 2))
    # half the positions near their goals, so that both successes and failures occur
    positions = goal_xy + rng.normal(0, 0.02, (n, m, 2)) * rng.integers(0, 2, (n, 1, 1)) + \
        rng.normal(0, 0.001, (n, m, 2))
    scored = rng.random((n, m)) < 0.7
    scored[:, 0] = True
    got_reward, got_success = batch_reward_success(positions, goal_xy, scored)
    for i in range(n):
        names = [f"o{j}" for j in range(m) if scored[i, j]]
        dist = distances({f"o{j}": positions[i, j] for j in range(m)},
                         {f"o{j}": goal_xy[i, j] for j in range(m) if scored[i, j]})
        assert got_reward[i] == pytest.approx(reward(dist), abs=1e-12)
        assert got_success[i] == is_success(dist), (i, names, dist)
    assert 0 < got_success.sum() < n


@pytest.mark.parametrize("task", ["single", "multi"])
def test_goal_table_is_tasks_goals_for_every_instruction(task):
    rng = np.random.default_rng(3)
    objects = scene_objects(task)
    for _ in range(20):
        layout = sample_layout(task, rng)
        goal_xy, scored, feasible = goal_table(task, layout)
        for k, instruction in enumerate(instruction_set(task)):
            assert feasible[k] == is_feasible(instruction, layout)
            expected = goals(instruction, layout)
            assert {objects[j] for j in np.flatnonzero(scored[k])} == set(expected)
            for obj, xy in expected.items():
                np.testing.assert_array_equal(goal_xy[k, objects.index(obj)], xy)
        assert "landmark" not in {objects[j] for k in range(len(scored)) for j in np.flatnonzero(scored[k])}


def _buffer_env(task: str):
    return TransformReward(StartLayoutInfo(StateInstructionObservation(make_env(task, "mujoco", False))),
                           lambda r: REWARD_SCALE * r)


def _fill(buffers, task: str, steps: int, seed: int = 0):
    """Random-action steps of the real env (episodes cut at 60 steps, so that several layouts
    occur) stored in every buffer as SB3 stores them; returns the raw (layout, instruction,
    next state) per transition, for checking."""
    env = _buffer_env(task)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    truth = []
    for t in range(steps):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        next_obs, r, terminated, truncated, info = env.step(action)
        truncated = truncated or (t + 1) % 60 == 0
        done = terminated or truncated
        info = {**info, "TimeLimit.truncated": truncated and not terminated}
        for buffer in buffers:
            buffer.add(obs[None], next_obs[None], action[None], np.array([r]), np.array([done]), [info])
        raw = env.unwrapped
        truth.append((raw.layout, raw.instruction, raw.backend.state().vector(task)))
        obs = env.reset()[0] if done else next_obs
    env.close()
    return truth


def _assert_one_table_per_episode(buffer, steps: int) -> None:
    """An episode is each run of transitions up to a done (cut at 60 steps, or a success): each
    has its own goal table, and its transitions point at it."""
    ends = np.flatnonzero(buffer.dones[:steps, 0])
    assert len(ends) >= steps // 60
    open_at_end = buffer.dones[steps - 1, 0] == 0
    assert buffer.episodes == len(ends) + open_at_end
    expected = np.concatenate([[0], np.cumsum(buffer.dones[: steps - 1, 0])]).astype(int)
    np.testing.assert_array_equal(buffer.episode_of[:steps], expected)


def _pair(task: str, fraction: float, size: int = 400):
    env = _buffer_env(task)
    space, actions = env.observation_space, env.action_space
    env.close()
    ours = InstructionRelabelBuffer(size, space, actions, "cpu", task=task, relabel_fraction=fraction,
                                    reward_scale=REWARD_SCALE)
    return ours, ReplayBuffer(size, space, actions, "cpu")


def test_without_relabelling_the_samples_are_sb3s_draw_for_draw():
    ours, stock = _pair("single", 0.0)
    _fill([ours, stock], "single", 300)
    _assert_one_table_per_episode(ours, 300)
    for _ in range(5):
        state = np.random.get_state()
        a = ours.sample(64)
        np.random.set_state(state)
        b = stock.sample(64)
        for x, y in zip(a, b):
            if x is not None or y is not None:
                assert np.array_equal(x.numpy(), y.numpy())


@pytest.mark.parametrize("task", ["single", "multi"])
def test_a_relabelled_transition_is_what_the_env_gives_under_that_instruction(task):
    ours, _ = _pair(task, 1.0)
    truth = _fill([ours], task, 240, seed=1)
    instructions = instruction_set(task)
    np.random.seed(5)
    indices = np.arange(240)
    samples = ours._get_samples(indices)
    obs, next_obs = samples.observations.numpy(), samples.next_observations.numpy()
    changed = 0
    for i in indices:
        layout, own, next_state = truth[i]
        instruction = decode(obs[i, 6:], task)
        assert instruction == decode(next_obs[i, 6:], task) and is_feasible(instruction, layout)
        changed += instruction != own
        np.testing.assert_array_equal(obs[i, :6], ours.observations[i, 0, :6])  # the state is untouched
        dist = distances(dict(zip(scene_objects(task), next_state.reshape(3, 2))), goals(instruction, layout))
        assert samples.rewards[i, 0].item() == pytest.approx(REWARD_SCALE * reward(dist), abs=1e-4)
        assert samples.dones[i, 0].item() == float(is_success(dist))
    assert changed > 0.6 * len(indices)  # a draw among 8-22 feasible instructions is mostly another one
    assert len({decode(o[6:], task) for o in obs}) > len(instructions) // 2


def test_the_relabelled_share_and_episodes_survive_a_checkpoint():
    ours, _ = _pair("single", 0.5, size=600)
    _fill([ours], "single", 500, seed=2)
    own = ours.observations[:500, 0, 6:]
    np.random.seed(11)
    got = ours._get_samples(np.arange(500)).observations.numpy()[:, 6:]
    share = np.mean(np.any(got != own, axis=1))
    assert 0.3 < share < 0.5  # half are relabelled, and a relabel may draw the episode's own instruction
    # a checkpoint (the replay buffer is pickled) mid-episode: the same samples and episode tables after it
    copy = pickle.loads(pickle.dumps(ours))
    state = np.random.get_state()
    a = ours.sample(128)
    np.random.set_state(state)
    b = copy.sample(128)
    assert all(np.array_equal(x.numpy(), y.numpy()) for x, y in zip(a, b) if x is not None)
    _assert_one_table_per_episode(ours, 500)
    assert copy.episodes == ours.episodes and copy._episode_open


def test_bad_arguments_and_an_unwrapped_env_are_named():
    env = _buffer_env("single")
    space, actions = env.observation_space, env.action_space
    with pytest.raises(ValueError, match=r"relabel_fraction 1\.5 is outside \[0, 1\]"):
        InstructionRelabelBuffer(10, space, actions, task="single", relabel_fraction=1.5)
    with pytest.raises(ValueError, match=r"not \[state \(6\); L\(l\)\] of task 'multi'"):
        InstructionRelabelBuffer(10, space, actions, task="multi", relabel_fraction=0.5)
    with pytest.raises(ValueError, match="instruction_relabel_fraction -0.1 is outside"):
        GTFlatConfig(instruction_relabel_fraction=-0.1)
    buffer = InstructionRelabelBuffer(10, space, actions, task="single", relabel_fraction=0.5)
    obs, info = env.reset(seed=0)
    next_obs, r, _, _, info = env.step(np.zeros(2, np.float32))
    info.pop(START_LAYOUT_KEY)
    with pytest.raises(RuntimeError, match="wrap the env in StartLayoutInfo"):
        buffer.add(obs[None], next_obs[None], np.zeros((1, 2)), np.array([r]), np.array([False]), [info])
    env.close()


def test_gt_flat_relabel_smoke_run_learns_and_writes_a_complete_run(tmp_path):
    """The registered method through the runner: GT Flat's budget, the relabelling buffer in its
    checkpoints, every check of a baseline run (losses move, the policy changed, files complete)."""
    method = "gt-flat-relabel"
    assert get_method(method).trainer().config.instruction_relabel_fraction == 0.8
    assert get_method("gt-flat").trainer().config.instruction_relabel_fraction == 0.0  # the paper's stays
    MODELS.setdefault(method, [("train", "gt_flat_relabel.zip", "gt_flat_relabel")])
    config = RunConfig("single", "mujoco", method, 0, TEST_PRESET, tmp_path)
    metrics = run_one(config, progress=False, echo=lambda *a: None)
    check_baseline_run(config.run_dir.root, method, TEST_PRESET, metrics)
    buffer = last_replay_buffer(config.run_dir.root, "train")
    assert isinstance(buffer, InstructionRelabelBuffer) and buffer.relabel_fraction == 0.8
    assert buffer.episodes >= -(-TEST_PRESET.budgets["gt-flat"].steps // spec.MAX_EPISODE_STEPS)  # 600 steps: 3 or more


@pytest.mark.parametrize("task", ["single", "multi"])
def test_a_progress_relabel_is_the_instruction_the_transition_brought_closest_to_done(task):
    """progress_fraction 1: every relabelled transition carries the feasible instruction whose scored
    objects' summed distance to their goals fell most over the transition (the task's own goals and
    distances), with that instruction's reward and termination."""
    ours = _pair(task, 1.0)[0]
    space, actions = ours.observation_space, ours.action_space
    ours = InstructionRelabelBuffer(400, space, actions, "cpu", task=task, relabel_fraction=1.0,
                                    reward_scale=REWARD_SCALE, progress_fraction=1.0)
    truth = _fill([ours], task, 240, seed=3)
    instructions, objects = instruction_set(task), scene_objects(task)
    np.random.seed(7)
    samples = ours._get_samples(np.arange(240))
    obs = samples.observations.numpy()
    moved = 0
    for i in range(240):
        layout, _, next_state = truth[i]
        before = dict(zip(objects, denormalise(ours.observations[i, 0, :6]).reshape(3, 2)))
        after = dict(zip(objects, next_state.reshape(3, 2)))
        progress = {k: sum(distances(before, goals(k, layout)).values())
                    - sum(distances(after, goals(k, layout)).values())
                    for k in instructions if is_feasible(k, layout)}
        chosen = decode(obs[i, 6:], task)
        assert progress[chosen] == pytest.approx(max(progress.values()), abs=1e-6), (i, chosen)
        dist = distances(after, goals(chosen, layout))
        assert samples.rewards[i, 0].item() == pytest.approx(REWARD_SCALE * reward(dist), abs=1e-4)
        assert samples.dones[i, 0].item() == float(is_success(dist))
        moved += max(progress.values()) > 1e-3
    assert moved > 100  # random actions move the hand on most steps: the choice is not a tie


def test_without_progress_the_relabels_are_the_uniform_ones_draw_for_draw():
    uniform = _pair("single", 0.8)[0]
    explicit = InstructionRelabelBuffer(400, uniform.observation_space, uniform.action_space, "cpu", task="single",
                                        relabel_fraction=0.8, reward_scale=REWARD_SCALE, progress_fraction=0.0)
    _fill([uniform, explicit], "single", 200, seed=4)
    state = np.random.get_state()
    a = uniform.sample(128)
    np.random.set_state(state)
    b = explicit.sample(128)
    assert all(np.array_equal(x.numpy(), y.numpy()) for x, y in zip(a, b) if x is not None)
    with pytest.raises(ValueError, match=r"progress_fraction 1\.5 is outside \[0, 1\]"):
        InstructionRelabelBuffer(10, uniform.observation_space, uniform.action_space, task="single",
                                 relabel_fraction=0.5, progress_fraction=1.5)
