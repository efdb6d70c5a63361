"""Skew-Fit (Pong et al. 2020): goals drawn from the visited states reweighted by p(z)^alpha.

Hand-written because stable-baselines3 has no notion of a goal distribution learnt from data.
Skew-Fit estimates the density of each visited image and samples goals (and the VAE's
fine-tuning data) with weights proportional to p^alpha, alpha < 0 (TASK_SPEC: alpha = -1), so
rarely visited states become goals more often and the state coverage grows. We estimate the
density in the VAE's latent space with a Gaussian kernel density over a random reference subset
(cheap, and monotone in the same sense as Skew-Fit's importance-sampled VAE likelihood: states
in crowded regions of the latent space get high p and low weight).

:class:`GoalPool` holds the images the agent has seen (exploration data plus every frame the
goal-reaching controller visits), their current latents and the skewed weights.

:class:`LatentGoalEnv` is the controller's MDP of the Skew-Fit phase: observation
``{observation: z_t, achieved_goal: z_t, desired_goal: z_g}`` (SB3's goal-env convention, so
HerReplayBuffer can relabel goals from the future of the trajectory), reward ``-|z_{t+1} - z_g|``
(``compute_reward``), path length 25, goals drawn from a :class:`GoalPool` skewed by p(z)^alpha.
Task-agnostic: it sees no instruction and no task reward. The underlying env is reset every
``paths_per_reset`` paths (10 x 25 = 250 steps, the task's episode), so the controller learns
from the states it will start from when the meta-controller drives it. Every frame is stored in
the pool, and every transition's (frame, next frame, goal frame) indices are logged so the replay
buffer can be re-encoded after the VAE is fine-tuned (:func:`reencode_replay_buffer`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from ifig_bench.methods.fast_sac import FastHerReplayBuffer
from ifig_bench.methods.goal_choosing import CONTROLLER_PATH_LENGTH, GOALS_PER_EPISODE
from ifig_bench.methods.resume import ResumableWrapper

#: TASK_SPEC "Agents": Skew-Fit's skew exponent.
SKEW_ALPHA = -1.0


def kde_log_density(latents: np.ndarray, reference: np.ndarray, bandwidth: float | None = None) -> np.ndarray:
    """log p(z) of each latent under a Gaussian KDE centred on ``reference`` (Scott's bandwidth
    per dimension unless ``bandwidth`` is given)."""
    latents = np.asarray(latents, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    n, d = reference.shape
    if bandwidth is None:
        scale = np.maximum(reference.std(axis=0), 1e-3) * n ** (-1.0 / (d + 4))
    else:
        scale = np.full(d, float(bandwidth))
    out = np.empty(len(latents))
    for start in range(0, len(latents), 1024):
        diff = (latents[start : start + 1024, None, :] - reference[None, :, :]) / scale
        log_k = -0.5 * np.sum(diff**2, axis=2)
        m = log_k.max(axis=1, keepdims=True)
        out[start : start + 1024] = (m[:, 0] + np.log(np.exp(log_k - m).mean(axis=1))
                                     - np.sum(np.log(scale)) - 0.5 * d * np.log(2 * np.pi))
    return out


def skew_weights(log_density: np.ndarray, alpha: float = SKEW_ALPHA, clip_quantile: float = 0.01) -> np.ndarray:
    """Normalised sampling weights proportional to p^alpha (computed in log space).

    Skew-Fit clips extreme weights for stability; we clip the log density at ``clip_quantile``
    from below so one outlier cannot take all the probability mass."""
    log_density = np.asarray(log_density, dtype=np.float64)
    if len(log_density) > 1 and clip_quantile > 0:
        log_density = np.maximum(log_density, np.quantile(log_density, clip_quantile))
    log_w = alpha * log_density
    log_w -= log_w.max()
    w = np.exp(log_w)
    return w / w.sum()


class GoalPool:
    """Images seen so far, their latents under the current VAE, and Skew-Fit weights."""

    def __init__(self, capacity: int, image_shape=(48, 48, 3), latent_dim: int = 6, alpha: float = SKEW_ALPHA,
                 reference_size: int = 1000):
        self.images = np.zeros((capacity, *image_shape), np.uint8)
        self.latents = np.zeros((capacity, latent_dim), np.float32)
        self.size = 0
        self.alpha = alpha
        self.reference_size = reference_size
        self._weights: np.ndarray | None = None

    @property
    def capacity(self) -> int:
        return len(self.images)

    def add(self, image: np.ndarray, latent: np.ndarray) -> int:
        """Store one frame; returns its index. Raises when full (the preset sizes the pool)."""
        if self.size >= self.capacity:
            raise RuntimeError(f"goal pool is full ({self.capacity} images); raise the preset's pool size")
        self.images[self.size] = image
        self.latents[self.size] = latent
        self.size += 1
        return self.size - 1

    def add_many(self, images: np.ndarray, latents: np.ndarray) -> None:
        for image, latent in zip(images, latents):
            self.add(image, latent)

    def reencode(self, vae) -> None:
        """Recompute every latent with ``vae`` (after it was fine-tuned) and the weights."""
        self.latents[: self.size] = vae.encode(self.images[: self.size])
        self.update_weights(np.random.default_rng(0))

    def update_weights(self, rng: np.random.Generator) -> np.ndarray:
        z = self.latents[: self.size]
        ref = z if self.size <= self.reference_size else z[rng.choice(self.size, self.reference_size, replace=False)]
        self._weights = skew_weights(kde_log_density(z, ref), self.alpha)
        return self._weights

    @property
    def weights(self) -> np.ndarray:
        """Weights over the first ``len(weights)`` images: frames added since the last
        :meth:`update_weights` (a KDE pass, done once per Skew-Fit round) are not goals yet."""
        if self._weights is None:
            self.update_weights(np.random.default_rng(self.size))
        return self._weights

    def sample_indices(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Indices drawn from the skewed distribution p^alpha."""
        w = self.weights
        return rng.choice(len(w), size=n, p=w)

    def state(self) -> dict:
        return {"images": self.images[: self.size], "latents": self.latents[: self.size]}

    def load_state(self, state: dict) -> None:
        n = len(state["images"])
        if n > self.capacity:
            raise RuntimeError(f"saved goal pool holds {n} images, more than capacity {self.capacity}")
        self.images[:n] = state["images"]
        self.latents[:n] = state["latents"]
        self.size = n
        self._weights = None


