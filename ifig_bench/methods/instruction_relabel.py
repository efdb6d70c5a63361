"""Hindsight instruction relabelling for a SAC on [state; L(l)]: a flat policy's env steps
(:class:`InstructionRelabelBuffer`, GT Flat + relabel) or a goal-choosing level's decisions
(:class:`DecisionRelabelBuffer`, GT Hier + relabel).

A transition (s, a, s') of an episode that started from layout X under instruction l is just as
much a transition of an episode from X under any other instruction l' feasible for X: the
task's reward and success are pure functions of s' and of the goals l' means on X
(``tasks.goals``, ``tasks.scoring.batch_reward_success``). So a sampled transition can be given
another instruction, its reward and its termination recomputed, and each episode teaches every
instruction its layout allows instead of one. This is hindsight instruction relabelling (ACTRCE,
Chan et al. 2019; HIR, Jiang et al. 2019), HER's idea with instructions for goals.

Why a buffer of our own: SB3's HerReplayBuffer relabels a dict observation's ``desired_goal``
with an ``achieved_goal`` of the same episode. An instruction is not an achieved goal, and its
meaning needs the episode's start layout, which is in no observation; so this is SB3's
ReplayBuffer (storage, sampling) plus, per transition, its episode's goal table.

The env must be wrapped in :class:`StartLayoutInfo` (the start layout in every step's info).
With ``relabel_fraction = 0`` the samples are SB3's ReplayBuffer's, draw for draw
(tests/test_instruction_relabel.py).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from ifig_bench.methods.goal_choosing import PATH_STATES_KEY
from ifig_bench.methods.state_coordinates import denormalise, scene_objects
from tasks.goals import goals, is_feasible
from tasks.instructions import encode, encoding_dim, instruction_set
from tasks.layout import Layout
from tasks.scoring import batch_reward_success

#: The info key :class:`StartLayoutInfo` writes.
START_LAYOUT_KEY = "start_layout"
#: Width of the normalised state at the front of the observation vector [state (6); L(l)].
STATE_WIDTH = 6


class StartLayoutInfo(gym.Wrapper):
    """Puts the episode's start layout (a :class:`tasks.layout.Layout`) into every step's info
    under ``"start_layout"``: what an instruction's goals are computed from. Stateless (it reads
    the task env's layout), so exact resume needs nothing from it."""

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        info[START_LAYOUT_KEY] = self.env.unwrapped.layout
        return observation, reward, terminated, truncated, info


