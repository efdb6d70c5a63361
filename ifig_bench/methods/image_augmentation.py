"""DrQ's random shift (Kostrikov, Yarats and Fergus 2020, "Image augmentation is all you need"):
each image of a batch moved by up to ``pad`` pixels each way, padded with its edge pixels and cropped
back to its size at an offset of its own. A pixel learner then cannot tell layouts apart by a few
exact pixels, and must use what moves with the objects.

Written here because neither SB3 nor torch has it per image: torchvision's ``RandomCrop`` draws one
offset per call (the whole batch moves together) and is not a dependency of this project.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def check_shift(pad) -> int:
    """``pad`` as a whole number of pixels >= 0, or a ValueError naming it."""
    if isinstance(pad, bool) or not isinstance(pad, int) or pad < 0:
        raise ValueError(f"image shift {pad!r} must be a whole number of pixels >= 0")
    return pad


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """``images`` (N, C, H, W), each shifted by its own random offset of up to ``pad`` pixels in each
    direction; float32, on the scale it came in (SB3's preprocessing divides by 255 later). The
    offsets come from ``generator`` (torch's global generator if None), so a seeded run repeats."""
    check_shift(pad)
    if images.dim() != 4:
        raise ValueError(f"images of shape {tuple(images.shape)}: expected (N, C, H, W)")
    images = images.float()
    if pad == 0:
        return images
    n, channels, height, width = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    dy, dx = torch.randint(0, 2 * pad + 1, (2, n), generator=generator, device=images.device)
    rows = (dy[:, None] + torch.arange(height, device=images.device))[:, None, :, None]
    cols = (dx[:, None] + torch.arange(width, device=images.device))[:, None, None, :]
    batch = torch.arange(n, device=images.device)[:, None, None, None]
    channel = torch.arange(channels, device=images.device)[None, :, None, None]
    return padded[batch, channel, rows, cols]


def shift_images(observations: dict, image_keys: tuple[str, ...], pad: int) -> dict:
    """A copy of a batch of dict observations with the images under ``image_keys`` shifted."""
    return {key: random_shift(value, pad) if key in image_keys else value for key, value in observations.items()}
