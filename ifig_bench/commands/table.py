"""``table``: the paper's Table 1 per engine, timings, the cross-engine verdict, rank agreement
and transfer matrices, from a runs directory (ifig_bench.analysis.tables, ifig_bench.analysis.cross_engine)."""

from __future__ import annotations

import sys
from pathlib import Path

from ifig_bench.analysis.tables import FORMATS
from ifig_bench.commands.common import choice, path_argument
from ifig_bench.experiment.presets import PRESETS


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "table",
        help="Table 1 per engine, timings, and whether each method's result holds across engines",
        description="Read a runs directory and print the paper's Table 1 per engine (error cm, success %: mean +- std "
        "over seeds, 95 % bootstrap intervals), the wall-clock per method and per phase, the cross-engine verdict "
        "per method (holds / differs, criterion stated under the table), Kendall's tau of the methods' ordering "
        "between engines, and the train-on-A / evaluate-on-B matrices. Presets are never averaged together.",
    )
    parser.add_argument("--runs-dir", type=path_argument, default=Path("runs"),
                        help="the runs directory `run` wrote (default runs/)")
    parser.add_argument("--format", type=choice("format", FORMATS), default="md",
                        help=f"output format ({', '.join(FORMATS)}; default md)")
    parser.add_argument("--preset", type=choice("preset", list(PRESETS)), default=None,
                        help=f"only runs of this preset ({', '.join(PRESETS)}; "
                             f"default: every preset present, one report each)")
    parser.add_argument("--output", type=path_argument, default=None,
                        help="write to this file (atomically; its folder is made if needed) instead of stdout")
    parser.set_defaults(func=table)


def table(args) -> int:
    from ifig_bench.analysis.tables import build_report, render
    from ifig_bench.files import atomic_write_text, check_writable_file

    if args.output is not None:
        check_writable_file(args.output, "--output", create_folder=True)  # before the report is built
    text = render(build_report(args.runs_dir, args.preset), args.format)
    if args.output is None:
        sys.stdout.write(text)
    else:
        atomic_write_text(args.output, text)
        print(f"wrote {args.output}")
    return 0
