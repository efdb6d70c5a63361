"""Demonstrated episodes in an SB3 off-policy replay buffer, before the learner starts.

Written here because SB3 has no demonstration loader for its off-policy buffers. Each transition
is stored as SB3's own rollout loop stores one of a one-env VecEnv: the observation before and
after, the action, the reward the (wrapped) env gives, ``done`` for termination or truncation and
the step's info with ``TimeLimit.truncated`` set where a time limit cut the episode, so
the buffer's own rules (SB3's ``handle_timeout_termination``, an instruction-relabelling buffer's
start layouts) treat a demonstrated transition like one of the learner's.

The demonstrator is any object with the evaluation policies' protocol (``reset(observation,
info)``, then ``act(observation, info)`` per step) acting on the env's observation as the
learner sees it.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3 import SAC

#: The demonstrations' layouts are the env's seeded stream from the run's seed plus this: never the
#: learner's own episodes (seeded from the run's seed) nor the evaluation set (tasks/evaluation_set).
DEMONSTRATION_SEED_OFFSET = 1_000_000
#: A flat learner's demonstrated episodes are at most its phase's env steps / this: the oracle ends an
#: episode in about 15 steps, so the demonstrations' env steps stay below the phase's own (and a
#: smoke budget gets a few).
STEPS_PER_FLAT_DEMONSTRATION = 25
#: What a run with demonstrations writes beside config.json: their episodes, decisions, success (%).
DEMONSTRATIONS_FILE = "demonstrations.json"


def store_demonstrations(model: SAC, env, demonstrator, episodes: int, seed: int | None) -> dict:
    """``episodes`` episodes of ``demonstrator`` on ``env``'s layout stream from ``seed`` (None: the
    stream where it stands) into ``model``'s replay buffer. Returns the transitions stored
    (``decisions``: one per env step of ``env``) and the demonstrations' success rate (%)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 0:
        raise ValueError(f"episodes {episodes!r} must be a whole number >= 0")
    stored = successes = 0
    for k in range(episodes):
        obs, info = env.reset(seed=seed if k == 0 else None)
        demonstrator.reset(obs, info)
        done = terminated = False
        while not done:
            action = np.asarray(demonstrator.act(obs, info), dtype=np.float32)
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            info = {**info, "TimeLimit.truncated": bool(truncated and not terminated)}
            model.replay_buffer.add(obs[None], next_obs[None], action[None], np.array([reward], np.float32),
                                    np.array([done]), [info])
            obs, stored = next_obs, stored + 1
        successes += bool(terminated)
    return {"decisions": stored, "success": round(100.0 * successes / max(1, episodes), 1)}
