"""Does a latent code say where each object is? A probe for IFIG's VAE (issue 13).

IFIG's controller is rewarded by the latent distance to its goal picture, so it can learn to push a
puck only if the code moves when the puck moves. The whole-picture reconstruction error does not
say whether it does (a VAE that draws the table and the arm and no puck has a small one), and a
VAE measured on frames of the layouts it trained on can have memorised them. This probe fits the
true xy of each entity from the codes of training frames and scores it on held-out frames of
other layouts: R^2 (1: the code fixes the position; 0 or below: it says nothing about it) and the
mean error in cm. The true state is read for this report only; no agent sees it.

The probe is k-nearest neighbours in the code (each dimension scaled to unit spread): it has no
form to fit, so a code that is a folded, non-linear function of the position still passes.
Hand-written because it is ten lines of numpy and the project does not depend on scikit-learn.
"""

from __future__ import annotations

import numpy as np

#: Neighbours averaged by the probe.
PROBE_NEIGHBOURS = 10


def knn_probe(train_codes, train_xy, test_codes, test_xy, k: int = PROBE_NEIGHBOURS) -> dict:
    """Predict each test xy as the mean xy of the ``k`` training codes nearest its code; returns
    ``{"r2", "error_cm", "spread_cm"}`` (spread: the mean distance of the test xy from their mean,
    the error of knowing nothing). Positions in metres."""
    train_codes, test_codes = np.asarray(train_codes, np.float64), np.asarray(test_codes, np.float64)
    train_xy, test_xy = np.asarray(train_xy, np.float64), np.asarray(test_xy, np.float64)
    if len(train_codes) != len(train_xy) or len(test_codes) != len(test_xy):
        raise ValueError(f"codes and positions differ in number: {len(train_codes)} / {len(train_xy)} training, "
                         f"{len(test_codes)} / {len(test_xy)} test")
    if not 1 <= k <= len(train_codes):
        raise ValueError(f"k = {k!r}; expected 1 to the number of training codes ({len(train_codes)})")
    scale = np.maximum(train_codes.std(axis=0), 1e-9)
    a, b = train_codes / scale, test_codes / scale
    squared = (b**2).sum(1)[:, None] - 2.0 * b @ a.T + (a**2).sum(1)[None, :]
    nearest = np.argpartition(squared, k - 1, axis=1)[:, :k]
    predicted = train_xy[nearest].mean(axis=1)
    centred = test_xy - test_xy.mean(axis=0)
    total = float((centred**2).sum())
    residual = float(((predicted - test_xy) ** 2).sum())
    return {"r2": 1.0 - residual / total if total > 0 else float("nan"),
            "error_cm": float(100.0 * np.linalg.norm(predicted - test_xy, axis=1).mean()),
            "spread_cm": float(100.0 * np.linalg.norm(centred, axis=1).mean())}


def probe_entities(train_codes, train_states, test_codes, test_states, entities) -> dict:
    """:func:`knn_probe` per entity; ``states`` are the env's 6-d ``state`` observations, xy of
    ``entities`` in order (``("hand", "blue", "landmark")`` on the single task)."""
    train_states, test_states = np.asarray(train_states), np.asarray(test_states)
    return {name: knn_probe(train_codes, train_states[:, 2 * i: 2 * i + 2], test_codes,
                            test_states[:, 2 * i: 2 * i + 2])
            for i, name in enumerate(entities)}


def held_out_layouts(layout_ids, frames: int, rng: np.random.Generator) -> np.ndarray:
    """A boolean mask over frames: whole layouts drawn at random until at least ``frames`` frames
    are held out, so a held-out frame's layout is never trained on."""
    layout_ids = np.asarray(layout_ids)
    if not 0 < frames < len(layout_ids):
        raise ValueError(f"frames = {frames!r}; expected between 1 and {len(layout_ids) - 1}")
    mask = np.zeros(len(layout_ids), bool)
    for layout in rng.permutation(np.unique(layout_ids)):
        mask |= layout_ids == layout
        if mask.sum() >= frames:
            break
    if mask.all():
        raise ValueError("holding out that many frames leaves no layout to train on")
    return mask
