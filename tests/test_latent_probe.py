"""The latent probe (ifig_bench/methods/latent_probe.py) and the VAE's foreground-weighted loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ifig_bench.methods.latent_probe import held_out_layouts, knn_probe, probe_entities
from ifig_bench.methods.vae import FOREGROUND_THRESHOLD, BetaVAE, VAEConfig, object_pixels


def _positions(n, seed):
    return np.random.default_rng(seed).uniform([-0.2, 0.45], [0.2, 0.75], (n, 2))


def test_a_code_that_is_a_folded_function_of_the_position_passes_the_probe():
    train, test = _positions(3000, 0), _positions(300, 1)

    def fold(xy):  # injective on the workspace, and not quadratic
        return np.stack([np.sin(12 * xy[:, 0]), np.cos(12 * xy[:, 0]), xy[:, 1] ** 3], axis=1)

    result = knn_probe(fold(train), train, fold(test), test)
    assert result["r2"] > 0.95 and result["error_cm"] < 1.5
    assert result["spread_cm"] > 8


def test_a_code_that_ignores_the_position_fails_the_probe():
    train, test = _positions(3000, 0), _positions(300, 1)
    rng = np.random.default_rng(2)
    result = knn_probe(rng.normal(size=(3000, 6)), train, rng.normal(size=(300, 6)), test)
    assert result["r2"] < 0.05
    assert result["error_cm"] == pytest.approx(result["spread_cm"], rel=0.2)


def test_probe_entities_reads_each_entity_from_its_state_columns():
    states = np.concatenate([_positions(2000, 3), _positions(2000, 4), _positions(2000, 5)], axis=1)
    codes = states[:, :2]  # the code holds the hand only
    report = probe_entities(codes[:1800], states[:1800], codes[1800:], states[1800:], ("hand", "blue", "landmark"))
    assert list(report) == ["hand", "blue", "landmark"]
    assert report["hand"]["r2"] > 0.95 and report["blue"]["r2"] < 0.1 and report["landmark"]["r2"] < 0.1


def test_probe_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="k = 0"):
        knn_probe(np.zeros((5, 2)), np.zeros((5, 2)), np.zeros((2, 2)), np.zeros((2, 2)), k=0)
    with pytest.raises(ValueError, match="differ in number"):
        knn_probe(np.zeros((5, 2)), np.zeros((4, 2)), np.zeros((2, 2)), np.zeros((2, 2)))


def test_held_out_frames_are_whole_layouts():
    layout_ids = np.repeat(np.arange(40), 25)  # 40 layouts of 25 frames
    mask = held_out_layouts(layout_ids, 100, np.random.default_rng(0))
    assert mask.sum() == 100
    held, trained = set(layout_ids[mask]), set(layout_ids[~mask])
    assert len(held) == 4 and not held & trained
    again = held_out_layouts(layout_ids, 100, np.random.default_rng(0))
    assert np.array_equal(mask, again)
    with pytest.raises(ValueError, match="frames = 0"):
        held_out_layouts(layout_ids, 0, np.random.default_rng(0))


def _scene(rng, n):
    """Table-grey frames with a small blue square somewhere (the puck) and nothing else."""
    images = np.full((n, 48, 48, 3), 150, np.uint8)
    for image, (r, c) in zip(images, rng.integers(0, 42, (n, 2))):
        image[r:r + 6, c:c + 6] = (20, 20, 200)
    return images


def test_foreground_weight_one_is_the_plain_loss_and_more_weighs_the_puck():
    rng = np.random.default_rng(0)
    images = _scene(rng, 64)
    plain, weighted = BetaVAE(VAEConfig()), BetaVAE(VAEConfig(foreground_weight=10.0))
    weighted.load_state_dict(plain.state_dict())
    for vae in (plain, weighted):
        vae.set_background(images)
    # the background is the table: the median hides the puck, which is somewhere else in most frames
    assert torch.allclose(plain.background, torch.full_like(plain.background, 150 / 255))
    x = plain.to_tensor(images)
    torch.manual_seed(0)
    recon, mean, logvar = plain(x)
    torch.manual_seed(0)
    a = plain.loss(x)
    expected = (recon - x).pow(2).flatten(1).sum(1).mean()
    assert torch.allclose(a["reconstruction"], expected)
    torch.manual_seed(0)
    b = weighted.loss(x)
    foreground = (x - plain.background).abs().amax(1, keepdim=True) > FOREGROUND_THRESHOLD
    assert foreground.float().mean().item() == pytest.approx(36 / 2304, rel=1e-6)
    expected = ((recon - x).pow(2) * (1 + 9 * foreground.float())).flatten(1).sum(1).mean()
    assert torch.allclose(b["reconstruction"], expected) and b["reconstruction"] > a["reconstruction"]
    with pytest.raises(ValueError, match="foreground_weight = 0.5"):
        VAEConfig(foreground_weight=0.5)


def test_the_background_is_saved_and_a_vae_saved_without_one_loads(tmp_path):
    vae = BetaVAE(VAEConfig(foreground_weight=5.0))
    vae.set_background(_scene(np.random.default_rng(1), 20))
    vae.save(tmp_path / "vae.pt")
    loaded, _ = BetaVAE.load(tmp_path / "vae.pt")
    assert torch.equal(loaded.background, vae.background) and loaded.config.foreground_weight == 5.0
    payload = torch.load(tmp_path / "vae.pt", weights_only=False)
    del payload["state_dict"]["background"]
    del payload["config"]["foreground_weight"]
    torch.save(payload, tmp_path / "old.pt")
    old, _ = BetaVAE.load(tmp_path / "old.pt")
    assert old.config.foreground_weight == 1.0 and not old.background.any()


def test_object_weight_weighs_the_puck_pixels_and_not_the_arms():
    rng = np.random.default_rng(2)
    images = _scene(rng, 16)  # a blue 6x6 puck on the table
    images[:, 30:40, 0:12] = (180, 10, 10)  # and a red arm block
    x = BetaVAE.to_tensor(images)
    found = object_pixels(x)
    assert found.shape == (16, 1, 48, 48) and found.dtype == torch.bool
    puck = (images == (20, 20, 200)).all(-1)
    assert puck.any() and (found[:, 0].numpy() == puck).all()  # the puck's pixels only, never the arm's
    plain = BetaVAE(VAEConfig(foreground_weight=10.0))
    weighted = BetaVAE(VAEConfig(foreground_weight=10.0, object_weight=5.0))
    weighted.load_state_dict(plain.state_dict())
    for vae in (plain, weighted):
        vae.set_background(images)
    recon = torch.rand_like(x)
    foreground = (x - plain.background).abs().amax(1, keepdim=True) > FOREGROUND_THRESHOLD
    expected = ((recon - x).pow(2) * (1 + 9 * foreground.float()) * (1 + 4 * found.float())).flatten(1).sum(1)
    assert torch.allclose(weighted.reconstruction_loss(recon, x), expected)
    assert torch.all(weighted.reconstruction_loss(recon, x) > plain.reconstruction_loss(recon, x))
    with pytest.raises(ValueError, match="object_weight = 0.0"):
        VAEConfig(object_weight=0.0)
