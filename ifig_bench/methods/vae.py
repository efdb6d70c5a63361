"""The beta-VAE state representation of IFIG (TASK_SPEC "Agents": latent 6, which IFIGConfig raises to 16; encoder convs
kernels 5/3/3, filters 16/32/64, strides 3/2/2, then two fully connected layers; decoder mirrors it).

Hand-written because stable-baselines3 has no generative models. The layout follows the
Skew-Fit reference (rlkit's 48-px ConvVAE): the two fully connected layers are the heads that
map the 3x3x64 conv features to the latent mean and log-variance; the decoder maps z back to
3x3x64 with one fully connected layer and mirrors the convs with transposed convs
(64->32->16->3, kernels 3/3/6, strides 2/2/3), 48x48 out. The encoding of an image is the
encoder mean (``encode``). Images are uint8 HxWx3 in, floats in [0, 1] inside.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from tasks.colours import MASKED_OBJECTS, colour_masks

IMAGE_SIZE = 48


@dataclass(frozen=True)
class VAEConfig:
    """Architecture and loss of the beta-VAE (TASK_SPEC "Agents", IFIG)."""

    #: Latent dimension (TASK_SPEC: 6).
    latent_dim: int = 6
    #: Weight of the KL term. TASK_SPEC gives none. Skew-Fit's 48-px pusher uses 20; here a puck
    #: covers about 40 of 2,304 pixels and at 20 no reconstruction drew it. 1 drew it in 175 of
    #: 227 held-out frames (docs/methods.md, "IFIG's VAE"; docs/results/tuning/ifig_vae.py).
    beta: float = 1.0
    #: Adam learning rate of VAE training (rlkit's Skew-Fit default, 1e-3).
    learning_rate: float = 1e-3
    #: Minibatch size of VAE training (TASK_SPEC: batch 64).
    batch_size: int = 64
    #: Weight of the squared error of the pixels that show something other than the table (those
    #: that differ from :attr:`BetaVAE.background`, the per-pixel median of the training frames,
    #: by more than FOREGROUND_THRESHOLD in some channel); the table's pixels weigh 1. 1 is the
    #: paper's plain beta-VAE loss. A puck covers about 40 of the 2,304 pixels, and under the
    #: plain loss the code said nothing about where it was (docs/methods.md, "IFIG's latent code").
    foreground_weight: float = 1.0
    #: Extra weight of the pixels that show a puck or the landmark (tasks/colours.py: their spec
    #: colours in the true picture; not the arm's red), on top of ``foreground_weight``. A puck
    #: covers about 40 pixels to the arm's 400, so with the foreground weight alone moving a puck
    #: 10 cm shifts the code half as far as moving the hand 10 cm, and the controller's latent
    #: reward barely sees a push (docs/methods.md, "IFIG's reward: what a push is worth"). 1: no
    #: extra weight.
    object_weight: float = 1.0
    #: What the latent heads read (ENCODER_READOUTS): "paper", the flattened 3x3x64 features of
    #: the last conv (TASK_SPEC); "keypoints" adds, per channel of the first conv's 15x15 map, the
    #: expected image position under a softmax over the map (a spatial softmax, as in deep spatial
    #: autoencoders, Finn et al. 2016): 32 numbers that move with a small object by construction,
    #: where a puck's 6 pixels reach the 3x3 map only blurred (docs/methods.md, "IFIG's encoder").
    encoder_readout: str = "paper"

    def __post_init__(self):
        for name in ("foreground_weight", "object_weight"):
            value = getattr(self, name)
            if not value >= 1.0:
                raise ValueError(f"{name} = {value!r}; expected at least 1 (1: no extra weight)")
        if self.encoder_readout not in ENCODER_READOUTS:
            raise ValueError(f"unknown encoder_readout {self.encoder_readout!r}; "
                             f"allowed: {', '.join(ENCODER_READOUTS)}")


#: VAEConfig.encoder_readout's values.
ENCODER_READOUTS = ("paper", "keypoints")


#: A pixel is foreground where some channel differs from the background by more than this (images in [0, 1]).
FOREGROUND_THRESHOLD = 0.1


#: The objects whose pixels VAEConfig.object_weight weighs: the pucks and the landmark (the arm is
#: the rest of the foreground).
WEIGHTED_OBJECTS = tuple(name for name in MASKED_OBJECTS if name != "arm")


def object_pixels(x: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) bool: the pixels of float images ``x`` (N, 3, H, W) in [0, 1] that show one of
    WEIGHTED_OBJECTS by its spec colour (tasks.colours.colour_masks, on the uint8 picture)."""
    pixels = (x.detach() * 255.0).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()
    masks = colour_masks(pixels)
    found = np.zeros(pixels.shape[:3], bool)
    for name in WEIGHTED_OBJECTS:
        found |= masks[name]
    return torch.as_tensor(found).unsqueeze(1)


