"""Reward, success and error: pure functions of object positions and goals (TASK_SPEC)."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from tasks import spec


def distances(positions: Mapping[str, np.ndarray], goal_map: Mapping[str, np.ndarray]) -> dict[str, float]:
    """xy distance (m) of each scored object from its goal."""
    return {o: float(np.linalg.norm(np.asarray(positions[o])[:2] - np.asarray(g)[:2])) for o, g in goal_map.items()}


def reward(dist: Mapping[str, float]) -> float:
    """R(s, l) = - sum over scored objects of the distance to the goal (metres)."""
    return -float(sum(dist.values()))


def is_success(dist: Mapping[str, float]) -> bool:
    """Every scored object within SUCCESS_THRESHOLD of its goal."""
    return all(d <= spec.SUCCESS_THRESHOLD for d in dist.values())


def error_cm(dist: Mapping[str, float]) -> float:
    """Final error of an episode: mean distance over scored objects, in centimetres."""
    return 100.0 * float(np.mean(list(dist.values())))


def batch_reward_success(positions, goal_xy, scored) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reward` and :func:`is_success` for a batch: ``positions`` and ``goal_xy`` (n, m, 2)
    metres for m objects, ``scored`` (n, m) which of them are in the scored set. Returns the
    reward (n,) and success (n,) bools (an object not scored counts for neither)."""
    positions, goal_xy = np.asarray(positions, np.float64), np.asarray(goal_xy, np.float64)
    scored = np.asarray(scored, bool)
    dist = np.linalg.norm(positions[..., :2] - goal_xy[..., :2], axis=-1)
    reward_ = -np.where(scored, dist, 0.0).sum(axis=-1)
    success = np.all(~scored | (dist <= spec.SUCCESS_THRESHOLD), axis=-1)
    return reward_, success
