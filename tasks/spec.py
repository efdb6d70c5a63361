"""The puck-arrangement task contract (TASK_SPEC) as data: every number that defines the task.

Backends and agents read these values; none of them repeats a number from here. A value
marked *tunable* in TASK_SPEC may be changed when a backend cannot realise it: change it
here, once, for every backend, and add a line to ``VERSION_HISTORY``.

Frame (as in Meta-World's Sawyer scenes): metres, table top at z = 0, +y points away from
the robot base ("North"), +x to the robot's right ("East").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SPEC_VERSION = "1.1"

VERSION_HISTORY: tuple[tuple[str, str], ...] = (
    ("1.0", "TASK_SPEC v1 as written in shared/TASK_SPEC.md."),
    (
        "1.1",
        "Multi-task feasibility: a puck goal must lie in the puck region, not in the puck's "
        "own half. With g = x_R + D * dir, 'BLUE NORTH GREEN' puts blue's goal at green's x, "
        "always in the East half, so under v1.0 four of the 22 multi-task instructions were "
        "never feasible and the evaluation set could not be balanced over them. The instruction "
        "set itself still never sends a puck across the other (no BLUE EAST GREEN, no GREEN WEST "
        "BLUE). Added two physical feasibility rules every task needs: puck goals at least "
        "MIN_OBJECT_SEPARATION apart (two pucks cannot share a place) and an arm goal at least "
        "HAND_PUCK_CLEARANCE from every puck (the hand cannot stand inside a puck), and the "
        "instructed entity's goal more than MIN_GOAL_TRAVEL (= NEAR_MARGIN, the spec's own NEAR rule "
        "generalised) from its start (v1.0 offered e.g. BLUE WEST LANDMARK with the puck 1.4 mm from "
        "its goal: Still scored a success). Hand workspace "
        "y_max 0.80 -> 0.78: at (+-0.24, 0.80) and the spec's hand height metaworld's Sawyer stops "
        "2.7 mm short of its command and rises 1.6 mm (the arm is at full reach); at 0.78 it tracks.",
    ),
)


@dataclass(frozen=True)
class Box2D:
    """An axis-aligned rectangle in the table plane: x in [x_min, x_max], y in [y_min, y_max]."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def contains(self, xy, tol: float = 1e-9) -> bool:
        x, y = float(xy[0]), float(xy[1])
        return (self.x_min - tol <= x <= self.x_max + tol) and (self.y_min - tol <= y <= self.y_max + tol)

    def clip(self, xy) -> np.ndarray:
        return np.array(
            [np.clip(xy[0], self.x_min, self.x_max), np.clip(xy[1], self.y_min, self.y_max)],
            dtype=np.float64,
        )

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return np.array(
            [rng.uniform(self.x_min, self.x_max), rng.uniform(self.y_min, self.y_max)],
            dtype=np.float64,
        )

    def __str__(self) -> str:
        return f"x in [{self.x_min}, {self.x_max}], y in [{self.y_min}, {self.y_max}]"


# --- World ---------------------------------------------------------------------------------
TABLE_TOP_Z = 0.0
#: Table top extent (centre and half sizes), generously larger than the hand workspace.
TABLE_CENTER_XY = (0.0, 0.6)
TABLE_HALF_SIZE_XY = (0.5, 0.35)
TABLE_RGB = (0.85, 0.85, 0.80)

#: Hand workspace (tunable): the commanded hand position is clipped to it.
HAND_WORKSPACE = Box2D(-0.24, 0.24, 0.40, 0.78)
#: Lowest point of the closed gripper above the table: the spec asks 5-10 mm; we aim mid-range.
HAND_CLEARANCE_RANGE = (0.005, 0.010)
HAND_CLEARANCE = 0.0075

PUCK_RADIUS = 0.04
PUCK_HEIGHT = 0.02
PUCK_MASS = 0.1
#: Effective sliding friction coefficients (tunable). Each backend converts these to its
#: engine's combination rule (MuJoCo: max of the pair; Bullet: product of the pair).
PUCK_TABLE_FRICTION = 0.3
HAND_PUCK_FRICTION = 0.3

LANDMARK_HALF_SIZE = 0.04
#: The landmark is drawn this far above the table so that no renderer z-fights it away.
LANDMARK_THICKNESS = 0.002

COLORS: dict[str, tuple[float, float, float]] = {
    "blue": (0.0, 0.0, 1.0),
    "green": (0.0, 1.0, 0.0),
    "landmark": (0.0, 0.0, 0.0),
}
PUCKS = ("blue", "green")

# --- Timing and control --------------------------------------------------------------------
STEP_SECONDS = 0.1
ACTION_DIM = 2
#: Metres the commanded hand position moves per step at |a| = 1.
ACTION_SCALE = 0.02
MAX_EPISODE_STEPS = 250
#: A backend must bring the hand to within this of its command, in free space, by the end of a step.
HAND_TRACKING_TOLERANCE = 0.005

