"""Ground-truth positions as the ground-truth agents' networks see them.

Raw positions are metres near (0, 0.6): centimetre-level differences on values near 0.6, a weak
input for an MLP (docs/methods.md). Every ground-truth agent (GT Flat, GT Hier) feeds its networks
``normalise(xy) = (xy - CENTRE) / SCALE`` instead: the hand workspace's centre at 0, one unit =
``SCALE`` metres in both axes (one number, so distances stay Euclidean: a distance in these
units is metres / SCALE). Both numbers come from the spec's hand workspace.

Objects that can move (the hand and the pucks; not the landmark) are what the goal-reaching
agents' goals name: :func:`movable_indices`.
"""

from __future__ import annotations

import numpy as np

from tasks import spec

_W = spec.HAND_WORKSPACE
#: The hand workspace's centre (m).
CENTRE = np.array([(_W.x_min + _W.x_max) / 2, (_W.y_min + _W.y_max) / 2], np.float64)
#: One normalised unit in metres: the workspace's half-extent, rounded (0.24 m in x, 0.19 m in y).
SCALE = 0.2
#: Entries of the task state (hand, A, B; x and y each), the same on both tasks.
STATE_DIM = 2 * (1 + len(spec.get_task("single").objects))


def normalise(xy) -> np.ndarray:
    """Positions (..., 2k) in metres -> normalised units, float32."""
    xy = np.asarray(xy, np.float64)
    return ((xy.reshape(-1, 2) - CENTRE) / SCALE).reshape(xy.shape).astype(np.float32)


def denormalise(code) -> np.ndarray:
    """Normalised units (..., 2k) -> metres."""
    code = np.asarray(code, np.float64)
    return (code.reshape(-1, 2) * SCALE + CENTRE).reshape(code.shape)


def scene_objects(task: str) -> tuple[str, ...]:
    """The state's objects in order: hand, A, B."""
    return ("hand",) + spec.get_task(task).objects


def movable_objects(task: str) -> tuple[str, ...]:
    """The objects an agent can move: the hand and the pucks (the landmark is fixed)."""
    return tuple(o for o in scene_objects(task) if o == "hand" or o in spec.PUCKS)


def movable_indices(task: str) -> np.ndarray:
    """Indices into the 6-d state of the movable objects' coordinates (x, y each)."""
    objects = scene_objects(task)
    return np.array([2 * objects.index(o) + k for o in movable_objects(task) for k in (0, 1)], int)


def movable_box(task: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) in metres where goals for the movable objects may lie: the hand workspace, and
    for a puck the puck region (where the task's feasible puck goals lie, tasks.goals), flattened
    like :func:`movable_indices`."""
    boxes = [spec.HAND_WORKSPACE if o == "hand" else spec.PUCK_REGION for o in movable_objects(task)]
    low = np.array([[b.x_min, b.y_min] for b in boxes], np.float64).reshape(-1)
    high = np.array([[b.x_max, b.y_max] for b in boxes], np.float64).reshape(-1)
    return low, high


#: The objects whose goal offsets :func:`goal_offsets` gives, in the state's order. The third slot
#: is the green puck in the multi task; in the single task it is the landmark, never scored, so zero.
GOAL_OBJECTS = ("hand", "blue", "green")


def goal_offsets(state, goals: dict) -> np.ndarray:
    """goal - position of hand, A, B (6, normalised units, float32; zero for an object that is not
    scored: the hand under a puck instruction, the landmark). ``state`` is the 6-d state in metres,
    ``goals`` the task's goals (the step info's ``"goals"``, tasks.goals): an instruction's meaning,
    which the paper's agents must infer and the "+ goal" variants are given."""
    state = np.asarray(state, np.float64).reshape(3, 2)
    offsets = np.zeros((3, 2))
    for k, name in enumerate(GOAL_OBJECTS):
        if name in goals:
            offsets[k] = (np.asarray(goals[name], np.float64) - state[k]) / SCALE
    return offsets.reshape(-1).astype(np.float32)
