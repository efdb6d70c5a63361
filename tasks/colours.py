"""Which pixels of a task picture show which object, from the spec's colours.

Pure functions on uint8 RGB images, for any engine's picture: the pucks are pure blue and
green (spec.COLORS), the landmark black, the Sawyer arm red (its meshes' own colour on every
backend, shaded from dark to bright red). Thresholds are loose enough for every engine's
shading and tight enough that the light table is never counted. The arm's darkest shading is
as black as the landmark, so the landmark mask can hold a few arm pixels (callers that need
the landmark itself take the connected region nearest its projection, as
ifig_bench/experiment/image_agreement.py does).
"""

from __future__ import annotations

import numpy as np

#: Object names a mask is given for, in this order.
MASKED_OBJECTS = ("arm", "blue", "green", "landmark")


def colour_masks(image: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks (same leading shape as ``image`` without the channel axis) of each object's
    colour: ``arm``, ``blue``, ``green``, ``landmark``. ``image`` is (..., H, W, 3) uint8."""
    pixels = np.asarray(image).astype(np.int16)
    if pixels.shape[-1] != 3:
        raise ValueError(f"images must end with 3 colour channels, got shape {tuple(pixels.shape)}")
    r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    return {
        "arm": (r >= 48) & (g < 40) & (b < 40),
        "blue": (b > 120) & (r < 80) & (g < 80),
        "green": (g > 120) & (r < 80) & (b < 80),
        "landmark": (r < 40) & (g < 40) & (b < 40),
    }
