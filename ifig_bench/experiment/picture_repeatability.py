"""Is a picture a function of the state? Two pictures of one state, reached two ways.

A pixel agent's goal picture is rendered from a reset; its controller reaches the goal's state by
moving. If the engine's picture of a state depends on how the hand got there (a redundant arm
that ends in another posture, say), the goal picture shows something no controller may match,
and a reward computed from pictures varies in a way the state cannot tell. The conformance suite
bounds :func:`differing_pixel_share` over :func:`pictures_of_one_state` on every backend; the
tuning scripts (docs/results/tuning/ifig_picture_repeatability.py) add the VAE's view of it.
"""

from __future__ import annotations

import numpy as np

from tasks import spec
from tasks.layout import Layout, sample_layout

#: How far from its position the hand is reset before it is driven back (m), and how close the
#: straight route back may pass a puck's centre (m: the spec's hand clearance plus 1 cm).
DETOUR = 0.12
ROUTE_CLEARANCE = spec.HAND_PUCK_CLEARANCE + 0.01
#: A pixel differs when a channel differs by more than this (of 255).
PIXEL_TOLERANCE = 25.5
#: Steps allowed to drive the hand back (each moves its command at most ACTION_SCALE).
DRIVE_STEPS = 40


def differing_pixel_share(a: np.ndarray, b: np.ndarray) -> float:
    """The share of pixels of two uint8 pictures whose colour differs by more than
    PIXEL_TOLERANCE in some channel."""
    gap = np.abs(np.asarray(a, np.int16) - np.asarray(b, np.int16)).max(axis=-1)
    return float((gap > PIXEL_TOLERANCE).mean())


def pictures_of_one_state(env, layouts: int, seed: int, detour: float = DETOUR) -> list[tuple[dict, dict]]:
    """``layouts`` pairs (observation as reset, observation after the hand was reset ``detour``
    away and driven back to the same position by the env's own actions), on layouts of a seeded
    training stream (never the evaluation set), each with a straight route back that keeps
    ROUTE_CLEARANCE from every puck. ``env`` is an env made with ``include_image=True``. A layout
    whose episode ends on the way (its ARM instruction met) is replaced by another."""
    task = env.unwrapped.task
    pucks = spec.get_task(task).pucks
    rng = np.random.default_rng(seed)
    pairs: list[tuple[dict, dict]] = []
    for attempt in range(50 * layouts):
        layout = sample_layout(task, rng)
        hand = np.asarray(layout.hand, np.float64)
        angle = rng.uniform(0.0, 2 * np.pi)
        away = spec.HAND_WORKSPACE.clip(hand + detour * np.array([np.cos(angle), np.sin(angle)]))
        route = np.linspace(away, hand, 20)
        if min(np.linalg.norm(route - np.asarray(layout.position(p)), axis=1).min() for p in pucks) < ROUTE_CLEARANCE:
            continue
        try:
            moved = Layout.from_positions(task, {**layout.to_dict(), "hand": away.tolist()})
        except ValueError:  # the detour's start is no valid layout
            continue
        placed, _ = env.reset(seed=attempt, options={"layout": layout.to_dict()})
        obs, _ = env.reset(seed=attempt, options={"layout": moved.to_dict()})
        ended = False
        for _ in range(DRIVE_STEPS):
            delta = hand - np.asarray(obs["state"][:2], np.float64)
            action = np.clip(delta / spec.ACTION_SCALE, -1.0, 1.0).astype(np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            ended = terminated or truncated
            if ended:
                break
        if not ended:
            pairs.append((placed, obs))
            if len(pairs) == layouts:
                return pairs
    raise RuntimeError(f"only {len(pairs)} of {layouts} layouts usable in {50 * layouts} attempts")
