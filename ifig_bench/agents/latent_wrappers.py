"""The two env wrappers that turn the pixel env into IFIG's two MDPs.

Hand-written because they are specific to IFIG: SB3 trains on any gymnasium env, but the
goal-reaching MDP in the VAE's latent space and the goal-choosing MDP on top of a frozen
controller exist only in this method.

* :class:`LatentGoalEnv` (the controller's MDP, Skew-Fit phase): observation
  ``{observation: z_t, achieved_goal: z_t, desired_goal: z_g}`` (SB3's goal-env convention, so
  HerReplayBuffer can relabel goals from the future of the trajectory), reward
  ``-|z_{t+1} - z_g|`` (``compute_reward``), path length 25, goals drawn from a
  :class:`~ifig_bench.agents.skewfit.GoalPool` skewed by p(z)^alpha. Task-agnostic: it sees no
  instruction and no task reward. The underlying env is reset every ``paths_per_reset`` paths
  (10 x 25 = 250 steps, the task's episode), so the controller learns from the states it will
  start from when the meta-controller drives it. Every frame is stored in the pool, and every
  transition's (frame, next frame, goal frame) indices are logged so the replay buffer can be
  re-encoded after the VAE is fine-tuned (:func:`reencode_replay_buffer`).
* :class:`MetaControllerEnv` (the meta-controller's MDP): action a latent goal z_g in the box
  the VAE's latents occupy, observation ``[z_t; L(l)]``; one step runs the frozen controller for
  25 env steps toward z_g and returns the sum of the task rewards; 10 goals per episode.
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ifig_bench.agents.skewfit import GoalPool
from tasks import spec

#: TASK_SPEC "Agents": the controller's path length, and goals per meta-controller episode.
CONTROLLER_PATH_LENGTH = 25
GOALS_PER_EPISODE = spec.MAX_EPISODE_STEPS // CONTROLLER_PATH_LENGTH  # 10


def latent_reward(achieved, desired) -> np.ndarray:
    """-|z - z_g| (Euclidean), batched over leading axes."""
    return -np.linalg.norm(np.asarray(achieved, np.float32) - np.asarray(desired, np.float32), axis=-1).astype(np.float32)


class LatentGoalEnv(gym.Wrapper):
    def __init__(self, env: gym.Env, vae, pool: GoalPool, *, seed: int = 0,
                 path_length: int = CONTROLLER_PATH_LENGTH, paths_per_reset: int = GOALS_PER_EPISODE):
        super().__init__(env)
        if "image" not in env.observation_space.spaces:
            raise ValueError("LatentGoalEnv needs an env made with include_image=True")
        self.vae, self.pool = vae, pool
        d = vae.config.latent_dim
        box = spaces.Box(-np.inf, np.inf, (d,), np.float32)
        self.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = env.action_space
        self.path_length, self.paths_per_reset = path_length, paths_per_reset
        self.rng = np.random.default_rng(seed)
        self._needs_reset, self._paths = True, 0
        self._t = 0
        self._frame = self._goal = -1
        self._z = self._zg = None
        #: one (frame, next frame, goal frame) triple per step, in the order SB3 stores them
        self.transitions: list[tuple[int, int, int]] = []
        #: final latent distance of each finished path (the controller's learning curve)
        self.path_distances: list[float] = []

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self._z.copy(), "achieved_goal": self._z.copy(), "desired_goal": self._zg.copy()}

    def _store(self, image) -> None:
        self._z = self.vae.encode(image)
        self._frame = self.pool.add(image, self._z)

    def reset(self, *, seed=None, options=None):
        if self._needs_reset or self._paths >= self.paths_per_reset:
            obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)) if seed is None else seed)
            self._store(obs["image"])
            self._needs_reset, self._paths = False, 0
        self._goal = int(self.pool.sample_indices(self.rng, 1)[0])
        self._zg = self.pool.latents[self._goal].copy()
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)  # task reward and success ignored
        previous = self._frame
        self._store(obs["image"])
        self.transitions.append((previous, self._frame, self._goal))
        self._t += 1
        distance = float(np.linalg.norm(self._z - self._zg))
        done = self._t >= self.path_length or terminated or truncated
        if terminated or truncated:  # the task episode ended (success or time limit): new layout next path
            self._needs_reset = True
        if done:
            self._paths += 1
            self.path_distances.append(distance)
        # the controller's MDP has no terminal state: every end is a time limit
        return self._obs(), float(-distance), False, bool(done), {"latent_distance": distance,
                                                                  "physics_fault": bool(info.get("physics_fault", False))}

    def refresh_latents(self) -> dict[str, np.ndarray]:
        """The current observation re-read from the (re-encoded) pool, after a VAE fine-tune."""
        self._z = self.pool.latents[self._frame].copy()
        self._zg = self.pool.latents[self._goal].copy()
        return self._obs()

    def compute_reward(self, achieved_goal, desired_goal, info):
        return latent_reward(achieved_goal, desired_goal)

    def transition_log(self) -> np.ndarray:
        return np.asarray(self.transitions, dtype=np.int64).reshape(-1, 3)


def reencode_replay_buffer(buffer, transitions: np.ndarray, old_latents: np.ndarray, new_latents: np.ndarray) -> int:
    """Rewrite an SB3 (Her)ReplayBuffer's latent observations and rewards after the VAE changed.

    ``transitions[t]`` = (frame, next frame, goal frame) of the t-th transition added (one env),
    which SB3 stores at position ``t % buffer_size``. The stored values are first checked against
    ``old_latents`` so a mismatch between this bookkeeping and SB3's storage is an error, not a
    silently scrambled buffer. Returns the number of transitions rewritten."""
    size = buffer.buffer_size
    total = len(transitions)
    stored = size if buffer.full else buffer.pos
    if total < stored or (not buffer.full and total != buffer.pos):
        raise RuntimeError(f"replay buffer holds {stored} transitions but the controller env logged {total}")
    t = np.arange(total - stored, total)
    pos = t % size
    frame, nxt, goal = transitions[t, 0], transitions[t, 1], transitions[t, 2]
    if not np.allclose(buffer.observations["observation"][pos, 0], old_latents[frame], atol=1e-4):
        raise RuntimeError("replay buffer contents do not match the controller env's transition log")
    for store, idx in ((buffer.observations, frame), (buffer.next_observations, nxt)):
        store["observation"][pos, 0] = new_latents[idx]
        store["achieved_goal"][pos, 0] = new_latents[idx]
        store["desired_goal"][pos, 0] = new_latents[goal]
    buffer.rewards[pos, 0] = latent_reward(new_latents[nxt], new_latents[goal])
    return len(t)


class MetaControllerEnv(gym.Wrapper):
    def __init__(self, env: gym.Env, vae, controller: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 low: np.ndarray, high: np.ndarray, *, goal_steps: int = CONTROLLER_PATH_LENGTH,
                 goals_per_episode: int = GOALS_PER_EPISODE):
        super().__init__(env)
        if "image" not in env.observation_space.spaces:
            raise ValueError("MetaControllerEnv needs an env made with include_image=True")
        self.vae, self.controller = vae, controller
        d = vae.config.latent_dim
        instruction_dim = env.observation_space["instruction"].shape[0]
        self.observation_space = spaces.Box(-np.inf, np.inf, (d + instruction_dim,), np.float32)
        self.action_space = spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), (d,), np.float32)
        self.goal_steps, self.goals_per_episode = goal_steps, goals_per_episode
        self._z = self._instruction = None
        self._goals = 0
        self.last_info: dict = {}

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._z, self._instruction]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._z = self.vae.encode(obs["image"])
        self._instruction = np.asarray(obs["instruction"], np.float32)
        self._goals = 0
        self.last_info = info
        return self._obs(), info

    def step(self, action):
        goal = np.clip(np.asarray(action, np.float32), self.action_space.low, self.action_space.high)
        total, terminated, truncated, info = 0.0, False, False, self.last_info
        for _ in range(self.goal_steps):
            obs, r, terminated, truncated, info = self.env.step(self.controller(self._z, goal))
            self._z = self.vae.encode(obs["image"])
            total += float(r)
            if terminated or truncated:
                break
        self._goals += 1
        truncated = bool(truncated or (not terminated and self._goals >= self.goals_per_episode))
        self.last_info = info
        info = {**info, "latent_goal": goal, "latent_distance": float(np.linalg.norm(self._z - goal))}
        return self._obs(), total, bool(terminated), truncated, info
