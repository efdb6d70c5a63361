"""How much of each object the arm hides in the 48x48 picture, engine by engine (issue 13).

The camera looks down on the table from above the robot, so the red arm covers part of the
scene, and at some starts a whole puck. The camera is part of the task contract (TASK_SPEC
"Observation"), so this is not fixed: it is measured, because an agent that learns from
pixels cannot reach for a puck it does not see, and each engine draws the arm with its own
meshes.

For each layout (by default the task's fixed evaluation set, the starts every method is scored
on), the picture is rendered twice per object: as the layout is, and with the hand parked at
the candidate spot farthest from that object (:data:`PARK_SPOTS`; the layout must stay valid).
The object's pixels in the clear picture (its colour, the connected region nearest its
projection: tasks.colours, ifig_bench/experiment/image_agreement.py) are its unoccluded
footprint; its *visible fraction* is the share of them that still show its colour in the real
picture. The arm's share of the picture is the share of arm-coloured pixels.

The landmark is as black as the arm's darkest shading, so an arm over it can count as visible
landmark: its visible fraction is an upper bound.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
import pandas as pd

from ifig_bench.experiment.image_agreement import object_region
from tasks import spec
from tasks.colours import colour_masks
from tasks.evaluation_set import evaluation_set
from tasks.layout import Layout

#: Where the hand is parked to picture an object unoccluded (x, y in metres, inside
#: spec.HAND_WORKSPACE): the workspace's corners and edge midpoints.
PARK_SPOTS = tuple((x, y) for x in (spec.HAND_WORKSPACE.x_min + 0.02, 0.0, spec.HAND_WORKSPACE.x_max - 0.02)
                   for y in (spec.HAND_WORKSPACE.y_min + 0.02, spec.HAND_WORKSPACE.y_max - 0.02))
#: Below this visible fraction an object counts as hidden.
HIDDEN_BELOW = 0.05
#: Below this, as mostly hidden.
MOSTLY_HIDDEN_BELOW = 0.5


def parked_layout(layout: Layout, name: str) -> Layout | None:
    """``layout`` with the hand at the park spot farthest from object ``name`` that keeps the layout
    valid (clear of every puck); None if no spot does."""
    target = layout.position(name)
    positions = {k: list(v) for k, v in layout.to_dict().items()}
    for spot in sorted(PARK_SPOTS, key=lambda s: -float(np.linalg.norm(np.asarray(s) - target))):
        try:
            return Layout.from_positions(layout.task, {**positions, "hand": list(spot)})
        except ValueError:
            continue
    return None


@dataclass(frozen=True)
class LayoutOcclusion:
    """One picture: the arm's share of its pixels, and each object's visible fraction (NaN where
    no clear picture of it could be made)."""

    arm_share: float
    visible: dict


def measure_picture(image: np.ndarray, clear_images: dict[str, np.ndarray], layout: Layout) -> LayoutOcclusion:
    """Occlusion of one picture, given each object's clear picture (pure: module docstring)."""
    masks = colour_masks(image)
    visible = {}
    for name in spec.get_task(layout.task).objects:
        clear = clear_images.get(name)
        footprint = None if clear is None else object_region(colour_masks(clear), name, layout)
        if footprint is None or not footprint.any():
            visible[name] = float("nan")
            continue
        visible[name] = float((footprint & masks[name]).sum() / footprint.sum())
    return LayoutOcclusion(float(masks["arm"].mean()), visible)


def measure_engine(backend_name: str, task: str, layouts: Iterable[Layout]) -> list[LayoutOcclusion]:
    """Render each layout, and each object's clear picture, on one engine (one backend, reused)."""
    from backends.registry import make_backend

    backend = make_backend(backend_name, task, render=True)
    try:
        out = []
        for layout in layouts:
            backend.set_layout(layout)
            image = backend.render()
            clear = {}
            for name in spec.get_task(task).objects:
                parked = parked_layout(layout, name)
                if parked is not None:
                    backend.set_layout(parked)
                    clear[name] = backend.render()
            out.append(measure_picture(image, clear, layout))
        return out
    finally:
        backend.close()


#: Columns of :func:`occlusion_table`.
COLUMNS = ["engine", "task", "layouts", "arm share % (mean)", "arm share % (max)", "object", "hidden %",
           "under half visible %", "visible % (mean)", "unmeasured"]


def summarise(engine: str, task: str, pictures: list[LayoutOcclusion]) -> list[dict]:
    """One row per object of the task: how often it is hidden, over the pictures."""
    arm = np.array([p.arm_share for p in pictures])
    rows = []
    for name in spec.get_task(task).objects:
        visible = np.array([p.visible[name] for p in pictures])
        measured = visible[np.isfinite(visible)]
        rows.append({"engine": engine, "task": task, "layouts": len(pictures),
                     "arm share % (mean)": 100 * arm.mean(), "arm share % (max)": 100 * arm.max(),
                     "object": name, "hidden %": 100 * np.mean(measured < HIDDEN_BELOW),
                     "under half visible %": 100 * np.mean(measured < MOSTLY_HIDDEN_BELOW),
                     "visible % (mean)": 100 * measured.mean(), "unmeasured": int((~np.isfinite(visible)).sum())})
    return rows


def occlusion_table(backends: Iterable[str], tasks: Iterable[str], layouts: int | None = None,
                    progress=None) -> pd.DataFrame:
    """:data:`COLUMNS` for every engine and task, on the first ``layouts`` of the task's evaluation
    set (all of them by default). ``progress(engine, task)`` is called before each."""
    rows = []
    for task in tasks:
        chosen = [episode.layout for episode in evaluation_set(task)][:layouts]
        for engine in backends:
            if progress is not None:
                progress(engine, task)
            rows += summarise(engine, task, measure_engine(engine, task, chosen))
    return pd.DataFrame(rows, columns=COLUMNS)
