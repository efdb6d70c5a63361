"""``plot``: the figures across engines from a runs directory (learning curves as the paper's
Figure 5, Table 1 as bars, IFIG's imagined goals), written as PNGs; see ifig_bench/analysis/plots.py."""

from __future__ import annotations

from pathlib import Path

from ifig_bench.commands.common import add_task_argument, path_argument


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "plot",
        help="figures across engines from a runs directory: learning curves, Table 1 bars, imagined goals",
        description="Read the runs of one preset and write, per task, learning_curves_<task>.png (paper Figure 5: "
        "cumulative distance to goals per training episode, mean +- std over seeds, one panel per engine), "
        "table1_bars_<task>.png (Table 1 as bars, one per engine) and imagined_goals_<task>.png (each engine's "
        "IFIG imagined goals). Prints the files written and the runs that are missing or unfinished.",
    )
    parser.add_argument("--runs-dir", type=path_argument, default=Path("runs"),
                        help="where `run` wrote its runs (default runs/)")
    parser.add_argument("--output", type=path_argument, default=None,
                        help="folder for the PNGs (default <runs-dir>/figures)")
    parser.add_argument("--preset", default=None,
                        help="use the runs of this preset (required when the runs directory holds several)")
    add_task_argument(parser, allow_both=True, default="both")
    parser.set_defaults(func=plot)


def plot(args) -> int:
    from ifig_bench.analysis.plots import plot_runs

    output = args.output if args.output is not None else args.runs_dir / "figures"
    report = plot_runs(args.runs_dir, output, preset=args.preset, tasks=args.task)
    print(f"wrote {len(report.written)} figures:")
    for path in report.written:
        print(f"  {path}")
    if report.notes:
        print("missing, unfinished or skipped:")
        for note in report.notes:
            print(f"  {note}")
    return 0
