"""Reference policies that need no training: a scripted Oracle (the task's upper bound on a
backend), Still (zero action: the error of doing nothing) and Random (uniform random actions:
the other level a learnt policy must beat).

Each is an :class:`ifig_bench.evaluation.Policy` (``reset(observation, info)``,
``act(observation, info) -> action``). The Oracle reads ground truth (the ``state`` observation
and ``info["goals"]``), never the engine, so it runs unchanged on every backend.
"""

from __future__ import annotations

import json
import zlib

import numpy as np

from tasks import spec
from tasks.instructions import ENTITY_OBJECT

#: Radius of the hand's footprint that the Oracle plans with (the closed gripper's fingers
#: reach about 2 cm from the hand's centre at puck height).
HAND_RADIUS = 0.02
#: Hand-centre-to-puck-centre distance at contact.
CONTACT = spec.PUCK_RADIUS + HAND_RADIUS
#: How far behind contact the approach point lies before a push starts.
APPROACH_GAP = 0.012
#: Discs around pucks that the hand's centre must not cross while repositioning.
AVOID_RADIUS = CONTACT + 0.006
#: Orbiting a puck: radius beyond AVOID_RADIUS and the largest angle turned per waypoint.
ORBIT_MARGIN = 0.008
ORBIT_STEP = 0.6
#: Push when the hand is on the puck's far side from the goal within this lateral offset (m)...
PUSH_LATERAL_TOLERANCE = 0.012
#: ...and at most this far behind contact...
PUSH_DEPTH_TOLERANCE = 0.03
#: ...and with its centre outside the puck. Not CONTACT minus a margin: a hand touching the
#: puck on the push line may stand anywhere from PUCK_RADIUS plus its own half-depth, and a
#: gripper thinner than HAND_RADIUS along the push (robosuite's closed RethinkGripper is 5 mm
#: deep East-West) would otherwise be sent back to the approach point at every contact.
PUSH_MIN_BEHIND = spec.PUCK_RADIUS
#: A puck this close to its goal is left alone (the success threshold is 0.025 m).
PUCK_DONE = 0.008
#: The arm's goal is approached to within this.
HAND_DONE = 0.004


class StillPolicy:
    """Zero action: the hand holds its start and nothing moves."""

    name = "still"

    def reset(self, observation, info) -> None:
        pass

    def act(self, observation, info) -> np.ndarray:
        return np.zeros(spec.ACTION_DIM, dtype=np.float32)


