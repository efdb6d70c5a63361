"""How alike two engines' pictures of the same layout are.

Agents that learn from pixels see the engine's rendering, so a policy moved to another engine
meets slightly different pictures even where the physics agrees. The figures here put a number
on that: where each object's colour region lands (its centroid, in pixels) and how far the raw
pixels differ. The conformance suite uses :func:`object_centroids` on hand-picked open layouts;
``transfer`` reports :func:`compare_engines` on the task's evaluation layouts next to its matrix.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
from scipy import ndimage

from tasks import spec
from tasks.colours import colour_masks
from tasks.layout import Layout

#: Smallest colour region (pixels) counted as the object rather than a stray shaded pixel.
MIN_REGION_PIXELS = 5


def _projected_top(name: str, layout: Layout) -> np.ndarray:
    """Pixel (column, row) of the spec camera's projection of the object's top face centre."""
    top = spec.PUCK_HEIGHT if name in spec.PUCKS else spec.LANDMARK_THICKNESS
    return spec.project_to_pixels([[*layout.position(name), top]])[0]


def object_region(masks: dict[str, np.ndarray], name: str, layout: Layout) -> np.ndarray | None:
    """The pixels of ``name``'s colour (``masks``: tasks.colours.colour_masks of one picture) in the
    connected region nearest the object's projected position, as a boolean mask; None where the
    picture holds none of its colour. The arm's darkest shading is as black as the landmark, so
    a plain mask would mix the two."""
    regions, count = ndimage.label(masks[name])
    if count == 0:
        return None
    projected = _projected_top(name, layout)
    labels = range(1, count + 1)
    candidates = [np.array(c)[::-1] + 0.5 for c in ndimage.center_of_mass(masks[name], regions, labels)]
    best = min(range(count), key=lambda k: np.linalg.norm(candidates[k] - projected))
    return regions == best + 1


def object_centroids(image: np.ndarray, layout: Layout) -> dict[str, np.ndarray]:
    """Centroid (column, row) of each object's colour region in the image (:func:`object_region`).
    An object whose region is smaller than MIN_REGION_PIXELS (hidden by the arm, say) is left out."""
    masks = colour_masks(image)
    centroids = {}
    for name in spec.get_task(layout.task).objects:
        region = object_region(masks, name, layout)
        if region is not None and region.sum() >= MIN_REGION_PIXELS:
            rows, cols = np.nonzero(region)
            centroids[name] = np.array([cols.mean(), rows.mean()]) + 0.5
    return centroids


def render_layouts(backend_name: str, task: str, layouts: Iterable[Layout]) -> list[np.ndarray]:
    """The task camera's picture of each layout on one engine (one backend, reused)."""
    from backends.registry import make_backend

    backend = make_backend(backend_name, task, render=True)
    try:
        images = []
        for layout in layouts:
            backend.set_layout(layout)
            images.append(backend.render())
        return images
    finally:
        backend.close()


def compare_engines(from_backend: str, to_backend: str, task: str, layouts: Iterable[Layout]) -> dict:
    """Render the same layouts on both engines and compare the pictures.

    Returns ``layouts`` (how many), ``centroid_gap_px`` (per object, the mean distance between
    its centroids on the two engines, over the layouts where it is visible on both),
    ``max_centroid_gap_px`` (the largest single gap) and ``mean_abs_pixel_difference`` (mean
    absolute difference of all pixels and channels, 0-255).
    """
    layouts = list(layouts)
    if not layouts:
        raise ValueError("compare_engines needs at least one layout")
    source_images = render_layouts(from_backend, task, layouts)
    target_images = render_layouts(to_backend, task, layouts)
    gaps: dict[str, list[float]] = {name: [] for name in spec.get_task(task).objects}
    for layout, source, target in zip(layouts, source_images, target_images):
        ours, theirs = object_centroids(source, layout), object_centroids(target, layout)
        for name in gaps:
            if name in ours and name in theirs:
                gaps[name].append(float(np.linalg.norm(ours[name] - theirs[name])))
    every_gap = [gap for values in gaps.values() for gap in values]
    pixel_difference = np.mean([np.abs(s.astype(float) - t.astype(float)).mean()
                                for s, t in zip(source_images, target_images)])
    return {
        "layouts": len(layouts),
        "centroid_gap_px": {name: float(np.mean(values)) if values else float("nan") for name, values in gaps.items()},
        "max_centroid_gap_px": max(every_gap) if every_gap else float("nan"),
        "mean_abs_pixel_difference": float(pixel_difference),
    }
