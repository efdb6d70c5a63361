"""Pictures written into a run directory: VAE reconstructions and imagined goals (IFIG paper
Figures 4 and 6). Matplotlib with the Agg backend; files written atomically."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ifig_bench.files import atomic_write_via  # noqa: E402


def _save(fig, path: Path) -> None:
    atomic_write_via(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def _off(ax) -> None:
    ax.set_xticks([])
    ax.set_yticks([])


def save_reconstructions(vae, images: np.ndarray, path: Path) -> None:
    """Top row: frames; bottom row: their reconstructions decode(encoder mean)."""
    recon = vae.decode(vae.encode(images))
    n = len(images)
    fig, axes = plt.subplots(2, n, figsize=(1.2 * n, 2.6), squeeze=False)
    for k in range(n):
        axes[0, k].imshow(images[k], interpolation="nearest")
        axes[1, k].imshow(recon[k], interpolation="nearest")
        _off(axes[0, k])
        _off(axes[1, k])
    axes[0, 0].set_ylabel("frame", fontsize=8)
    axes[1, 0].set_ylabel("VAE", fontsize=8)
    fig.suptitle("beta-VAE reconstructions (z = encoder mean)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def save_imagined_goals(rows, path: Path) -> None:
    """One row per episode: initial image, decoded latent goals in order, final image.
    ``rows`` holds (episode, first image, decoded goals (N, 48, 48, 3), final image, final info)."""
    columns = 2 + max(len(r[2]) for r in rows)
    fig, axes = plt.subplots(len(rows), columns, figsize=(1.1 * columns, 1.35 * len(rows) + 0.3), squeeze=False)
    for axes_row, (episode, first, goals, final, info) in zip(axes, rows):
        pictures = [("start", first)] + [(f"goal {k + 1}", g) for k, g in enumerate(goals)]
        pictures += [None] * (columns - 1 - len(pictures)) + [("final", final)]
        for ax, item in zip(axes_row, pictures):
            _off(ax)
            if item is None:
                ax.axis("off")
                continue
            ax.imshow(item[1], interpolation="nearest")
            ax.set_title(item[0], fontsize=6)
        axes_row[0].set_ylabel(f"#{episode.index}\n{episode.instruction.text}\n{info['error_cm']:.1f} cm", fontsize=6)
    fig.suptitle("imagined goals: start, decoded latent goals of the meta-controller, final frame", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