class RandomPolicy:
    """Uniform random actions in [-1, 1]^2, seeded.

    Each episode draws from its own stream, ``[seed, crc32(instruction and goals)]``: the same
    episode gets the same actions on every engine (goals are the task's, not the engine's) and
    after a resumed evaluation, whatever ran before it."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, observation, info) -> None:
        episode = json.dumps([info["instruction"], info["goals"]], sort_keys=True).encode()
        self._rng = np.random.default_rng([self.seed, zlib.crc32(episode)])

    def act(self, observation, info) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, spec.ACTION_DIM).astype(np.float32)


def _segment_distance(point, a, b) -> float:
    ab = b - a
    t = 0.0 if np.dot(ab, ab) < 1e-12 else float(np.clip(np.dot(point - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(point - (a + t * ab)))


def _unit(v) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.zeros_like(v)


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def navigate(hand, target, obstacles) -> np.ndarray:
    """Next waypoint from ``hand`` toward ``target`` that keeps clear of the obstacle discs.

    Straight when the segment is clear; otherwise the hand orbits the nearest blocking
    obstacle toward the target's side, the short way round (sliding along the workspace edge
    where the orbit leaves it) unless some point of that arc would touch the puck (a puck at
    the workspace edge), then the long way. A target
    inside an obstacle's disc (an approach point clipped at the workspace edge) shrinks that
    disc to the target's distance.
    """

    def clearance(o) -> float:
        return min(AVOID_RADIUS, float(np.linalg.norm(target - o)) - 0.002)

    blocking = [o for o in obstacles if _segment_distance(o, hand, target) < clearance(o)]
    if not blocking:
        return target
    obstacle = min(blocking, key=lambda o: np.linalg.norm(o - hand))
    radius = AVOID_RADIUS + ORBIT_MARGIN
    hand_angle = float(np.arctan2(*(hand - obstacle)[::-1]))
    target_angle = float(np.arctan2(*(target - obstacle)[::-1]))
    turn = _wrap(target_angle - hand_angle)

    def orbit_point(angle: float) -> np.ndarray:
        return spec.HAND_WORKSPACE.clip(obstacle + radius * np.array([np.cos(angle), np.sin(angle)]))

    def arc_clear(sweep: float) -> bool:  # the whole way round stays off the puck
        return all(
            np.linalg.norm(orbit_point(hand_angle + f * sweep) - obstacle) >= CONTACT + 0.002
            for f in np.linspace(0.0, 1.0, 13)[1:]
        )

    long_turn = turn - np.sign(turn) * 2 * np.pi
    sweep = turn if arc_clear(turn) or not arc_clear(long_turn) else long_turn
    return orbit_point(hand_angle + float(np.clip(sweep, -ORBIT_STEP, ORBIT_STEP)))


class OraclePolicy:
    """Scripted pusher on ground truth.

    For the instructed entity first, then any other puck that was knocked off its start:
    go behind the puck with respect to its goal (walking around pucks in the way), push along
    the line through the puck and its goal, re-approach if the puck slips sideways. Arm
    instructions drive the hand to its goal around the pucks.
    """

    name = "oracle"

    def __init__(self, task: str):
        self.definition = spec.get_task(task)

    def reset(self, observation, info) -> None:
        self._moved = self._moved_object(info)

    @staticmethod
    def _moved_object(info) -> str:
        return ENTITY_OBJECT[info["instruction"].split()[0]]

    def _positions(self, observation) -> dict[str, np.ndarray]:
        state = np.asarray(observation["state"], dtype=np.float64)
        return {name: state[2 * k : 2 * k + 2] for k, name in enumerate(self.definition.state_names)}

    def act(self, observation, info) -> np.ndarray:
        positions = self._positions(observation)
        goals = {o: np.asarray(g, dtype=np.float64) for o, g in info["goals"].items()}
        hand = positions["hand"]
        order = [self._moved] + [o for o in goals if o != self._moved]
        for obj in order:
            if obj == "hand":
                target = self._reach(hand, goals["hand"], positions)
                if target is not None:
                    return self._action_toward(hand, target)
                continue
            target = self._push(hand, obj, goals[obj], positions)
            if target is not None:
                return self._action_toward(hand, target)
        return np.zeros(spec.ACTION_DIM, dtype=np.float32)

    def _reach(self, hand, goal, positions):
        if np.linalg.norm(goal - hand) < HAND_DONE:
            return None
        pucks = [positions[p] for p in self.definition.pucks]
        return navigate(hand, goal, pucks)

    def _push(self, hand, puck, goal, positions):
        p = positions[puck]
        offset = goal - p
        if np.linalg.norm(offset) < PUCK_DONE:
            return None
        u = _unit(offset)
        rel = hand - p
        behind = -float(np.dot(rel, u))  # how far behind the puck the hand is, along the push line
        lateral = float(np.linalg.norm(rel + behind * u))
        # Near the workspace edge the approach point behind the puck is clipped into the
        # workspace, off the push line: widen the push window by as much, or the hand would
        # stand at the clipped point forever.
        ideal = p - (CONTACT + APPROACH_GAP) * u
        approach = spec.HAND_WORKSPACE.clip(ideal)
        tolerance = PUSH_LATERAL_TOLERANCE + float(np.linalg.norm(approach - ideal))
        if lateral < tolerance and PUSH_MIN_BEHIND < behind < CONTACT + PUSH_DEPTH_TOLERANCE:
            advance = min(spec.ACTION_SCALE, float(np.linalg.norm(offset)))
            return p + (advance - CONTACT) * u  # hand target that pushes the puck by `advance`
        others = [positions[o] for o in self.definition.pucks]
        return navigate(hand, approach, others)

    @staticmethod
    def _action_toward(hand, target) -> np.ndarray:
        return np.clip((target - hand) / spec.ACTION_SCALE, -1.0, 1.0).astype(np.float32)
