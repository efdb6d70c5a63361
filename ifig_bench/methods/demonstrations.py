"""Demonstrated episodes in an SB3 off-policy replay buffer, before the learner starts.

Written here because SB3 has no demonstration loader for its off-policy buffers. Each transition
is stored as SB3's own rollout loop stores one of a one-env VecEnv: the observation before and
after, the action, the reward the (wrapped) env gives, ``done`` for termination or truncation and
the step's info with ``TimeLimit.truncated`` set where a time limit cut the episode, so
the buffer's own rules (SB3's ``handle_timeout_termination``, an instruction-relabelling buffer's
start layouts) treat a demonstrated transition like one of the learner's.

The demonstrator is any object with the evaluation policies' protocol (``reset(observation,
info)``, then ``act(observation, info)`` per step) acting on the env's observation as the
learner sees it (and its info). Observations may be arrays or dicts (Pixel Flat's image and
instruction); images are stored channel-first, as SB3's VecTransposeImage gives them to the buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecTransposeImage, unwrap_vec_wrapper

#: The demonstrations' layouts are the env's seeded stream from the run's seed plus this: never the
#: learner's own episodes (seeded from the run's seed) nor the evaluation set (tasks/evaluation_set).
DEMONSTRATION_SEED_OFFSET = 1_000_000
#: A flat learner's demonstrated episodes are at most its phase's env steps / this: the oracle ends an
#: episode in about 15 steps, so the demonstrations' env steps stay below the phase's own (and a
#: smoke budget gets a few).
STEPS_PER_FLAT_DEMONSTRATION = 25
#: What a run with demonstrations writes beside config.json: their episodes, decisions, success (%).
DEMONSTRATIONS_FILE = "demonstrations.json"


@dataclass
class Demonstrations:
    """Demonstrated transitions as SB3's rollout loop would add them, one env step each:
    (observation, next observation, action, reward, done, info), unbatched; and the share of
    episodes the demonstrator ended by success (%)."""

    transitions: list[tuple]
    success: float

    @property
    def decisions(self) -> int:
        return len(self.transitions)

    def summary(self) -> dict:
        return {"decisions": self.decisions, "success": self.success}


def collect_demonstrations(env, demonstrator, episodes: int, seed: int | None) -> Demonstrations:
    """``episodes`` episodes of ``demonstrator`` on ``env``'s layout stream from ``seed`` (None: the
    stream where it stands). Collected before a buffer exists, so that a learner can size its
    buffer to what was shown (an episode's length is known only once it ends)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 0:
        raise ValueError(f"episodes {episodes!r} must be a whole number >= 0")
    transitions, successes = [], 0
    for k in range(episodes):
        obs, info = env.reset(seed=seed if k == 0 else None)
        demonstrator.reset(obs, info)
        done = terminated = False
        while not done:
            action = np.asarray(demonstrator.act(obs, info), dtype=np.float32)
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            transitions.append((obs, next_obs, action, float(reward), bool(done),
                                {**info, "TimeLimit.truncated": bool(truncated and not terminated)}))
            obs = next_obs
        successes += bool(terminated)
    return Demonstrations(transitions, round(100.0 * successes / max(1, episodes), 1))


def _batch_of_one(observation):
    if isinstance(observation, dict):
        return {key: np.asarray(value)[None] for key, value in observation.items()}
    return np.asarray(observation)[None]


def add_demonstrations(model: SAC, demonstrations: Demonstrations) -> None:
    """Put ``demonstrations`` in ``model``'s replay buffer, in order, as SB3's rollout loop adds a
    one-env VecEnv's step: batched, and with images made channel-first where the model's env is
    SB3's VecTransposeImage (the buffer holds the transposed images)."""
    venv = model.get_env()
    transpose = unwrap_vec_wrapper(venv, VecTransposeImage) if venv is not None else None
    for obs, next_obs, action, reward, done, info in demonstrations.transitions:
        obs, next_obs = _batch_of_one(obs), _batch_of_one(next_obs)
        if transpose is not None:
            obs, next_obs = transpose.transpose_observations(obs), transpose.transpose_observations(next_obs)
        model.replay_buffer.add(obs, next_obs, action[None], np.array([reward], np.float32), np.array([done]), [info])


def store_demonstrations(model: SAC, env, demonstrator, episodes: int, seed: int | None) -> dict:
    """:func:`collect_demonstrations` then :func:`add_demonstrations` into ``model``'s buffer.
    Returns the transitions stored (``decisions``: one per env step of ``env``) and the
    demonstrations' success rate (%)."""
    shown = collect_demonstrations(env, demonstrator, episodes, seed)
    add_demonstrations(model, shown)
    return shown.summary()
