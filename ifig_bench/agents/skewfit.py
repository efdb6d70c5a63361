"""Skew-Fit (Pong et al. 2020): goals drawn from the visited states reweighted by p(z)^alpha.

Hand-written because stable-baselines3 has no notion of a goal distribution learnt from data.
Skew-Fit estimates the density of each visited image and samples goals (and the VAE's
fine-tuning data) with weights proportional to p^alpha, alpha < 0 (TASK_SPEC: alpha = -1), so
rarely visited states become goals more often and the state coverage grows. We estimate the
density in the VAE's latent space with a Gaussian kernel density over a random reference subset
(cheap, and monotone in the same sense as Skew-Fit's importance-sampled VAE likelihood: states
in crowded regions of the latent space get high p and low weight).

:class:`GoalPool` holds the images the agent has seen (exploration data plus every frame the
goal-reaching controller visits), their current latents and the skewed weights.
"""

from __future__ import annotations

import numpy as np

#: TASK_SPEC "Agents": Skew-Fit's skew exponent.
SKEW_ALPHA = -1.0


def kde_log_density(latents: np.ndarray, reference: np.ndarray, bandwidth: float | None = None) -> np.ndarray:
    """log p(z) of each latent under a Gaussian KDE centred on ``reference`` (Scott's bandwidth
    per dimension unless ``bandwidth`` is given)."""
    latents = np.asarray(latents, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    n, d = reference.shape
    if bandwidth is None:
        scale = np.maximum(reference.std(axis=0), 1e-3) * n ** (-1.0 / (d + 4))
    else:
        scale = np.full(d, float(bandwidth))
    out = np.empty(len(latents))
    for start in range(0, len(latents), 1024):
        diff = (latents[start : start + 1024, None, :] - reference[None, :, :]) / scale
        log_k = -0.5 * np.sum(diff**2, axis=2)
        m = log_k.max(axis=1, keepdims=True)
        out[start : start + 1024] = (m[:, 0] + np.log(np.exp(log_k - m).mean(axis=1))
                                     - np.sum(np.log(scale)) - 0.5 * d * np.log(2 * np.pi))
    return out


def skew_weights(log_density: np.ndarray, alpha: float = SKEW_ALPHA, clip_quantile: float = 0.01) -> np.ndarray:
    """Normalised sampling weights proportional to p^alpha (computed in log space).

    Skew-Fit clips extreme weights for stability; we clip the log density at ``clip_quantile``
    from below so one outlier cannot take all the probability mass."""
    log_density = np.asarray(log_density, dtype=np.float64)
    if len(log_density) > 1 and clip_quantile > 0:
        log_density = np.maximum(log_density, np.quantile(log_density, clip_quantile))
    log_w = alpha * log_density
    log_w -= log_w.max()
    w = np.exp(log_w)
    return w / w.sum()


class GoalPool:
    """Images seen so far, their latents under the current VAE, and Skew-Fit weights."""

    def __init__(self, capacity: int, image_shape=(48, 48, 3), latent_dim: int = 6, alpha: float = SKEW_ALPHA,
                 reference_size: int = 1000):
        self.images = np.zeros((capacity, *image_shape), np.uint8)
        self.latents = np.zeros((capacity, latent_dim), np.float32)
        self.size = 0
        self.alpha = alpha
        self.reference_size = reference_size
        self._weights: np.ndarray | None = None

    @property
    def capacity(self) -> int:
        return len(self.images)

    def add(self, image: np.ndarray, latent: np.ndarray) -> int:
        """Store one frame; returns its index. Raises when full (the preset sizes the pool)."""
        if self.size >= self.capacity:
            raise RuntimeError(f"goal pool is full ({self.capacity} images); raise the preset's pool size")
        self.images[self.size] = image
        self.latents[self.size] = latent
        self.size += 1
        return self.size - 1

    def add_many(self, images: np.ndarray, latents: np.ndarray) -> None:
        for image, latent in zip(images, latents):
            self.add(image, latent)

    def reencode(self, vae) -> None:
        """Recompute every latent with ``vae`` (after it was fine-tuned) and the weights."""
        self.latents[: self.size] = vae.encode(self.images[: self.size])
        self.update_weights(np.random.default_rng(0))

    def update_weights(self, rng: np.random.Generator) -> np.ndarray:
        z = self.latents[: self.size]
        ref = z if self.size <= self.reference_size else z[rng.choice(self.size, self.reference_size, replace=False)]
        self._weights = skew_weights(kde_log_density(z, ref), self.alpha)
        return self._weights

    @property
    def weights(self) -> np.ndarray:
        """Weights over the first ``len(weights)`` images: frames added since the last
        :meth:`update_weights` (a KDE pass, done once per Skew-Fit round) are not goals yet."""
        if self._weights is None:
            self.update_weights(np.random.default_rng(self.size))
        return self._weights

    def sample_indices(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Indices drawn from the skewed distribution p^alpha."""
        w = self.weights
        return rng.choice(len(w), size=n, p=w)

    def state(self) -> dict:
        return {"images": self.images[: self.size], "latents": self.latents[: self.size]}

    def load_state(self, state: dict) -> None:
        n = len(state["images"])
        if n > self.capacity:
            raise RuntimeError(f"saved goal pool holds {n} images, more than capacity {self.capacity}")
        self.images[:n] = state["images"]
        self.latents[:n] = state["latents"]
        self.size = n
        self._weights = None