def goal_table(task: str, layout: Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every instruction of ``task`` (``instruction_set`` order) on ``layout``: the goals of
    the state's objects (K, 3, 2; metres; zero where not scored), which of them are scored (K, 3)
    and whether the instruction is feasible there (K,)."""
    objects = scene_objects(task)
    instructions = instruction_set(task)
    goal_xy = np.zeros((len(instructions), len(objects), 2))
    scored = np.zeros((len(instructions), len(objects)), bool)
    feasible = np.zeros(len(instructions), bool)
    for k, instruction in enumerate(instructions):
        feasible[k] = is_feasible(instruction, layout)
        for obj, xy in goals(instruction, layout).items():
            j = objects.index(obj)
            goal_xy[k, j], scored[k, j] = xy, True
    return goal_xy, scored, feasible


class InstructionRelabelBuffer(ReplayBuffer):
    """SB3's ReplayBuffer for the observation [normalised state (6); L(l)], one env; a sampled
    transition is given, with probability ``relabel_fraction``, an instruction drawn uniformly
    among those feasible for its episode's start layout, with the reward (times
    ``reward_scale``, the scale the stored rewards carry) and the termination (success) that
    instruction gives at the transition's next state.

    With ``progress_fraction`` > 0, that fraction of the relabelled transitions is given instead
    the feasible instruction its transition brought closest to done: the one whose scored objects'
    summed distance to their goals fell most from the transition's state to its next state (ties
    broken uniformly). This is HER's "achieved goal" idea for instructions: a transition that
    pushed the blue puck 8 cm North is shown as one of "BLUE NORTH SELF", where a uniform draw
    shows it so once in as many relabels as its layout has feasible instructions (8-22). Not in
    the paper.

    Extra arguments (``replay_buffer_kwargs``): ``task``, ``relabel_fraction`` in [0, 1],
    ``reward_scale`` (> 0), ``progress_fraction`` in [0, 1] (0: every relabel uniform, the
    draws as before the option existed), ``context_width`` (>= 0): that many columns after L(l)
    that do not depend on the instruction (the episode's start state, GT Hier's "start" context),
    kept as they are by a relabel.

    Episodes added while ``keep_new_instructions`` is True (demonstrations: gt_hier.add_demonstrations
    with ``relabel=False``) are never relabelled: their decisions are sampled under their own
    instruction only."""

    def __init__(self, buffer_size: int, observation_space, action_space, device="auto", n_envs: int = 1,
                 optimize_memory_usage: bool = False, handle_timeout_termination: bool = True, *,
                 task: str, relabel_fraction: float, reward_scale: float = 1.0, progress_fraction: float = 0.0,
                 context_width: int = 0):
        if not 0.0 <= float(relabel_fraction) <= 1.0:
            raise ValueError(f"relabel_fraction {relabel_fraction!r} is outside [0, 1]")
        if not 0.0 <= float(progress_fraction) <= 1.0:
            raise ValueError(f"progress_fraction {progress_fraction!r} is outside [0, 1]")
        if not float(reward_scale) > 0.0:
            raise ValueError(f"reward_scale {reward_scale!r} must be a positive number")
        if n_envs != 1:
            raise ValueError(f"InstructionRelabelBuffer takes one env (n_envs=1), got n_envs={n_envs}")
        if optimize_memory_usage:
            raise ValueError("InstructionRelabelBuffer keeps next observations: optimize_memory_usage must be False")
        if isinstance(context_width, bool) or not isinstance(context_width, int) or context_width < 0:
            raise ValueError(f"context_width {context_width!r} must be a whole number >= 0")
        width = STATE_WIDTH + encoding_dim(task) + context_width
        if observation_space.shape != (width,):
            raise ValueError(f"observation shape {observation_space.shape} is not [state (6); L(l)] of task "
                             f"{task!r} plus {context_width} context columns: expected ({width},)")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs,
                         optimize_memory_usage, handle_timeout_termination)
        self.task, self.relabel_fraction, self.reward_scale = task, float(relabel_fraction), float(reward_scale)
        self.progress_fraction = float(progress_fraction)
        self.encodings = np.stack([encode(i, task) for i in instruction_set(task)]).astype(np.float32)
        self.episode_of = np.zeros(self.buffer_size, np.int64)
        n_instructions, n_objects = len(self.encodings), len(scene_objects(task))
        self._goals = np.zeros((0, n_instructions, n_objects, 2))
        self._scored = np.zeros((0, n_instructions, n_objects), bool)
        self._feasible = np.zeros((0, n_instructions), bool)
        self._keeps_instruction = np.zeros(0, bool)
        self.episodes = 0
        self._episode_open = False
        #: Whether the episodes that start from now on keep their instruction (never relabelled).
        self.keep_new_instructions = False

    def _start_episode(self, layout: Layout) -> None:
        if self.episodes == len(self._goals):  # grow by doubling (episodes are few: one per 250 steps at most)
            grow = max(16, self.episodes)
            self._goals = np.concatenate([self._goals, np.zeros((grow, *self._goals.shape[1:]))])
            self._scored = np.concatenate([self._scored, np.zeros((grow, *self._scored.shape[1:]), bool)])
            self._feasible = np.concatenate([self._feasible, np.zeros((grow, *self._feasible.shape[1:]), bool)])
            self._keeps_instruction = np.concatenate([self._keeps_instruction, np.zeros(grow, bool)])
        goal_xy, scored, feasible = goal_table(self.task, layout)
        episode = self.episodes
        self._goals[episode], self._scored[episode], self._feasible[episode] = goal_xy, scored, feasible
        self._keeps_instruction[episode] = self.keep_new_instructions
        self.episodes += 1
        self._episode_open = True

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        if not self._episode_open:
            layout = infos[0].get(START_LAYOUT_KEY)
            if not isinstance(layout, Layout):
                raise RuntimeError(f"the step's info has no {START_LAYOUT_KEY!r} Layout (it has {sorted(infos[0])}): "
                                   f"wrap the env in StartLayoutInfo")
            self._start_episode(layout)
        self.episode_of[self.pos] = self.episodes - 1
        super().add(obs, next_obs, action, reward, done, infos)
        if bool(np.asarray(done).reshape(-1)[0]):
            self._episode_open = False

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a buffer pickled before the flag existed (a resumed run's) keeps no episode
        state.setdefault("_keeps_instruction", np.zeros(len(state["_goals"]), bool))
        state.setdefault("keep_new_instructions", False)
        self.__dict__.update(state)

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> ReplayBufferSamples:
        if env is not None:  # the reward is recomputed from the stored state, which VecNormalize would rescale
            raise ValueError("InstructionRelabelBuffer works without VecNormalize (env=None)")
        samples = super()._get_samples(batch_inds, env)  # SB3's draw and copies (CPU tensors)
        if self.relabel_fraction == 0.0:
            return samples
        rows = np.flatnonzero(np.random.random(len(batch_inds)) < self.relabel_fraction)
        # after the draw, so a buffer with no kept episode draws as before the flag existed
        rows = rows[~self._keeps_instruction[self.episode_of[batch_inds[rows]]]]
        if len(rows) == 0:
            return samples
        obs, next_obs = samples.observations.numpy(), samples.next_observations.numpy()  # views: edited in place
        episode = self.episode_of[batch_inds[rows]]
        feasible = self._feasible[episode]
        # uniform among the feasible instructions: the largest of uniform draws over them
        choice = np.where(feasible, np.random.random(feasible.shape), -1.0).argmax(axis=1)
        if self.progress_fraction > 0.0:  # no draw otherwise: the uniform relabels stay as they were
            by_progress = np.random.random(len(rows)) < self.progress_fraction
            if by_progress.any():
                picked = rows[by_progress]
                choice[by_progress] = self._most_progress(obs[picked], next_obs[picked], episode[by_progress])
        encoding = self.encodings[choice]
        columns = slice(STATE_WIDTH, STATE_WIDTH + encoding.shape[1])
        obs[rows, columns] = encoding
        next_obs[rows, columns] = encoding
        reward, success = self._reward_success(batch_inds[rows], next_obs[rows], episode, choice)
        samples.rewards.numpy()[rows, 0] = self.reward_scale * reward
        samples.dones.numpy()[rows, 0] = success
        return samples

    def _most_progress(self, obs, next_obs, episode) -> np.ndarray:
        """Per transition, the feasible instruction of its ``episode`` whose scored objects' summed
        distance to their goals fell most from ``obs``'s state to ``next_obs``'s (ties: uniform)."""
        goal_xy, scored = self._goals[episode], self._scored[episode]  # (n, K, objects, 2), (n, K, objects)

        def task_reward(states):  # the task's reward (minus the summed distance) under every instruction
            positions = denormalise(states[:, :STATE_WIDTH]).reshape(len(episode), 1, -1, 2)
            return batch_reward_success(np.broadcast_to(positions, goal_xy.shape), goal_xy, scored)[0]

        progress = task_reward(next_obs) - task_reward(obs)
        # progress within 10 micrometres ties (a resting puck's float32 jitter is about 0.1 of that;
        # e.g. nothing moved), and ties are broken uniformly
        progress = np.round(progress, 5) + 1e-9 * np.random.random(progress.shape)
        return np.where(self._feasible[episode], progress, -np.inf).argmax(axis=1)

    def _reward_success(self, indices, next_obs, episode, choice) -> tuple[np.ndarray, np.ndarray]:
        """The task's reward and success of the transitions at ``indices`` under instruction
        ``choice`` of their ``episode``: those of the next state (one env step)."""
        positions = denormalise(next_obs[:, :STATE_WIDTH]).reshape(len(indices), -1, 2)
        return batch_reward_success(positions, self._goals[episode, choice], self._scored[episode, choice])



class DecisionRelabelBuffer(InstructionRelabelBuffer):
    """:class:`InstructionRelabelBuffer` for a goal-choosing level (GT Hier + relabel): one
    transition is one decision, up to ``path_length`` env steps of the frozen controller, whose
    reward is the sum of the task's step rewards and whose termination is a success at any of
    them (goal_choosing.GoalChoosingEnv). So the buffer keeps each decision's path of states
    (``info["path_states"]``: the env needs ``record_path=True``) and a relabelled decision's
    reward is the sum of the new instruction's step rewards up to its first success, where the
    episode would have ended, and its termination whether that success happened. The decision's
    action means the same under any instruction (a target from the start layout or a goal near the
    current state), so it is kept.

    Extra argument (``replay_buffer_kwargs``): ``path_length`` (> 0), besides the parent's."""

    def __init__(self, buffer_size: int, observation_space, action_space, device="auto", n_envs: int = 1,
                 optimize_memory_usage: bool = False, handle_timeout_termination: bool = True, *,
                 task: str, relabel_fraction: float, path_length: int, reward_scale: float = 1.0,
                 progress_fraction: float = 0.0, context_width: int = 0):
        if not int(path_length) > 0:
            raise ValueError(f"path_length {path_length!r} must be a positive whole number")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, optimize_memory_usage,
                         handle_timeout_termination, task=task, relabel_fraction=relabel_fraction,
                         reward_scale=reward_scale, progress_fraction=progress_fraction,
                         context_width=context_width)
        self.path_length = int(path_length)
        # the observation's float32 states, kept as float64: a relabel under the decision's own
        # instruction gives back its stored reward to 1e-6 (tests/test_decision_relabel.py)
        self.paths = np.zeros((self.buffer_size, self.path_length, STATE_WIDTH), np.float64)
        self.path_steps = np.zeros(self.buffer_size, np.int64)

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        path = np.asarray(infos[0].get(PATH_STATES_KEY, np.zeros((0, STATE_WIDTH))), np.float64)
        if path.ndim != 2 or not 0 < len(path) <= self.path_length or path.shape[1] != STATE_WIDTH:
            raise RuntimeError(f"the decision's info has no {PATH_STATES_KEY!r} of 1 to {self.path_length} states "
                               f"of {STATE_WIDTH} (got shape {path.shape}): build the GoalChoosingEnv with "
                               f"record_path=True")
        self.paths[self.pos, :len(path)], self.path_steps[self.pos] = path, len(path)
        super().add(obs, next_obs, action, reward, done, infos)

    def _reward_success(self, indices, next_obs, episode, choice) -> tuple[np.ndarray, np.ndarray]:
        n, steps = len(indices), self.path_length
        positions = self.paths[indices].reshape(n * steps, -1, 2)
        goal_xy = np.repeat(self._goals[episode, choice], steps, axis=0)
        scored = np.repeat(self._scored[episode, choice], steps, axis=0)
        step_reward, step_success = (x.reshape(n, steps) for x in batch_reward_success(positions, goal_xy, scored))
        recorded = np.arange(steps)[None, :] < self.path_steps[indices][:, None]
        step_success &= recorded
        success = step_success.any(axis=1)
        # the steps up to the first success (the episode ends there), or all the recorded ones
        first = np.where(success, step_success.argmax(axis=1), steps)
        counted = recorded & (np.arange(steps)[None, :] <= first[:, None])
        return np.where(counted, step_reward, 0.0).sum(axis=1), success
