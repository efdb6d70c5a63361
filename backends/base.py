"""The small protocol every physics backend realises, the base class that owns its shared
mechanics, and the state it reports.

A backend simulates one task's scene (the Sawyer hand, the task's two objects, the table) as
TASK_SPEC defines it. It knows nothing about instructions, goals or rewards: the env combines
a backend with the task (tasks/) to make the MDP.

:class:`Backend` is the protocol the env relies on. :class:`BackendBase` realises it as
template methods (dm_control's ``Task`` style): the public calls check their input and the
backend's state, then call one engine hook each, so an engine writes no guard of its own.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from tasks import spec
from tasks.layout import Layout


class BackendUnavailable(RuntimeError):
    """The engine's package is not installed, or it cannot render here (no GL)."""


@dataclass
class PhysicalState:
    """Ground truth read from the engine after a step or a reset."""

    #: xy of "hand" and of each of the task's objects.
    positions: dict[str, np.ndarray]
    #: z of each puck's centre (rest height is spec.puck_rest_height()).
    puck_heights: dict[str, float] = field(default_factory=dict)
    #: Angle (rad) between each puck's axis and the vertical.
    puck_tilts: dict[str, float] = field(default_factory=dict)
    #: z of the hand body (the point whose xy is positions["hand"]).
    hand_height: float = float("nan")

    def vector(self, task: str) -> np.ndarray:
        """The spec's 6-d state: xy of (hand, A, B)."""
        return np.concatenate([self.positions[n] for n in spec.get_task(task).state_names]).astype(np.float64)

    def fault(self) -> str | None:
        """A physics fault (TASK_SPEC): a non-finite state, a puck off the table or tipped over."""
        values = np.concatenate([np.ravel(v) for v in self.positions.values()]
                                + [np.fromiter(self.puck_heights.values(), float),
                                   np.fromiter(self.puck_tilts.values(), float)])
        if not np.isfinite(values).all():
            return "non-finite state"
        rest = spec.puck_rest_height()
        for puck, z in self.puck_heights.items():
            if z < rest - spec.FAULT_DROP:
                return f"{puck} puck left the table (z = {z:.3f} m)"
            xy = self.positions[puck]
            cx, cy = spec.TABLE_CENTER_XY
            hx, hy = spec.TABLE_HALF_SIZE_XY
            if abs(xy[0] - cx) > hx or abs(xy[1] - cy) > hy:
                return f"{puck} puck is off the table at {np.round(xy, 3).tolist()}"
        for puck, tilt in self.puck_tilts.items():
            if tilt > spec.FAULT_TILT:
                return f"{puck} puck tipped over (tilt {tilt:.2f} rad)"
        return None


@runtime_checkable
class Backend(Protocol):
    """One engine realising one task's scene.

    Constructed as ``Backend(task: str, render: bool)``; with ``render=False`` no renderer or
    GL context is created and :meth:`render` raises.
    """

    #: Registry name, e.g. "mujoco".
    name: str
    task: str

    def set_layout(self, layout: Layout) -> None:
        """Place the hand and objects exactly at ``layout`` and at rest. Independent of history."""

    def step(self, hand_target_xy: np.ndarray) -> None:
        """Advance spec.STEP_SECONDS of simulated time with the hand commanded to ``hand_target_xy``
        (already clipped to the workspace) at the spec's hand height and orientation."""

    def state(self) -> PhysicalState:
        """Ground truth now."""

    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """RGB uint8 image (height, width, 3) from the spec's camera; default size is the spec's."""

    def describe(self) -> dict:
        """Engine name and version and the physics settings used (dt, substeps, solver, friction)."""

    def close(self) -> None:
        """Free the engine's resources; idempotent."""

    # Optional, for the speed suite (benchmarks/): ``anchors()`` returns callables that do the
    # same work with the engine's own calls and nothing of ours:
    # {"raw_step": f(hand_target_xy): write the hand command with the engine's own API and
    #              advance STEP_SECONDS with its stepping call (no state read, no checks),
    #  "raw_render": f(): one spec-camera frame with the engine's render call}.


