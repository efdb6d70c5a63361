"""The two-level structure IFIG and GT Hierarchical share: a high level chooses a goal every 25
steps, a frozen goal-reaching controller acts toward it.

* :class:`GoalChoosingEnv` (the high level's MDP): observation ``[encode(o_t); L(l)]`` (plus an
  optional ``context``, below), action a
  goal in a box; one step runs the frozen controller for 25 env steps toward the goal and
  returns the sum of the task rewards; 10 goals per episode. ``encode`` is the hook that makes
  the two methods: IFIG's VAE (z = encoder mean of the image; goals are latents), or GT
  Hierarchical's ground truth (the 6-d state; goals are states).
* How an action becomes a goal is the second hook: :class:`AbsoluteGoals` (the action is the goal,
  in a box: the paper's IFIG) or :class:`RelativeGoals` (the goal is an anchor code plus a bounded
  step, so the zero action means "stay": GT Hier from the current state, IFIG from the episode's
  first latent code).
* ``context(code, info, start)``: what a variant's high level sees besides ``[encode(o_t); L(l)]``
  (``start`` is the episode's first code), appended to its observation; None for the paper's
  methods. GT Hier's variants use it (ifig_bench/methods/gt_hier.py: ``HIGH_CONTEXTS``).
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

from ifig_bench.methods.resume import ResumableWrapper
from ifig_bench.methods.sac import act_deterministic
from tasks import spec

#: TASK_SPEC "Agents": the controller's path length, and goals per high-level episode.
CONTROLLER_PATH_LENGTH = 25
GOALS_PER_EPISODE = spec.MAX_EPISODE_STEPS // CONTROLLER_PATH_LENGTH  # 10
#: The info key of a decision's path of states (GoalChoosingEnv ``record_path``).
PATH_STATES_KEY = "path_states"


class AbsoluteGoals:
    """The action is the goal, clipped to the box ``[low, high]``."""

    def __init__(self, low, high):
        self.low, self.high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        self.action_space = spaces.Box(self.low, self.high, self.low.shape, np.float32)

    uses_start = False

    def __call__(self, code, action, start=None) -> np.ndarray:
        return np.clip(np.asarray(action, np.float32), self.low, self.high)


#: What a relative goal is measured from: the code now, or the episode's first code.
GOAL_ANCHORS = ("current", "start")


class RelativeGoals:
    """goal = clip(anchor[entries] + max_step * action, low, high), action in [-1, 1]^k: the goal
    moves the coded entities ``entries`` (indices into the code) by at most ``max_step`` (a number,
    or one per entry) each coordinate, and the zero action keeps them where the anchor has them.
    The anchor is the current code (``anchor="current"``: zero means "stay where you are") or the
    episode's first code (``"start"``: zero means "leave the scene as it began", and an instruction
    measured from the start, SELF, asks for the same action at every decision). What the code
    holds that no goal names (a landmark nothing can move) is left out of the goal."""

    def __init__(self, entries, max_step, low, high, anchor: str = "current"):
        if anchor not in GOAL_ANCHORS:
            raise ValueError(f"unknown goal anchor {anchor!r}; allowed: {', '.join(GOAL_ANCHORS)}")
        self.entries = np.asarray(entries, int)
        self.max_step = np.asarray(max_step, np.float32)
        self.low, self.high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        self.anchor = anchor
        self.uses_start = anchor == "start"
        self.action_space = spaces.Box(-1.0, 1.0, (len(self.entries),), np.float32)

    def __call__(self, code, action, start=None) -> np.ndarray:
        if self.uses_start and start is None:
            raise ValueError("a start-anchored goal needs the episode's first code (start=...)")
        base = start if self.uses_start else code
        step = self.max_step * np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        return np.clip(np.asarray(base, np.float32)[self.entries] + step, self.low, self.high).astype(np.float32)


class GoalChoosingEnv(ResumableWrapper, gym.Wrapper):
    """The high level's MDP over a frozen controller.

    ``encode(observation)`` is what the high level and the controller see of the raw
    observation; ``observation_space`` is the space of ``[encode(o); L(l)]``; ``goals`` turns an
    action into a goal (:class:`AbsoluteGoals`, :class:`RelativeGoals`) and gives the action
    space. ``info`` of a step adds the goal and the achieved code's distance to it
    (``achieved(code)``: the part of the code the goal names; all of it by default).

    ``context(code, info, start)`` (optional): appended to the observation after L(l), computed at
    reset and after every step (``start``: the episode's first code).

    ``record_path=True``: a step's info also holds ``"path_states"``, the task state (the raw
    observation's ``"state"``, metres) after each of its env steps, (steps, state dim): what
    instruction_relabel.DecisionRelabelBuffer recomputes a decision's reward from.

    Resumable mid-episode (ifig_bench/methods/resume.py): a checkpoint stores the current code,
    instruction, goal count and last info (and with a context, the start code and the context);
    the env below replays the task episode.
    """

    resume_fields = ("_code", "_instruction", "_goals", "last_info")
    context_resume_fields = ("_start", "_context")

    def __init__(self, env: gym.Env, encode: Callable[[dict], np.ndarray],
                 controller: Callable[[np.ndarray, np.ndarray], np.ndarray], goals,
                 observation_space: spaces.Box, *, goal_steps: int = CONTROLLER_PATH_LENGTH,
                 goals_per_episode: int = GOALS_PER_EPISODE,
                 achieved: Callable[[np.ndarray], np.ndarray] | None = None,
                 context: Callable[[np.ndarray, dict, np.ndarray], np.ndarray] | None = None,
                 record_path: bool = False):
        super().__init__(env)
        self.record_path = bool(record_path)
        self.encode, self.controller, self.goals = encode, controller, goals
        self.achieved = achieved or (lambda code: code)
        self.context = context
        if context is not None:  # only then: checkpoints of the paper's methods keep their fields
            self.resume_fields = type(self).resume_fields + self.context_resume_fields
        elif getattr(goals, "uses_start", False):  # start-anchored goals: the start code too
            self.resume_fields = type(self).resume_fields + ("_start",)
        self._start = None
        self._context = np.zeros(0, np.float32)
        self.observation_space = observation_space
        self.action_space = goals.action_space
        self.goal_steps, self.goals_per_episode = goal_steps, goals_per_episode
        self._code = self._instruction = None
        self._goals = 0
        self.last_info: dict = {}

    @property
    def start_code(self) -> np.ndarray | None:
        """The episode's first encoding (a copy; None before the first reset): what start-anchored
        goals are measured from."""
        return None if self._start is None else self._start.copy()

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._code, self._instruction, self._context]).astype(np.float32)

    def _update_context(self, info) -> None:
        if self.context is not None:
            self._context = np.asarray(self.context(self._code, info, self._start), np.float32)

    def reset(self, *, seed=None, options=None):
        if self.restoring():  # a checkpoint's episode, where it stood
            self.env.reset(seed=seed, options=options)
            self.apply_restore()
            return self._obs(), self.last_info
        obs, info = self.env.reset(seed=seed, options=options)
        self._code = self.encode(obs)
        self._start = self._code.copy()
        self._instruction = np.asarray(obs["instruction"], np.float32)
        self._goals = 0
        self.last_info = info
        self._update_context(info)
        return self._obs(), info

    def step(self, action):
        goal = self.goals(self._code, action, start=self._start)
        total, terminated, truncated, info = 0.0, False, False, self.last_info
        path = []
        for _ in range(self.goal_steps):
            obs, r, terminated, truncated, info = self.env.step(self.controller(self._code, goal))
            self._code = self.encode(obs)
            if self.record_path:
                path.append(np.asarray(obs["state"], np.float64))
            total += float(r)
            if terminated or truncated:
                break
        self._goals += 1
        truncated = bool(truncated or (not terminated and self._goals >= self.goals_per_episode))
        self.last_info = info
        self._update_context(info)
        distance = float(np.linalg.norm(np.asarray(self.achieved(self._code), np.float32) - goal))
        step_info = {**info, "goal": goal, "goal_distance": distance}
        if self.record_path:
            step_info[PATH_STATES_KEY] = np.stack(path)
        return self._obs(), total, bool(terminated), truncated, step_info


class GoalReachingController:
    """The frozen controller: (code, goal) -> action, from an SB3 SAC trained on a goal env
    (``{observation: c, achieved_goal: achieved(c), desired_goal: g}``; ``achieved`` is the part of
    the code a goal names, all of it by default)."""

    def __init__(self, model, achieved: Callable[[np.ndarray], np.ndarray] | None = None):
        self.model = model
        self.achieved = achieved or (lambda code: code)

    def __call__(self, code, goal) -> np.ndarray:
        c = np.asarray(code, np.float32)
        return act_deterministic(self.model, {"observation": c,
                                              "achieved_goal": np.asarray(self.achieved(c), np.float32),
                                              "desired_goal": np.asarray(goal, np.float32)})


class HierarchicalPolicy:
    """Both levels on the raw env: every ``goal_steps`` steps the high level chooses an action from
    ``[encode(o_t); L(l)]`` (plus ``context(code, info, start)`` if given, as in
    :class:`GoalChoosingEnv`), ``goal_map`` makes it a goal, and the controller acts toward it.
    ``goals`` keeps the episode's goals (IFIG pictures them)."""

    def __init__(self, encode: Callable[[dict], np.ndarray], controller: GoalReachingController, high_level,
                 goal_map, goal_steps: int,
                 context: Callable[[np.ndarray, dict, np.ndarray], np.ndarray] | None = None):
        self.encode, self.controller, self.high_level = encode, controller, high_level
        self.goal_map, self.goal_steps, self.context = goal_map, goal_steps, context
        self.goals: list[np.ndarray] = []
        self._t = 0
        self._goal = self._start = None

    def reset(self, observation, info) -> None:
        self.goals, self._t = [], 0
        uses_start = self.context is not None or getattr(self.goal_map, "uses_start", False)
        self._start = self.encode(observation) if uses_start else None

    def act(self, observation, info) -> np.ndarray:
        code = self.encode(observation)
        if self._t % self.goal_steps == 0:
            parts = [code, np.asarray(observation["instruction"], np.float32)]
            if self.context is not None:
                parts.append(np.asarray(self.context(code, info, self._start), np.float32))
            high_obs = np.concatenate(parts).astype(np.float32)
            self._goal = self.goal_map(code, act_deterministic(self.high_level, high_obs), start=self._start)
            self.goals.append(self._goal.copy())
        self._t += 1
        return self.controller(code, self._goal)
