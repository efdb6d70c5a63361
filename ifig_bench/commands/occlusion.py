"""``occlusion``: how much of each object the arm hides in the 48x48 picture, per engine."""

from __future__ import annotations

from ifig_bench.commands.common import add_backend_argument, add_task_argument, episode_count, path_argument
from ifig_bench.files import atomic_write_text, check_writable_file


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "occlusion",
        help="measure how often the arm hides each object in the picture, per engine",
        description="Render the task's evaluation layouts on each engine, once as they are and once per object "
        "with the hand parked away from it, and report the arm's share of the picture and how often each "
        "object is hidden (ifig_bench/experiment/occlusion.py).",
    )
    add_backend_argument(parser, allow_all=True, default="all")
    add_task_argument(parser, allow_both=True, default="both")
    parser.add_argument("--layouts", type=episode_count, default=None,
                        help="the first N layouts of the evaluation set (1-100; default all 100)")
    parser.add_argument("--output", type=path_argument, default=None,
                        help="also write the table to this file (.md for markdown, .csv for CSV)")
    parser.set_defaults(func=run)


def run(args) -> int:
    from ifig_bench.experiment.occlusion import occlusion_table

    backends = args.backend if isinstance(args.backend, list) else [args.backend]
    tasks = args.task if isinstance(args.task, list) else [args.task]
    if args.output is not None:
        if args.output.suffix.lower() not in (".md", ".csv"):
            raise ValueError(f"--output must end in .md or .csv, got {str(args.output)!r}")
        check_writable_file(args.output, "--output")  # before the rendering
    table = occlusion_table(backends, tasks, args.layouts, progress=lambda e, t: print(f"rendering {t} on {e} ..."))
    text = table.to_markdown(index=False, floatfmt=".1f")
    print(text)
    if args.output is not None:
        csv = args.output.suffix.lower() == ".csv"
        atomic_write_text(args.output, table.to_csv(index=False) if csv else text + "\n")
        print(f"wrote {args.output}")
    return 0