class BackendBase(abc.ABC):
    """The shared mechanics of every backend; a backend subclasses it and writes only the hooks.

    ==========================  ====================================================================
    public call (template)      what it does before the hook
    ==========================  ====================================================================
    ``set_layout(layout)``      refuses a closed backend and a layout of another task; ``_place``
    ``step(hand_target_xy)``    refuses a closed backend; ``_step``
    ``state()``                 refuses a closed backend; assembles :class:`PhysicalState` from
                                ``_hand_point``, ``_puck_pose`` and ``_landmark_xy``
    ``render(width, height)``   refuses a closed backend and one built with ``render=False``,
                                checks the size (default: the spec camera's); ``_draw``
    ``close()`` / ``__del__``   idempotent, also on a half-built backend; ``_release`` once
    ==========================  ====================================================================

    A subclass sets ``name`` and implements every hook below plus ``describe``; one that misses
    any cannot be constructed (TypeError naming the missing hooks). Its ``__init__`` calls
    ``super().__init__(task, render)`` first, which sets ``task``, ``definition`` (the task's
    spec.TaskDefinition) and ``render_enabled``, then builds the engine's scene.
    """

    #: Registry name, e.g. "mujoco".
    name: ClassVar[str]

    def __new__(cls, *args, **kwargs):
        missing = sorted(getattr(cls, "__abstractmethods__", ()))
        if not isinstance(getattr(cls, "name", None), str):
            missing.append("name (class attribute)")
        if missing:
            raise TypeError(
                f"backend class {cls.__name__} does not implement {', '.join(missing)}: a BackendBase subclass "
                "defines every hook (see backends/base.py, BackendBase)"
            )
        return super().__new__(cls)

    def __init__(self, task: str, render: bool = True):
        self.task = task
        self.definition = spec.get_task(task)
        self.render_enabled = bool(render)
        #: The task's objects that are not pucks (the single task's landmark), in spec order.
        self.landmark_names = tuple(o for o in self.definition.objects if o not in spec.PUCKS)
        #: False from here on: a build that fails half-way is still released by close()/__del__.
        self._closed = False

    # -- hooks: what each engine writes -------------------------------------------------------
    @abc.abstractmethod
    def _place(self, layout: Layout) -> None:
        """Put the hand and objects at ``layout`` (already checked to be this task's), at rest."""

    @abc.abstractmethod
    def _step(self, hand_target_xy: np.ndarray) -> None:
        """Advance spec.STEP_SECONDS with the hand commanded to ``hand_target_xy``."""

    @abc.abstractmethod
    def _hand_point(self) -> np.ndarray:
        """World xyz of the point reported as "hand"."""

    @abc.abstractmethod
    def _puck_pose(self, puck: str) -> tuple[np.ndarray, float]:
        """World xyz of ``puck``'s centre and the zz entry of its rotation matrix (cos of its tilt)."""

    @abc.abstractmethod
    def _landmark_xy(self, landmark: str) -> np.ndarray:
        """xy of a landmark (a non-puck object)."""

    @abc.abstractmethod
    def _draw(self, width: int, height: int) -> np.ndarray:
        """RGB uint8 image (height, width, 3) from the spec camera; the size is already checked."""

    @abc.abstractmethod
    def _release(self) -> None:
        """Free the engine's resources. Called once; may meet a half-built backend."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """Engine name and version and the physics settings used (dt, substeps, solver, friction)."""

    # -- the protocol, as template methods ----------------------------------------------------
    def set_layout(self, layout: Layout) -> None:
        """Place the hand and objects exactly at ``layout`` and at rest. Independent of history."""
        self._require_open("set_layout")
        if layout.task != self.task:
            raise ValueError(f"a {layout.task!r} layout cannot be set on a {self.task!r} backend")
        self._place(layout)

    def step(self, hand_target_xy: np.ndarray) -> None:
        """Advance spec.STEP_SECONDS of simulated time with the hand commanded to ``hand_target_xy``."""
        self._require_open("step")
        self._step(hand_target_xy)

    def state(self) -> PhysicalState:
        """Ground truth now."""
        self._require_open("state")
        hand = self._hand_point()
        positions = {"hand": np.array(hand[:2], dtype=np.float64)}
        heights, tilts = {}, {}
        for puck in self.definition.pucks:
            centre, axis_z = self._puck_pose(puck)
            positions[puck] = np.array(centre[:2], dtype=np.float64)
            heights[puck] = float(centre[2])
            tilts[puck] = float(np.arccos(np.clip(axis_z, -1.0, 1.0)))
        for landmark in self.landmark_names:
            positions[landmark] = np.array(self._landmark_xy(landmark), dtype=np.float64)
        return PhysicalState(positions, heights, tilts, float(hand[2]))

    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """RGB uint8 image (height, width, 3) from the spec's camera; default size is the spec's."""
        self._require_open("render")
        if not self.render_enabled:
            raise RuntimeError(f"this {self.name} backend was built with render=False")
        return self._draw(*require_render_size(width, height))

    def close(self) -> None:
        """Free the engine's resources; idempotent."""
        if getattr(self, "_closed", True):  # closed already, or construction failed before __init__ ran
            return
        self._closed = True
        self._release()

    def __del__(self):  # pragma: no cover - best effort at garbage collection
        try:
            self.close()
        except Exception:
            pass

    def _require_open(self, call: str) -> None:
        if self._closed:
            raise RuntimeError(
                f"the {self.name} backend is closed: {call}() after close(); make a new backend (or env)"
            )


def require_render_size(width: int | None, height: int | None) -> tuple[int, int]:
    width = spec.CAMERA.width if width is None else int(width)
    height = spec.CAMERA.height if height is None else int(height)
    if width <= 0 or height <= 0:
        raise ValueError(f"render size must be positive, got {width}x{height}")
    return width, height
