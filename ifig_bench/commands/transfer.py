"""``transfer``: evaluate policies trained on one engine on another (same fixed evaluation set)."""

from __future__ import annotations

import math
from pathlib import Path

from rich import box
from rich.console import Console
from rich.table import Table

from backends.registry import available_backends
from ifig_bench.commands.common import (
    SEEDS_SYNTAX,
    add_task_argument,
    choice,
    episode_count,
    method_list,
    path_argument,
    seed_list,
)
from ifig_bench.methods import available_methods


def register(subparsers) -> None:
    backends = ", ".join(available_backends())
    parser = subparsers.add_parser(
        "transfer",
        help="evaluate policies trained on one engine on another (same evaluation set)",
        description="Load each finished run trained on --from and evaluate its policy on the --to engine(s), on the "
        "same first episodes of the task's fixed evaluation set, writing "
        "runs/<task>/<from>/<method>/seed<k>/transfer/<to>/ (evaluation.csv, timing.json, metrics.json). Also "
        "compares the two engines' pictures of the same layouts (runs/transfer_images/<from>_to_<to>.json). "
        "Finished transfers are skipped; a killed one resumes.",
    )
    parser.add_argument("--from", dest="from_backend", type=choice("backend", available_backends(), False),
                        default="mujoco", metavar="BACKEND",
                        help=f"engine the policies were trained on ({backends}; default mujoco)")
    parser.add_argument("--to", dest="to_backends", type=choice("backend", available_backends(), True),
                        default="all", metavar="BACKEND|all",
                        help=f"engine(s) to evaluate on ({backends}, all: every other one; default all)")
    add_task_argument(parser, allow_both=True, default="both")
    parser.add_argument("--method", type=method_list, default=None,
                        help=f"comma-separated methods ({', '.join(available_methods())}, all; default all)")
    parser.add_argument("--runs-dir", type=path_argument, default=Path("runs"),
                        help="the runs directory (default runs/)")
    parser.add_argument("--seeds", type=seed_list, default=None,
                        help=f"transfer the runs of these {SEEDS_SYNTAX} (default: every finished seed found)")
    parser.add_argument("--eval-episodes", type=episode_count, default=None,
                        help="evaluate on the first N of the 100 fixed episodes (default: the source run's); for tests")
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")
    parser.set_defaults(func=run)


def _targets(from_backend: str, to_backends: list[str]) -> list[str]:
    """The engines to evaluate on; ``--to all`` means every engine but the source."""
    if to_backends == available_backends():
        return [b for b in to_backends if b != from_backend]
    if to_backends == [from_backend]:
        others = ", ".join(b for b in available_backends() if b != from_backend)
        raise ValueError(f"--to {from_backend} is the engine the policies were trained on (--from {from_backend}); "
                         f"allowed: {others}, all")
    return to_backends


def _finished_sources(runs_dir: Path, from_backend: str, tasks: list[str], methods: list[str],
                      seeds: list[int] | None) -> list[Path]:
    """Folders of the finished runs trained on ``from_backend`` for the selection, in method order."""
    from ifig_bench.experiment.run_dir import RunDir, iter_run_dirs

    found = []
    for method in methods:
        for task in tasks:
            for folder in iter_run_dirs(runs_dir, task, from_backend):
                seed_text = folder.name.removeprefix("seed")
                if folder.parent.name != method or not seed_text.isdigit():
                    continue
                seed = int(seed_text)
                if (seeds is None or seed in seeds) and RunDir(runs_dir, task, from_backend, method, seed).is_done():
                    found.append(folder)
    return found


def _no_sources_error(args, tasks: list[str], methods: list[str]) -> ValueError:
    searched = ", ".join(str(args.runs_dir / task / args.from_backend) for task in tasks)
    seeds = f" with seeds {','.join(map(str, args.seeds))}" if args.seeds else ""
    return ValueError(
        f"no finished runs trained on {args.from_backend!r} for task {', '.join(tasks)} and method "
        f"{', '.join(methods)}{seeds} (searched {searched}); train them first: python -m ifig_bench run "
        f"--backend {args.from_backend} --task {tasks[0] if len(tasks) == 1 else 'both'} "
        f"--method {','.join(methods)} --runs-dir {args.runs_dir}")