class SpatialSoftmax(nn.Module):
    """(N, C, H, W) feature maps -> (N, 2C): per channel the expected (x, y) in [-1, 1] under a
    softmax over the map's H x W cells (a learnt temperature per channel). Hand-written: torch
    has no such layer."""

    def __init__(self, channels: int, height: int, width: int):
        super().__init__()
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.flatten(), ys.flatten()], dim=1))  # (HW, 2)
        self.log_temperature = nn.Parameter(torch.zeros(channels))

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        n, c = maps.shape[:2]
        weights = torch.softmax(maps.flatten(2) * self.log_temperature.exp()[:, None], dim=2)  # (N, C, HW)
        return (weights @ self.grid).reshape(n, 2 * c)


class BetaVAE(nn.Module):
    def __init__(self, config: VAEConfig = VAEConfig()):
        super().__init__()
        self.config = config
        self.encoder = nn.Sequential(
            nn.Conv2d(3, 16, 5, stride=3), nn.ReLU(),   # 48 -> 15
            nn.Conv2d(16, 32, 3, stride=2), nn.ReLU(),  # 15 -> 7
            nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(),  # 7 -> 3
            nn.Flatten(),
        )
        features = read = 64 * 3 * 3
        if config.encoder_readout == "keypoints":  # the first conv's 15x15 map, before its ReLU
            self.keypoints = SpatialSoftmax(16, 15, 15)
            read += 2 * 16
        self.fc_mean = nn.Linear(read, config.latent_dim)
        self.fc_logvar = nn.Linear(read, config.latent_dim)
        self.fc_decode = nn.Linear(config.latent_dim, features)
        self.decoder = nn.Sequential(
            nn.ReLU(), nn.Unflatten(1, (64, 3, 3)),
            nn.ConvTranspose2d(64, 32, 3, stride=2), nn.ReLU(),  # 3 -> 7
            nn.ConvTranspose2d(32, 16, 3, stride=2), nn.ReLU(),  # 7 -> 15
            nn.ConvTranspose2d(16, 3, 6, stride=3),              # 15 -> 48
        )
        #: The picture of the empty scene, (1, 3, 48, 48) in [0, 1], that ``foreground_weight``
        #: measures pixels against (:meth:`set_background`); saved with the weights.
        self.register_buffer("background", torch.zeros(1, 3, IMAGE_SIZE, IMAGE_SIZE))

    def set_background(self, images) -> None:
        """The background is the per-pixel median of ``images`` (uint8 frames): the table, where
        the arm and the objects are somewhere else in most frames."""
        median = np.median(np.asarray(images), axis=0).astype(np.uint8)
        self.background.copy_(self.to_tensor(median))

    # -- tensors ---------------------------------------------------------------------------
    @staticmethod
    def to_tensor(images) -> torch.Tensor:
        """uint8 (N, 48, 48, 3) or (48, 48, 3) -> float (N, 3, 48, 48) in [0, 1]."""
        x = torch.as_tensor(np.asarray(images))
        if x.ndim == 3:
            x = x.unsqueeze(0)
        if x.shape[1:] != (IMAGE_SIZE, IMAGE_SIZE, 3):
            raise ValueError(f"images must be (N, {IMAGE_SIZE}, {IMAGE_SIZE}, 3) uint8, got {tuple(x.shape)}")
        return x.permute(0, 3, 1, 2).float() / 255.0

    def encode_tensor(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.config.encoder_readout == "keypoints":
            first = self.encoder[0](x)
            h = torch.cat([self.encoder[2:](self.encoder[1](first)), self.keypoints(first)], dim=1)
        else:
            h = self.encoder(x)
        return self.fc_mean(h), self.fc_logvar(h).clamp(-10.0, 10.0)

    def decode_tensor(self, z: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.decoder(self.fc_decode(z)))

    def forward(self, x: torch.Tensor):
        mean, logvar = self.encode_tensor(x)
        z = mean + torch.randn_like(mean) * torch.exp(0.5 * logvar)
        return self.decode_tensor(z), mean, logvar

    def reconstruction_loss(self, recon: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Per image: the summed squared error over pixels, the foreground's (the pixels of ``x``
        that differ from the background) weighted by ``foreground_weight``."""
        squared = F.mse_loss(recon, x, reduction="none")
        if self.config.foreground_weight != 1.0:
            foreground = (x - self.background).abs().amax(dim=1, keepdim=True) > FOREGROUND_THRESHOLD
            squared = squared * (1.0 + (self.config.foreground_weight - 1.0) * foreground.float())
        if self.config.object_weight != 1.0:
            squared = squared * (1.0 + (self.config.object_weight - 1.0) * object_pixels(x).float())
        return squared.flatten(1).sum(1)

    def loss(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """beta-VAE loss per image: Gaussian-decoder reconstruction (summed squared error over
        pixels, as rlkit's mean-times-size; the foreground's pixels weighted by
        ``foreground_weight``) + beta * KL(q(z|x) || N(0, I))."""
        recon, mean, logvar = self(x)
        reconstruction = self.reconstruction_loss(recon, x).mean()
        kl = (-0.5 * (1 + logvar - mean.pow(2) - logvar.exp()).sum(1)).mean()
        return {"loss": reconstruction + self.config.beta * kl, "reconstruction": reconstruction, "kl": kl}

    # -- numpy conveniences for wrappers and policies ----------------------------------------
    @torch.no_grad()
    def encode(self, images, batch_size: int = 512) -> np.ndarray:
        """z = encoder mean, (N, latent) float32 (or (latent,) for one image)."""
        single = np.asarray(images).ndim == 3
        x = self.to_tensor(images)
        out = [self.encode_tensor(x[i : i + batch_size])[0] for i in range(0, len(x), batch_size)]
        z = torch.cat(out).numpy().astype(np.float32)
        return z[0] if single else z

    @torch.no_grad()
    def decode(self, z) -> np.ndarray:
        """Latents (N, latent) -> uint8 images (N, 48, 48, 3)."""
        zt = torch.as_tensor(np.atleast_2d(np.asarray(z, dtype=np.float32)))
        x = self.decode_tensor(zt).permute(0, 2, 3, 1).numpy()
        return np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)

    def save(self, path, extra: dict | None = None) -> None:
        """Write the weights and config (atomically: temp file, then os.replace)."""
        from ifig_bench.files import atomic_torch_save

        atomic_torch_save({"config": asdict(self.config), "state_dict": self.state_dict(), "extra": extra or {}}, path)

    @classmethod
    def load(cls, path) -> tuple["BetaVAE", dict]:
        payload = torch.load(path, map_location="cpu", weights_only=False)
        vae = cls(VAEConfig(**payload["config"]))
        state = dict(payload["state_dict"])
        state.setdefault("background", vae.background)  # saved before the background existed
        vae.load_state_dict(state)
        vae.eval()
        return vae, payload.get("extra", {})


class NonFiniteLoss(RuntimeError):
    """A training loss became NaN or infinite: the run stops rather than report garbage."""


def train_vae(vae: BetaVAE, images: np.ndarray, updates: int, rng: np.random.Generator, *,
              weights: np.ndarray | None = None, optimizer: torch.optim.Optimizer | None = None,
              on_update=None) -> torch.optim.Optimizer:
    """``updates`` Adam steps on minibatches drawn from ``images`` (uniformly, or by ``weights``,
    Skew-Fit's skewed distribution). ``on_update(k, losses)`` is called after each step with floats.
    Raises NonFiniteLoss on a NaN/inf loss."""
    if optimizer is None:
        optimizer = torch.optim.Adam(vae.parameters(), lr=vae.config.learning_rate)
    p = None if weights is None else np.asarray(weights, dtype=np.float64) / np.sum(weights)
    vae.train()
    for k in range(updates):
        idx = rng.choice(len(images), size=min(vae.config.batch_size, len(images)),
                         replace=p is not None or len(images) < vae.config.batch_size, p=p)
        losses = vae.loss(vae.to_tensor(images[idx]))
        if not torch.isfinite(losses["loss"]):
            raise NonFiniteLoss(f"VAE loss became {losses['loss'].item()} at update {k} "
                                f"(reconstruction {losses['reconstruction'].item()}, kl {losses['kl'].item()})")
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
        if on_update is not None:
            on_update(k, {name: float(v.item()) for name, v in losses.items()})
    vae.eval()
    return optimizer


@torch.no_grad()
def reconstruction_error(vae: BetaVAE, images: np.ndarray) -> float:
    """Mean per-image reconstruction loss (BetaVAE.reconstruction_loss: the loss the VAE trains
    on, foreground weighted) of the deterministic (z = mean) reconstruction."""
    x = vae.to_tensor(images)
    recon = vae.decode_tensor(vae.encode_tensor(x)[0])
    return float(vae.reconstruction_loss(recon, x).mean())


def latent_bounds(latents: np.ndarray, quantile: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension range of the latents seen in data (``quantile`` trimmed at each end, then
    widened by 10 %): the box the meta-controller's goals live in."""
    low = np.quantile(latents, quantile, axis=0)
    high = np.quantile(latents, 1 - quantile, axis=0)
    margin = 0.1 * np.maximum(high - low, 1e-3)
    return (low - margin).astype(np.float32), (high + margin).astype(np.float32)


@torch.no_grad()
def object_reconstruction_errors(vae: BetaVAE, images: np.ndarray, objects=None) -> dict:
    """How well the deterministic reconstruction shows each object (tasks/colours.py masks of the
    true images): per object, the mean squared error per pixel of that object (summed over the 3
    channels, images in [0, 1]) and how many of its pixels an image holds on average; the same
    for the whole picture and for what no mask covers (the table). A VAE that draws the table and
    the arm but not the pucks has a small whole-picture error and a large puck error: the total
    alone hides it. Objects no image shows (green on the single task) are left out; with ``objects``
    (the task's objects) only the arm and those are reported (the multi task has no landmark, and
    the arm's darkest shading would otherwise be reported as one), and "table" is still what no
    colour mask covers."""
    x = vae.to_tensor(images)
    recon = vae.decode_tensor(vae.encode_tensor(x)[0])
    squared = (recon - x).pow(2).sum(1).numpy()  # (N, H, W)
    masks = colour_masks(images)
    covered = np.zeros(squared.shape, bool)
    out = {}
    reported = MASKED_OBJECTS if objects is None else ("arm", *objects)
    for name in MASKED_OBJECTS:
        mask = masks[name]
        covered |= mask
        if mask.any() and name in reported:
            out[name] = {"pixel_error": float(squared[mask].mean()), "pixels_per_image": float(mask.sum() / len(mask))}
    out["table"] = {"pixel_error": float(squared[~covered].mean()),
                    "pixels_per_image": float((~covered).sum() / len(covered))}
    out["whole"] = {"pixel_error": float(squared.mean()), "pixels_per_image": float(squared[0].size)}
    return out