# -- the controller's MDP in latent space --------------------------------------------------------
def latent_reward(achieved, desired) -> np.ndarray:
    """-|z - z_g| (Euclidean), batched over leading axes."""
    return -np.linalg.norm(np.asarray(achieved, np.float32) - np.asarray(desired, np.float32),
                           axis=-1).astype(np.float32)


class LatentGoalEnv(ResumableWrapper, gym.Wrapper):
    """Skew-Fit's controller MDP in the VAE's latent space (module docstring). Resumable at any
    step (ifig_bench/methods/resume.py): its generator, counters, current frame, goal and latents
    are stored; the task env below replays its episode; the pool and the transition log are the
    checkpoint's own files."""

    resume_fields = ("rng", "_needs_reset", "_paths", "_t", "_frame", "_goal", "_z", "_zg")

    def __init__(self, env: gym.Env, vae, pool: GoalPool, *, seed: int = 0,
                 path_length: int = CONTROLLER_PATH_LENGTH, paths_per_reset: int = GOALS_PER_EPISODE,
                 goal_pictures=None):
        super().__init__(env)
        #: ``goal_pictures(state, rng) -> image | None`` (optional): each path's goal is that picture
        #: (a scene its start can reach, ifig.LayoutGoalPictures) instead of a pool draw; a None
        #: (no picture found) falls back to the pool. The pictures join the pool (the VAE's
        #: fine-tuning data, and the replay buffer's re-encoding finds their latents there).
        self.goal_pictures = goal_pictures
        self.picture_goals = self.fallback_goals = 0
        self._state = None
        if goal_pictures is not None:
            self.resume_fields = type(self).resume_fields + ("_state", "picture_goals", "fallback_goals")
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

    def _store(self, obs) -> None:
        self._z = self.vae.encode(obs["image"])
        self._frame = self.pool.add(obs["image"], self._z)
        if self.goal_pictures is not None:  # their goals start from the true state; the controller never sees it
            self._state = np.array(obs["state"], np.float64)

    def _draw_goal(self) -> None:
        picture = None if self.goal_pictures is None else self.goal_pictures(self._state, self.rng)
        if picture is not None:
            self._zg = self.vae.encode(picture)
            self._goal = self.pool.add(picture, self._zg)
            self.picture_goals += 1
            return
        if self.goal_pictures is not None:
            self.fallback_goals += 1
        self._goal = int(self.pool.sample_indices(self.rng, 1)[0])
        self._zg = self.pool.latents[self._goal].copy()

    def reset(self, *, seed=None, options=None):
        if self.restoring():  # a checkpoint's path, where it stood (its frames are in the pool already)
            self.env.reset(seed=seed, options=options)
            self.apply_restore()
            return self._obs(), {}
        if self._needs_reset or self._paths >= self.paths_per_reset:
            obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)) if seed is None else seed)
            self._store(obs)
            self._needs_reset, self._paths = False, 0
        self._draw_goal()
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)  # task reward and success ignored
        previous = self._frame
        self._store(obs)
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
        return self._obs(), float(-distance), False, bool(done), {
            "latent_distance": distance, "physics_fault": bool(info.get("physics_fault", False))}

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