def run(args) -> int:
    from ifig_bench.experiment.run_dir import EVALUATION_FILE, check_writable
    from ifig_bench.experiment.transfer import trained_engine_figures, transfer_dir, transfer_one, write_image_agreement
    from ifig_bench.files import read_csv

    console = Console(soft_wrap=True)
    echo = lambda message: console.print(message, markup=False, highlight=False)  # noqa: E731
    targets = _targets(args.from_backend, args.to_backends)
    methods = args.method or available_methods()
    sources = _finished_sources(args.runs_dir, args.from_backend, args.task, methods, args.seeds)
    if not sources:
        raise _no_sources_error(args, args.task, methods)
    check_writable(args.runs_dir)
    console.print(f"[bold]ifig_bench transfer[/bold]: {len(sources)} finished runs trained on {args.from_backend}, "
                  f"evaluated on {', '.join(targets)}, in {args.runs_dir}")

    tasks = sorted({folder.parts[-4] for folder in sources}, key=args.task.index)
    agreement = {(to, task): write_image_agreement(args.runs_dir, args.from_backend, to, task, echo=echo)
                 for to in targets for task in tasks}
    rows = []
    for folder in sources:
        for to in targets:
            metrics = transfer_one(folder, to, eval_episodes=args.eval_episodes, progress=not args.no_progress,
                                   echo=echo)
            indices = [row["index"] for row in read_csv(transfer_dir(folder, to) / EVALUATION_FILE)]
            rows.append((metrics, trained_engine_figures(folder, indices)))
    console.print(_summary_table(args.from_backend, rows))
    for (to, task), figures in agreement.items():
        console.print(_agreement_line(args.from_backend, to, task, figures), highlight=False)
    console.print(f"transfer results: "
                  f"{args.runs_dir / '<task>' / args.from_backend / '<method>' / 'seed<k>' / 'transfer'}"
                  f"; pictures: {args.runs_dir / 'transfer_images'}")
    return 0


def _number(value: float, digits: int) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def _summary_table(from_backend: str, rows: list[tuple[dict, dict]]) -> Table:
    """One row per transfer: error and success on the training engine, then on the other one."""
    table = Table(title=f"A = {from_backend} (trained on), B = the engine in 'to'; same episodes",
                  caption="eps: episodes, err: error (cm), succ: success (%), faults: physics faults on B",
                  box=box.SIMPLE_HEAD,
                  pad_edge=False, collapse_padding=True)
    for column in ("method", "task", "seed", "to", "eps", "err A", "err B", "succ A", "succ B", "faults"):
        table.add_column(column, justify="left" if column in ("method", "task", "to") else "right", no_wrap=True)
    for metrics, own in rows:
        episodes = str(metrics["episodes"])
        if own["episodes"] != metrics["episodes"]:  # the run evaluated fewer: its figures cover those
            episodes += f" ({own['episodes']} on {from_backend})"
        table.add_row(metrics["method"], metrics["task"], str(metrics["seed"]), metrics["evaluated_on"], episodes,
                      _number(own["error_cm"], 2), _number(metrics["error_cm"], 2),
                      _number(own["success_rate"], 1), _number(metrics["success_rate"], 1),
                      str(metrics["physics_faults"]))
    return table


def _agreement_line(from_backend: str, to: str, task: str, figures: dict) -> str:
    gaps = ", ".join(f"{name} {_number(gap, 2)}" for name, gap in figures["centroid_gap_px"].items())
    return (f"pictures {from_backend} vs {to}, {task} ({figures['layouts']} layouts): mean centroid gap {gaps} px "
            f"(max {_number(figures['max_centroid_gap_px'], 2)}), mean |pixel difference| "
            f"{_number(figures['mean_abs_pixel_difference'], 1)} of 255")
