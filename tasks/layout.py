"""Layouts: where the hand and the task's objects start. Plain data, independent of any engine.

A layout is a mapping from object name to xy: ``hand``, ``blue`` and ``landmark`` (single task)
or ``green`` (multi task). The same seed gives the same layout whatever backend later
realises it, and any backend can be set to any valid layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from tasks import spec

#: Reset gives up (and says so) after this many rejected draws; a valid layout takes a few.
MAX_SAMPLING_ATTEMPTS = 10_000


@dataclass(frozen=True)
class Layout:
    """Start positions (xy, metres) of the hand and of the task's two objects."""

    task: str
    hand: tuple[float, float]
    objects: tuple[tuple[str, tuple[float, float]], ...]

    @classmethod
    def from_positions(cls, task: str, positions: Mapping[str, object]) -> "Layout":
        """Build and validate a layout from ``{"hand": [x, y], "blue": [x, y], ...}``."""
        definition = spec.get_task(task)
        expected = set(definition.state_names)
        if not isinstance(positions, Mapping):  # a string would otherwise be read as its characters
            raise ValueError(f"layout {positions!r} is a {type(positions).__name__}; expected a dict of xy pairs "
                             f"keyed exactly {sorted(expected)} (or a Layout)")
        given = set(positions)
        if given != expected:
            raise ValueError(
                f"layout keys {sorted(given, key=repr)} do not match task {task!r}; expected exactly {sorted(expected)}"
            )
        parsed = {}
        for name in definition.state_names:
            try:
                xy = np.asarray(positions[name], dtype=np.float64)
            except (TypeError, ValueError):  # not numbers at all ("ab", a dict, None)
                xy = np.full(0, np.nan)
            if xy.shape != (2,) or not np.all(np.isfinite(xy)):
                raise ValueError(f"layout[{name!r}] = {positions[name]!r}: expected two finite numbers (x, y)")
            parsed[name] = (float(xy[0]), float(xy[1]))
        layout = cls(task, parsed["hand"], tuple((o, parsed[o]) for o in definition.objects))
        problem = layout_problem(layout)
        if problem:
            raise ValueError(f"invalid layout for task {task!r}: {problem}")
        return layout

    def position(self, name: str) -> np.ndarray:
        if name == "hand":
            return np.array(self.hand)
        for obj, xy in self.objects:
            if obj == name:
                return np.array(xy)
        objects = ", ".join(o for o, _ in self.objects)
        raise KeyError(f"{name!r} is not in this {self.task!r} layout; it has hand, {objects}")

    @property
    def positions(self) -> dict[str, np.ndarray]:
        return {"hand": np.array(self.hand), **{o: np.array(xy) for o, xy in self.objects}}

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-ready form accepted by :meth:`from_positions` and ``env.reset(options={"layout": ...})``."""
        return {name: [float(v) for v in xy] for name, xy in self.positions.items()}

    def state_vector(self) -> np.ndarray:
        """The 6-d state (hand, A, B) this layout starts in."""
        definition = spec.get_task(self.task)
        return np.concatenate([self.position(n) for n in definition.state_names])


def layout_problem(layout: Layout) -> str | None:
    """Why ``layout`` breaks the sampling rules of its task, or None if it is valid.

    Explicit layouts obey the same rules as sampled ones: the hand in the hand workspace,
    each object in its sampling region, objects at least MIN_OBJECT_SEPARATION apart and the
    hand at least HAND_PUCK_CLEARANCE from every puck.
    """
    definition = spec.get_task(layout.task)
    if not spec.HAND_WORKSPACE.contains(layout.hand):
        return f"hand {list(layout.hand)} is outside the hand workspace ({spec.HAND_WORKSPACE})"
    positions = layout.positions
    for obj in definition.objects:
        region = definition.sampling_regions[obj]
        if not region.contains(positions[obj]):
            return f"{obj} {positions[obj].tolist()} is outside its region ({region})"
    a, b = definition.objects
    separation = float(np.linalg.norm(positions[a] - positions[b]))
    if separation < spec.MIN_OBJECT_SEPARATION - 1e-9:
        return (
            f"{a} and {b} are {separation:.3f} m apart; they must be at least "
            f"{spec.MIN_OBJECT_SEPARATION} m apart (pucks overlap or crowd)"
        )
    for puck in definition.pucks:
        gap = float(np.linalg.norm(positions["hand"] - positions[puck]))
        if gap < spec.HAND_PUCK_CLEARANCE - 1e-9:
            return f"hand is {gap:.3f} m from the {puck} puck; it must start at least {spec.HAND_PUCK_CLEARANCE} m away"
    return None


def sample_layout(task: str, rng: np.random.Generator) -> Layout:
    """Draw a layout by rejection: objects uniform in their regions, then the hand."""
    definition = spec.get_task(task)
    for _ in range(MAX_SAMPLING_ATTEMPTS):
        objects = {o: definition.sampling_regions[o].sample(rng) for o in definition.objects}
        a, b = definition.objects
        if np.linalg.norm(objects[a] - objects[b]) < spec.MIN_OBJECT_SEPARATION:
            continue
        for _ in range(MAX_SAMPLING_ATTEMPTS):
            hand = spec.HAND_WORKSPACE.sample(rng)
            if all(np.linalg.norm(hand - objects[p]) >= spec.HAND_PUCK_CLEARANCE for p in definition.pucks):
                break
        else:  # pragma: no cover - the workspace is far larger than the excluded discs
            continue
        return Layout(
            task,
            (float(hand[0]), float(hand[1])),
            tuple((o, (float(objects[o][0]), float(objects[o][1]))) for o in definition.objects),
        )
    raise RuntimeError(f"no valid {task!r} layout in {MAX_SAMPLING_ATTEMPTS} draws; check the spec's regions")