# --- Layout sampling -----------------------------------------------------------------------
PUCK_REGION = Box2D(-0.18, 0.18, 0.48, 0.72)
WEST_HALF = Box2D(-0.18, -0.04, 0.48, 0.72)
EAST_HALF = Box2D(0.04, 0.18, 0.48, 0.72)
MIN_OBJECT_SEPARATION = 0.10
HAND_PUCK_CLEARANCE = 0.08

# --- Goals ---------------------------------------------------------------------------------
#: D in TASK_SPEC (tunable): how far "NORTH of", "NEAR", "AWAY" and self-moves reach.
GOAL_DISTANCE = 0.10
#: NEAR is offered only when the puck starts farther than GOAL_DISTANCE + this from R.
NEAR_MARGIN = 0.03
#: Spec 1.1 generalises the NEAR rule: every instruction must move its entity more than this.
#: Above SUCCESS_THRESHOLD, so "do nothing" never starts as a success.
MIN_GOAL_TRAVEL = NEAR_MARGIN

# --- Success -------------------------------------------------------------------------------
SUCCESS_THRESHOLD = 0.025

# --- Physics faults ------------------------------------------------------------------------
#: A puck whose centre is this far below its resting height has left the table.
FAULT_DROP = 0.03
#: A puck whose axis is tilted more than this (radians) from vertical has tipped over.
FAULT_TILT = 0.5

# --- Evaluation ----------------------------------------------------------------------------
EVAL_SET_SIZE = 100
EVAL_SET_SEED = 20200711  # IJCAI 2020; fixed forever for spec 1.x evaluation sets.


@dataclass(frozen=True)
class CameraSpec:
    """The one camera every backend renders through (OpenGL look-at convention).

    Looking straight down at the middle of the puck region with +y (North) at the top of the
    image and +x (East) to the right. At 0.62 m the 45-degree view spans about 0.51 m of
    table, so the puck region plus a puck radius (0.44 m x 0.32 m) is in view with margin.
    """

    eye: tuple[float, float, float] = (0.0, 0.6, 0.62)
    target: tuple[float, float, float] = (0.0, 0.6, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fovy_degrees: float = 45.0
    width: int = 48
    height: int = 48
    near: float = 0.01
    far: float = 3.0


CAMERA = CameraSpec()


def camera_axes(camera: CameraSpec = CAMERA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right, up and forward unit vectors of the camera (forward points from eye to target)."""
    eye = np.asarray(camera.eye, dtype=np.float64)
    forward = np.asarray(camera.target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return right, up, forward


def project_to_pixels(points_xyz, camera: CameraSpec = CAMERA) -> np.ndarray:
    """Pinhole projection of world points to (column, row) pixel coordinates, row 0 at the top.

    The reference every backend's picture is compared with: pixel centres at integer + 0.5.
    """
    points = np.atleast_2d(np.asarray(points_xyz, dtype=np.float64))
    right, up, forward = camera_axes(camera)
    rel = points - np.asarray(camera.eye, dtype=np.float64)
    depth = rel @ forward
    focal = (camera.height / 2.0) / np.tan(np.radians(camera.fovy_degrees) / 2.0)
    col = camera.width / 2.0 + focal * (rel @ right) / depth
    row = camera.height / 2.0 - focal * (rel @ up) / depth
    return np.stack([col, row], axis=1)


@dataclass(frozen=True)
class TaskDefinition:
    """One of the two tasks: which objects the scene holds and how its layouts are drawn."""

    name: str
    #: Objects in the scene besides the hand, in state order (A, B).
    objects: tuple[str, str]
    #: Where each object's centre is sampled at reset.
    sampling_regions: dict[str, Box2D] = field(default_factory=dict)

    @property
    def pucks(self) -> tuple[str, ...]:
        return tuple(o for o in self.objects if o in PUCKS)

    @property
    def state_names(self) -> tuple[str, str, str]:
        return ("hand",) + self.objects


TASKS: dict[str, TaskDefinition] = {
    "single": TaskDefinition("single", ("blue", "landmark"), {"blue": PUCK_REGION, "landmark": PUCK_REGION}),
    "multi": TaskDefinition("multi", ("blue", "green"), {"blue": WEST_HALF, "green": EAST_HALF}),
}


def get_task(name: str) -> TaskDefinition:
    """The task called ``name``; a clear error naming the allowed ones otherwise."""
    try:
        return TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown task {name!r}; allowed: {', '.join(sorted(TASKS))}") from None


def puck_rest_height() -> float:
    """z of a resting puck's centre."""
    return TABLE_TOP_Z + PUCK_HEIGHT / 2.0
