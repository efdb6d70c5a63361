"""``export``: compact copies of finished runs (no checkpoints or buffers), e.g. for docs/results."""

from __future__ import annotations

from pathlib import Path

from ifig_bench.commands.common import path_argument, preset_name


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "export", help="copy finished runs without checkpoints or buffers (for sharing and docs/results)",
        description="Copy each finished run's config, status, metrics, timings, evaluation episodes, learning curves, "
        "pictures and transfer evaluations, plus the image-agreement files and sweep records, into --to with the "
        "same layout; `table` and `plot` read the copy as they read the runs directory. Idempotent.")
    parser.add_argument("--runs-dir", type=path_argument, default=Path("runs"),
                        help="the runs directory (default runs/)")
    parser.add_argument("--to", dest="dest", type=path_argument, required=True, help="destination folder")
    parser.add_argument("--preset", type=preset_name, default=None, help="only runs of this preset (default: all)")
    parser.set_defaults(func=export)


def export(args) -> int:
    from ifig_bench.analysis.export import export_compact

    counts = export_compact(args.runs_dir, args.dest, args.preset)
    print(f"exported {counts['runs']} finished runs to {args.dest} ({counts['files_copied']} files copied, "
          f"{counts['not_finished']} runs not finished left out)")
    return 0
