"""``render``: a picture of one layout from every chosen engine, at 48x48 and at a size for people."""

from __future__ import annotations

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ifig_bench.commands.common import add_backend_argument, add_task_argument, non_negative_int, path_argument  # noqa: E402
from ifig_bench.env import ENV_ID  # noqa: E402
from ifig_bench.files import check_writable_file  # noqa: E402


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "render",
        help="save a PNG of one layout as each engine renders it",
        description="Render the layout and instruction that reset draws from --seed through the spec's camera: "
        "the 48x48 observation and a larger picture, one row per engine.",
    )
    add_backend_argument(parser, allow_all=True)
    add_task_argument(parser)
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the layout and instruction (default 0)")
    parser.add_argument("--size", type=int, default=240, help="side of the large picture in pixels (default 240)")
    parser.add_argument("--out", type=path_argument, required=True, help="PNG file to write")
    parser.set_defaults(func=run)


def render_layout(backend: str, task: str, seed: int, size: int):
    """(48x48 observation, size x size picture, info) of the layout drawn from ``seed``."""
    env = gym.make(ENV_ID, task=task, backend=backend, include_image=True, render_mode="rgb_array",
                   render_size=(size, size))
    try:
        observation, info = env.reset(seed=seed)
        return observation["image"], env.render(), info, env.unwrapped.layout
    finally:
        env.close()


def run(args) -> int:
    if args.size < 48:
        raise ValueError(f"--size must be at least 48, got {args.size}")
    if args.out.suffix.lower() != ".png":
        raise ValueError(f"--out must be a .png file, got {str(args.out)!r}")
    check_writable_file(args.out, "--out")  # before the rendering, which takes seconds per engine
    rows = [(b, *render_layout(b, args.task, args.seed, args.size)) for b in args.backend]
    fig, axes = plt.subplots(len(rows), 2, figsize=(6.4, 3.3 * len(rows)), squeeze=False)
    for (backend, small, large, info, layout), (ax_small, ax_large) in zip(rows, axes):
        ax_small.imshow(small, interpolation="nearest")
        ax_small.set_title(f"{backend}: 48x48 observation", fontsize=9)
        ax_large.imshow(large)
        ax_large.set_title(f"{backend}: {args.size}x{args.size}", fontsize=9)
        for ax in (ax_small, ax_large):
            ax.set_xticks([])
            ax.set_yticks([])
    positions = ", ".join(f"{k} ({v[0]:+.3f}, {v[1]:.3f})" for k, v in layout.to_dict().items())
    fig.suptitle(f"task {args.task}, seed {args.seed}: \"{info['instruction']}\"\n{positions}", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    print(f"wrote {args.out}")
    return 0
