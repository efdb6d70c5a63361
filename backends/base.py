"""The small protocol every physics backend realises, and the state it reports.

A backend simulates one task's scene (the Sawyer hand, the task's two objects, the table) as
TASK_SPEC defines it. It knows nothing about instructions, goals or rewards: the env combines
a backend with the task (tasks/) to make the MDP.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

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
                                + [np.fromiter(self.puck_heights.values(), float), np.fromiter(self.puck_tilts.values(), float)])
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


def require_render_size(width: int | None, height: int | None) -> tuple[int, int]:
    width = spec.CAMERA.width if width is None else int(width)
    height = spec.CAMERA.height if height is None else int(height)
    if width <= 0 or height <= 0:
        raise ValueError(f"render size must be positive, got {width}x{height}")
    return width, height
