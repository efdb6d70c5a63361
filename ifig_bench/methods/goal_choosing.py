"""The two-level structure IFIG and GT Hierarchical share: a high level chooses a goal every 25
steps, a frozen goal-reaching controller acts toward it.

* :class:`GoalChoosingEnv` (the high level's MDP): observation ``[encode(o_t); L(l)]``, action a
  goal in a box; one step runs the frozen controller for 25 env steps toward the goal and
  returns the sum of the task rewards; 10 goals per episode. ``encode`` is the hook that makes
  the two methods: IFIG's VAE (z = encoder mean of the image; goals are latents), or GT
  Hierarchical's ground truth (the 6-d state; goals are states).
* :class:`GoalReachingController`: a trained SB3 goal-conditioned SAC, (code, goal) -> action.
* :class:`HierarchicalPolicy`: both levels on the raw env, for evaluation.

The controller's own MDP differs between the methods (IFIG's lives in the VAE's latent space
with a Skew-Fit goal pool, :class:`~ifig_bench.methods.skewfit.LatentGoalEnv`; GT Hier's on the
state, :class:`~ifig_bench.methods.gt_hier.StateGoalEnv`).
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ifig_bench.methods.sac import act_deterministic
from tasks import spec

#: TASK_SPEC "Agents": the controller's path length, and goals per high-level episode.
CONTROLLER_PATH_LENGTH = 25
GOALS_PER_EPISODE = spec.MAX_EPISODE_STEPS // CONTROLLER_PATH_LENGTH  # 10


class GoalChoosingEnv(gym.Wrapper):
    """The high level's MDP over a frozen controller.

    ``encode(observation)`` is what the high level and the controller see of the raw
    observation; ``observation_space`` is the space of ``[encode(o); L(l)]``; goals are clipped
    to ``[goal_low, goal_high]``. ``info`` of a step adds the goal and the code's distance to it.
    """

    def __init__(self, env: gym.Env, encode: Callable[[dict], np.ndarray],
                 controller: Callable[[np.ndarray, np.ndarray], np.ndarray], goal_low, goal_high,
                 observation_space: spaces.Box, *, goal_steps: int = CONTROLLER_PATH_LENGTH,
                 goals_per_episode: int = GOALS_PER_EPISODE):
        super().__init__(env)
        self.encode, self.controller = encode, controller
        self.observation_space = observation_space
        low, high = np.asarray(goal_low, np.float32), np.asarray(goal_high, np.float32)
        self.action_space = spaces.Box(low, high, low.shape, np.float32)
        self.goal_steps, self.goals_per_episode = goal_steps, goals_per_episode
        self._code = self._instruction = None
        self._goals = 0
        self.last_info: dict = {}

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._code, self._instruction]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._code = self.encode(obs)
        self._instruction = np.asarray(obs["instruction"], np.float32)
        self._goals = 0
        self.last_info = info
        return self._obs(), info

    def step(self, action):
        goal = np.clip(np.asarray(action, np.float32), self.action_space.low, self.action_space.high)
        total, terminated, truncated, info = 0.0, False, False, self.last_info
        for _ in range(self.goal_steps):
            obs, r, terminated, truncated, info = self.env.step(self.controller(self._code, goal))
            self._code = self.encode(obs)
            total += float(r)
            if terminated or truncated:
                break
        self._goals += 1
        truncated = bool(truncated or (not terminated and self._goals >= self.goals_per_episode))
        self.last_info = info
        distance = float(np.linalg.norm(np.asarray(self._code, np.float32) - goal))
        return self._obs(), total, bool(terminated), truncated, {**info, "goal": goal, "goal_distance": distance}


class GoalReachingController:
    """The frozen controller: (code, goal) -> action, from an SB3 SAC trained on a goal env
    (``{observation: c, achieved_goal: c, desired_goal: g}``)."""

    def __init__(self, model):
        self.model = model

    def __call__(self, code, goal) -> np.ndarray:
        c = np.asarray(code, np.float32)
        return act_deterministic(self.model, {"observation": c, "achieved_goal": c, "desired_goal": np.asarray(goal, np.float32)})


class HierarchicalPolicy:
    """Both levels on the raw env: every ``goal_steps`` steps the high level chooses a goal from
    ``[encode(o_t); L(l)]`` (clipped to ``[low, high]``), and the controller acts toward it.
    ``goals`` keeps the episode's goals (IFIG pictures them)."""

    def __init__(self, encode: Callable[[dict], np.ndarray], controller: GoalReachingController, high_level,
                 low, high, goal_steps: int):
        self.encode, self.controller, self.high_level = encode, controller, high_level
        self.low, self.high, self.goal_steps = low, high, goal_steps
        self.goals: list[np.ndarray] = []
        self._t = 0
        self._goal = None

    def reset(self, observation, info) -> None:
        self.goals, self._t = [], 0

    def act(self, observation, info) -> np.ndarray:
        code = self.encode(observation)
        if self._t % self.goal_steps == 0:
            high_obs = np.concatenate([code, np.asarray(observation["instruction"], np.float32)]).astype(np.float32)
            self._goal = np.clip(act_deterministic(self.high_level, high_obs), self.low, self.high)
            self.goals.append(self._goal.copy())
        self._t += 1
        return self.controller(code, self._goal)