class SkewFitReplayBuffer(FastHerReplayBuffer):
    """Skew-Fit's goal relabelling: of each sampled batch, ``rollout_fraction`` keeps the goal the
    path was collected with, ``prior_fraction`` gets a goal drawn from the VAE's prior N(0, I) and
    the rest a goal from the same trajectory's future (SB3's "future" strategy); rewards of the
    relabelled ones are recomputed with the env's ``compute_reward``. rlkit's Skew-Fit pusher uses
    0.2 / 0.5 / 0.3. Hand-written because SB3's HerReplayBuffer relabels with one strategy only;
    the batch assembly and the draws are FastHerReplayBuffer's (SB3's), the prior draws come after
    them from numpy's global generator (which SB3 seeds), so a seed gives the same batches.
    ``n_sampled_goal`` is unused (the fractions replace SB3's her_ratio)."""

    def __init__(self, *args, rollout_fraction: float = 0.2, prior_fraction: float = 0.5, **kwargs):
        super().__init__(*args, **kwargs)
        for name, value in (("rollout_fraction", rollout_fraction), ("prior_fraction", prior_fraction)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} = {value!r}; expected a fraction in [0, 1]")
        if rollout_fraction + prior_fraction > 1.0 + 1e-9:
            raise ValueError(f"rollout_fraction + prior_fraction = {rollout_fraction + prior_fraction}; "
                             "they must leave a fraction >= 0 for future goals")
        self.rollout_fraction, self.prior_fraction = float(rollout_fraction), float(prior_fraction)

    def split(self, batch_size: int) -> tuple[int, int, int]:
        """(rollout, prior, future) counts of a batch: the batch is laid out in that order."""
        n_prior = int(self.prior_fraction * batch_size)
        n_rollout = int(round(self.rollout_fraction * batch_size))
        n_rollout = min(n_rollout, batch_size - n_prior)
        return n_rollout, n_prior, batch_size - n_rollout - n_prior

    def sample(self, batch_size: int, env=None) -> DictReplayBufferSamples:
        batch_indices, env_indices = self.draw_transitions(batch_size)
        n_rollout, n_prior, n_future = self.split(batch_size)
        obs = {key: o[batch_indices, env_indices, :] for key, o in self.observations.items()}
        next_obs = {key: o[batch_indices, env_indices, :] for key, o in self.next_observations.items()}
        rewards = self.rewards[batch_indices, env_indices].reshape(-1, 1).copy()
        relabelled = slice(n_rollout, batch_size)
        if n_future > 0:
            future = slice(n_rollout + n_prior, batch_size)
            goals = self._sample_goals(batch_indices[future], env_indices[future])
            obs["desired_goal"][future] = goals
            next_obs["desired_goal"][future] = goals
        if n_prior > 0:
            prior = slice(n_rollout, n_rollout + n_prior)
            goals = np.random.standard_normal((n_prior, *obs["desired_goal"].shape[1:])).astype(np.float32)
            obs["desired_goal"][prior] = goals
            next_obs["desired_goal"][prior] = goals
        if n_prior + n_future > 0:
            infos = [{} for _ in range(n_prior + n_future)]
            new = self.env.env_method("compute_reward", next_obs["achieved_goal"][relabelled],
                                      next_obs["desired_goal"][relabelled], infos, indices=[0])[0]
            rewards[relabelled] = np.asarray(new, np.float32).reshape(-1, 1)
        return self.samples(obs, next_obs, rewards, batch_indices, env_indices, env)
