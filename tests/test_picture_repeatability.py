"""The picture-repeatability figures (ifig_bench/experiment/picture_repeatability.py) on hand-made
pictures; the real engines' pairs are the conformance suite's."""

from __future__ import annotations

import numpy as np
import pytest

from ifig_bench.experiment.picture_repeatability import PIXEL_TOLERANCE, differing_pixel_share


def test_identical_pictures_share_every_pixel():
    picture = np.random.default_rng(0).integers(0, 256, (48, 48, 3), dtype=np.uint8)
    assert differing_pixel_share(picture, picture.copy()) == 0.0


def test_a_pixel_differs_when_one_channel_passes_the_tolerance():
    a = np.full((4, 4, 3), 100, np.uint8)
    b = a.copy()
    b[0, 0, 2] = 100 + int(PIXEL_TOLERANCE) + 1  # one channel of one pixel beyond the tolerance
    b[1, 1, :] = 100 + int(PIXEL_TOLERANCE)  # every channel of another within it
    assert differing_pixel_share(a, b) == pytest.approx(1 / 16)


def test_no_uint8_wraparound():
    a = np.zeros((2, 2, 3), np.uint8)
    b = np.full((2, 2, 3), 255, np.uint8)
    assert differing_pixel_share(a, b) == 1.0 and differing_pixel_share(b, a) == 1.0
