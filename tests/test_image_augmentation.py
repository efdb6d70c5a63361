"""DrQ's random shift (image_augmentation.py) and FastSAC's image_shift option on Pixel Flat's env."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from ifig_bench.experiment.fingerprint import configuration_fingerprint, current_fingerprint
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, PixelFlatConfig, StateInstructionObservation
from ifig_bench.methods.image_augmentation import random_shift, shift_images

RESULTS = Path(__file__).resolve().parents[1] / "docs/results/quick/runs"


def _crops(image, padded, size):
    """The (row, col) offsets at which ``image`` is a crop of ``padded``."""
    return [(a, b) for a in range(padded.shape[1] - size + 1) for b in range(padded.shape[2] - size + 1)
            if torch.equal(image, padded[:, a:a + size, b:b + size])]


def test_each_image_is_a_crop_of_its_edge_padded_self_at_an_offset_of_its_own():
    images = torch.randint(0, 256, (64, 3, 12, 12), dtype=torch.uint8)
    shifted = random_shift(images, 2, generator=torch.Generator().manual_seed(0))
    assert shifted.shape == images.shape and shifted.dtype == torch.float32
    padded = F.pad(images.float(), (2, 2, 2, 2), mode="replicate")
    offsets = [_crops(shifted[k], padded[k], 12) for k in range(64)]
    assert all(len(o) >= 1 for o in offsets)  # each is one crop (several only if the image repeats)
    assert len({o[0] for o in offsets}) > 10  # offsets drawn per image, not one for the batch
    unshifted = [k for k, o in enumerate(offsets) if (2, 2) in o]
    assert len(unshifted) < 16  # about 1 in 25 lands at the centre
    for k in unshifted:
        assert torch.equal(shifted[k], images[k].float())


def test_no_shift_is_the_identity_and_a_seeded_generator_repeats():
    images = torch.randint(0, 256, (5, 3, 8, 8), dtype=torch.uint8)
    assert torch.equal(random_shift(images, 0), images.float())
    first = random_shift(images, 3, generator=torch.Generator().manual_seed(7))
    assert torch.equal(first, random_shift(images, 3, generator=torch.Generator().manual_seed(7)))
    batch = shift_images({"image": images, "instruction": torch.ones(5, 4)}, ("image",), 0)
    assert torch.equal(batch["image"], images.float()) and torch.equal(batch["instruction"], torch.ones(5, 4))


@pytest.mark.parametrize("bad", [-1, 1.5, True, "4"])
def test_a_bad_shift_is_named(bad):
    with pytest.raises(ValueError, match="image shift"):
        random_shift(torch.zeros(1, 3, 4, 4), bad)
    with pytest.raises(ValueError, match="image shift"):
        PixelFlatConfig(image_shift=bad)


def test_a_shift_needs_images_to_shift():
    with pytest.raises(ValueError, match="image_shift 2 needs a dict observation with images"):
        FastSAC("MlpPolicy", StateInstructionObservation(make_env("single", "mujoco", False)), image_shift=2,
                device="cpu")


def test_the_new_field_at_its_default_keeps_the_committed_pixel_flat_demo_bc_run_s_fingerprint():
    """The quick run committed in session 33, before PixelFlatConfig.image_shift existed, is still the
    current configuration (fingerprint.ADDED_LATER); a shift of 4 is another."""
    committed = json.loads((RESULTS / "single/mujoco/pixel-flat-demo-bc/seed0/config.json").read_text())
    assert PixelFlatConfig().image_shift == 0
    assert current_fingerprint("pixel-flat-demo-bc", "single", "quick") == committed["fingerprint"]
    shifted = {**committed["hyperparameters"], "image_shift": 4}
    assert configuration_fingerprint("pixel-flat-demo-bc", shifted, None) != configuration_fingerprint(
        "pixel-flat-demo-bc", committed["hyperparameters"], None)


def _train(image_shift, steps=40):
    env = IMAGE_INSTRUCTION.training_env(make_env("single", "mujoco", True), demonstrations=False)
    torch.manual_seed(0)
    model = FastSAC("MultiInputPolicy", env, buffer_size=steps, learning_starts=20, batch_size=8, seed=0,
                    device="cpu", policy_kwargs=PixelFlatConfig().policy_kwargs(), image_shift=image_shift)
    model.learn(steps)
    env.close()
    return model


def test_pixel_sac_learns_from_shifted_images_and_the_shift_changes_the_update(tmp_path):
    """The same seed with and without the shift: the same 20 random warm-up steps in the buffer,
    and different parameters once the updates see shifted images; both finite. The option is saved."""
    plain, shifted = _train(0), _train(3)
    images = plain.replay_buffer.observations["image"], shifted.replay_buffer.observations["image"]
    np.testing.assert_array_equal(images[0][:20], images[1][:20])
    cnn = [(a, b) for a, b in zip(plain.critic.features_extractor.parameters(),
                                  shifted.critic.features_extractor.parameters())]
    assert all(torch.isfinite(b).all() for _, b in cnn)
    assert any(not torch.equal(a, b) for a, b in cnn)
    shifted.save(tmp_path / "m.zip")
    assert FastSAC.load(tmp_path / "m.zip", device="cpu").image_shift == 3
