"""Behaviour cloning of a SAC actor on the demonstrations at the head of its replay buffer.

:func:`clone_actor` trains the actor alone (its feature extractor and MLP; no critic, no entropy
term) to output the demonstrated action as its deterministic action: Adam on the mean squared
error, summed over the action's coordinates, on batches drawn uniformly from the buffer's first
``rows`` transitions, where ``demonstrations.add_demonstrations`` puts the oracle's episodes. With
``image_shift`` every sampled image is shifted first (DrQ's random shift, image_augmentation.py):
without it Pixel Flat's actor fits the demonstrated frames and fails off them (docs/methods.md,
"Pixel Flat + demos + BC: tuning on validation episodes").

Written here because neither SB3 nor gymnasium clones a policy: the ``imitation`` package's BC
trains policies of its own class from its own trajectory format, not an SB3 SAC actor in place on
the replay buffer it will go on learning from.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ifig_bench.methods.image_augmentation import check_shift, shift_images

#: Batch size of a cloning update (the baselines' SAC batch, TASK_SPEC "Agents").
CLONING_BATCH = 64


def demonstrated_rows(model, rows: int) -> tuple[dict | torch.Tensor, torch.Tensor]:
    """The observations (a dict of tensors for a dict buffer) and actions of the first ``rows``
    transitions of ``model``'s replay buffer, as tensors (images as the buffer holds them, uint8)."""
    buffer = model.replay_buffer
    stored = buffer.buffer_size if buffer.full else buffer.pos
    if not isinstance(rows, (int, np.integer)) or isinstance(rows, bool) or not 0 < rows <= stored:
        raise ValueError(f"rows {rows!r} must be a whole number in 1..{stored} (the transitions the buffer holds)")
    if isinstance(buffer.observations, dict):
        observations = {key: torch.as_tensor(value[:rows, 0]) for key, value in buffer.observations.items()}
    else:
        observations = torch.as_tensor(buffer.observations[:rows, 0])
    return observations, torch.as_tensor(buffer.actions[:rows, 0])


def cloning_optimizer(model, learning_rate: float) -> torch.optim.Adam:
    """An Adam optimiser of the actor's parameters, apart from SAC's (whose state it leaves alone)."""
    if not (isinstance(learning_rate, (int, float)) and np.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate {learning_rate!r} must be a finite number > 0")
    return torch.optim.Adam(model.actor.parameters(), lr=learning_rate)


def clone_actor(model, rows: int, updates: int, learning_rate: float, image_shift: int = 0,
                batch_size: int = CLONING_BATCH, every: int = 0,
                on_every: Callable[[int, float], None] | None = None,
                optimizer: torch.optim.Optimizer | None = None) -> float:
    """``updates`` cloning steps of ``model.actor`` (a FastSAC's) on the buffer's first ``rows``
    transitions, with an Adam optimiser of its own at ``learning_rate`` (SAC's optimisers are left as
    they were; pass ``optimizer``, from :func:`cloning_optimizer`, to go on with one across calls),
    images shifted by up to ``image_shift`` pixels; batches and shifts come from torch's global
    generator, so a seeded run repeats. Calls ``on_every(k, loss)`` after every ``every`` updates.
    Returns the last batch's loss."""
    if not isinstance(updates, int) or isinstance(updates, bool) or updates < 1:
        raise ValueError(f"updates {updates!r} must be a whole number >= 1")
    optimizer = optimizer or cloning_optimizer(model, learning_rate)
    check_shift(image_shift)
    observations, actions = demonstrated_rows(model, rows)
    image_keys = model._image_keys()
    if image_shift and not image_keys:
        raise ValueError(f"image_shift {image_shift!r} needs a dict observation with images; this one is "
                         f"{model.observation_space}")
    loss = torch.tensor(float("nan"))
    for k in range(updates):
        batch_rows = torch.randint(0, rows, (batch_size,))
        if isinstance(observations, dict):
            batch = {key: value[batch_rows] for key, value in observations.items()}
            if image_shift:
                batch = shift_images(batch, image_keys, image_shift)
        else:
            batch = observations[batch_rows]
        loss = ((model.actor(batch, deterministic=True) - actions[batch_rows]) ** 2).sum(dim=1).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if every and (k + 1) % every == 0 and on_every is not None:
            on_every(k + 1, loss.item())
    return loss.item()
