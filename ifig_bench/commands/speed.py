"""``speed``: summarise a speed-suite JSON file as markdown tables."""

from __future__ import annotations

from ifig_bench.analysis.speed_report import markdown_report
from ifig_bench.commands.common import path_argument


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "speed",
        help="turn a pytest-benchmark JSON file from benchmarks/ into markdown tables",
        description="Make the file with `pytest benchmarks/ --benchmark-only --benchmark-json BENCH.json`, then "
        "summarise it: per engine steps/s with and without images, ms per frame, simulated seconds per wall "
        "second, and the ratios to the raw engine and the stock env measured in the same run; per method "
        "(benchmarks/test_speed_training.py) env steps/s of our training loop and of stock SB3 and their ratio.",
    )
    parser.add_argument("--json", type=path_argument, required=True, metavar="BENCH.json",
                        help="pytest-benchmark JSON file")
    parser.add_argument("--out", type=path_argument, default=None, help="also write the markdown to this file")
    parser.set_defaults(func=run)


def run(args) -> int:
    report = markdown_report(args.json)
    print(report)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(report)
    return 0
