"""``sweep``: the grid backends x tasks x methods x seeds on a local process pool or Ray."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table

from backends.registry import available_backends
from ifig_bench.commands.common import (
    SEEDS_SYNTAX,
    choice,
    episode_count,
    method_list,
    name_list,
    non_negative_float,
    path_argument,
    positive_int,
    preset_name,
    seed_list,
)
from ifig_bench.experiment.presets import DEFAULT_PRESET, PRESETS
from ifig_bench.experiment.sweep import EXECUTORS
from tasks.spec import TASKS


def register(subparsers) -> None:
    from ifig_bench.methods import available_methods

    parser = subparsers.add_parser(
        "sweep", help="run the grid backends x tasks x methods x seeds (local process pool or Ray)",
        description="Run every (backend, task, method, seed) of the grid. Idempotent: finished runs are skipped, "
        "unfinished ones resume; a failing run does not stop the others and is reported at the end (exit code 1). "
        "Each run's log is <run>/sweep.log; a record of the sweep goes to <runs-dir>/sweeps/.")
    parser.add_argument("--backends", type=name_list("backend", available_backends(), "all"), default=["mujoco"],
                        help=f"comma-separated engines ({', '.join(available_backends())}, all; default mujoco)")
    parser.add_argument("--methods", type=method_list, default=None,
                        help=f"comma-separated methods ({', '.join(available_methods())}, all; default all)")
    parser.add_argument("--tasks", type=name_list("task", list(TASKS), "both"), default=list(TASKS),
                        help=f"comma-separated tasks ({', '.join(TASKS)}, both; default both)")
    parser.add_argument("--seeds", type=seed_list, default=None,
                        help=f"training {SEEDS_SYNTAX} (default: the preset's number of seeds from 0)")
    parser.add_argument("--preset", type=preset_name, default=DEFAULT_PRESET,
                        help=f"experiment scale ({', '.join(PRESETS)}; default {DEFAULT_PRESET})")
    parser.add_argument("--runs-dir", type=path_argument, default=Path("runs"),
                        help="where run directories go (default runs/)")
    parser.add_argument("--executor", type=choice("executor", EXECUTORS), default="local",
                        help="local: a process per run on this machine (default); ray: one Ray task per run")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (e.g. ray://head:10001 or auto); default: start a local Ray")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="runs at a time (default: this machine's cores / --cpus-per-run)")
    parser.add_argument("--cpus-per-run", type=positive_int, default=1,
                        help="cores each run asks for (torch threads too; default 1)")
    parser.add_argument("--gpus-per-run", type=non_negative_float, default=0.0,
                        help="GPUs each Ray task asks for (default 0)")
    parser.add_argument("--eval-episodes", type=episode_count, default=None,
                        help="evaluate on the first N of the 100 fixed episodes (default: the preset's); for tests")
    parser.add_argument("--dry-run", action="store_true",
                        help="list the grid's runs and where each stands (finished, unfinished at which phase, new); "
                             "run nothing")
    parser.add_argument("--no-shared-phases", action="store_true",
                        help="train every phase, even one a finished sibling run computed identically (by default "
                             "a GT Hier + goal run copies the controller of a finished GT Hier run of its seed, and "
                             "the other way round; runs that start together each train their own)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=sweep)


def sweep(args) -> int:
    from ifig_bench.experiment.presets import get_preset
    from ifig_bench.experiment.run_dir import check_writable
    from ifig_bench.experiment.sweep import Grid, run_sweep
    from ifig_bench.methods import available_methods

    if args.address and args.executor != "ray":
        raise ValueError(f"--address {args.address!r} is for --executor ray (got --executor {args.executor})")
    console = Console(soft_wrap=True)
    seeds = args.seeds if args.seeds is not None else list(range(get_preset(args.preset).seeds))
    grid = Grid(backends=args.backends, tasks=args.tasks, methods=args.methods or available_methods(),
                seeds=seeds, preset=args.preset, runs_dir=check_writable(args.runs_dir),
                eval_episodes=args.eval_episodes, share_phases=not args.no_shared_phases)
    console.print(f"[bold]ifig_bench sweep[/bold]: {len(grid.backends)} engines x {len(grid.tasks)} tasks x "
                  f"{len(grid.methods)} methods x {len(seeds)} seeds = {len(grid.cells())} runs, preset {args.preset}, "
                  f"in {grid.runs_dir}")
    report = run_sweep(grid, executor=args.executor, workers=args.workers, address=args.address,
                       cpus_per_run=args.cpus_per_run, gpus_per_run=args.gpus_per_run, progress=not args.no_progress,
                       dry_run=args.dry_run, echo=lambda message: console.print(message, markup=False, highlight=False))
    if args.dry_run:
        return 0

    summary = Table(title=f"sweep finished in {report.wall_s / 60:.1f} min")
    for column in ("engine", "ran now", "skipped", "failed", "run time now"):
        summary.add_column(column, justify="right" if column != "engine" else "left")
    wall = report.wall_per_backend()
    for backend in grid.backends:
        counts = [sum(1 for o in report.outcomes if o.cell.backend == backend and o.state == s)
                  for s in ("done", "skipped", "failed")]
        summary.add_row(backend, *map(str, counts), f"{wall.get(backend, 0.0) / 60:.1f} min")
    console.print(summary)
    failed = report.by_state("failed")
    if failed:
        console.print(f"[bold red]{len(failed)} run(s) failed[/bold red] (the others finished; rerun the same command "
                      f"to retry them, finished runs are skipped):")
        for o in failed:
            console.print(f"  {o.cell.label()}: {o.error}", markup=False, highlight=False)
            console.print(f"    log: {o.cell.run_dir.path('sweep.log')}", markup=False, highlight=False)
        return 1
    console.print("next: python -m ifig_bench table --runs-dir " + str(args.runs_dir))
    return 0
