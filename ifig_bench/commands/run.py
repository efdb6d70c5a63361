"""``run``: train, time and evaluate methods on one backend; print the paper's Table 1 for it."""

from __future__ import annotations

import sys
from pathlib import Path

from rich.console import Console

from ifig_bench.commands.common import (
    SEEDS_SYNTAX,
    add_backend_argument,
    add_task_argument,
    episode_count,
    method_list,
    path_argument,
    preset_name,
    seed_list,
)
from ifig_bench.experiment.presets import DEFAULT_PRESET, PRESETS
from ifig_bench.methods import available_methods


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run",
        help="train and evaluate methods (IFIG, oracle, still, ...) on one backend; print Table 1",
        description="Train, time and evaluate each method on each task and seed, writing "
        "runs/<task>/<backend>/<method>/seed<k>/ (config, curves, checkpoints, evaluation, timings, pictures), "
        "then print the paper's Table 1 for the backend. Presets: smoke (the whole pipeline in minutes, "
        "numbers mean nothing), quick (default; tens of minutes per method on 2 cores), paper (the paper's scale).",
    )
    add_backend_argument(parser)
    add_task_argument(parser, allow_both=True, default="both")
    parser.add_argument("--method", type=method_list, default=None,
                        help=f"comma-separated methods ({', '.join(available_methods())}, all; default all)")
    parser.add_argument("--preset", type=preset_name, default=DEFAULT_PRESET,
                        help=f"experiment scale ({', '.join(PRESETS)}; default {DEFAULT_PRESET})")
    parser.add_argument("--seeds", type=seed_list, default=None,
                        help=f"training {SEEDS_SYNTAX} (default: the preset's number of seeds from 0: "
                             f"0 for smoke and quick, 0-2 for paper)")
    parser.add_argument("--runs-dir", type=path_argument, default=Path("runs"),
                        help="where run directories go (default runs/)")
    parser.add_argument("--resume", action="store_true",
                        help="continue unfinished runs from their last checkpoint (finished runs are always skipped)")
    parser.add_argument("--eval-episodes", type=episode_count, default=None,
                        help="evaluate on the first N of the 100 fixed episodes (default: the preset's); for tests")
    parser.add_argument("--no-shared-phases", action="store_true",
                        help="train every phase, even one a finished sibling run computed identically (by "
                             "default GT Hier and GT Hier + goal of one seed train their controller once)")
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")
    parser.set_defaults(func=run)


def run(args) -> int:
    """SIGTERM or Ctrl-C stop it gracefully: the run in progress is marked stopped (resumable),
    its lock released, and the exit code is 143 (130 for Ctrl-C) with a line saying so."""
    from ifig_bench.experiment.sweep import sigterm_as_exit

    try:
        with sigterm_as_exit():
            return _run(args)
    except (KeyboardInterrupt, SystemExit) as exc:
        code = exc.code if isinstance(exc, SystemExit) and isinstance(exc.code, int) else 130
        how = "SIGTERM" if code == 143 else "Ctrl-C" if code == 130 else f"exit {code}"
        print(f"stopped ({how}): finished runs are kept; rerun the same command with --resume to continue "
              f"the unfinished ones from their last checkpoint", file=sys.stderr)
        return code


def _run(args) -> int:
    from dataclasses import replace

    from ifig_bench.analysis.tables import table_1
    from ifig_bench.experiment.estimates import format_duration, load_rates
    from ifig_bench.experiment.presets import get_preset
    from ifig_bench.experiment.run_dir import check_writable
    from ifig_bench.experiment.runner import RunConfig, check_startable, estimate_run_config, measure_env_rates, run_one

    console = Console(soft_wrap=True)
    preset = get_preset(args.preset)
    if args.eval_episodes is not None:  # 1 to EVAL_SET_SIZE (common.episode_count)
        preset = replace(preset, eval_episodes=args.eval_episodes)
    runs_dir = check_writable(args.runs_dir)
    methods = args.method or available_methods()
    seeds = args.seeds if args.seeds is not None else list(range(preset.seeds))
    configs = [RunConfig(task, args.backend, method, seed, preset, runs_dir, share_phases=not args.no_shared_phases)
               for method in methods for task in args.task for seed in seeds]
    for config in configs:  # refusals first, before the speed measurement and the first run
        check_startable(config, args.resume)
    pending = [c for c in configs if not c.run_dir.is_done()]

    rates = measure_env_rates(args.task[0], args.backend) if pending else {}
    measured = load_rates(runs_dir)
    estimates = {c: estimate_run_config(c, rates, measured) for c in pending}
    console.print(f"[bold]ifig_bench run[/bold]: backend {args.backend}, preset {preset.name}, "
                  f"{len(configs)} runs ({len(configs) - len(pending)} already finished) in {runs_dir}")
    if rates:
        console.print(f"  measured here: {rates['image']:.0f} env steps/s with the image, {rates['state']:.0f} without")
    for c in configs:
        estimate = estimates.get(c)
        note = "finished, skipped" if estimate is None else f"~{format_duration(estimate.seconds)}{estimate.note()}"
        console.print(f"  {c.label():40s} {note}")
    if pending:
        console.print(f"  estimated total: ~{format_duration(sum(e.seconds for e in estimates.values()))} "
                      f"(from {'; '.join(measured.sources) or 'the speed suite'}; runs of one configuration "
                      f"spread by 15-45 % on this shared 2-core machine)")

    for config in configs:
        run_one(config, resume=args.resume, progress=not args.no_progress,
                echo=lambda message: console.print(message, markup=False, highlight=False))

    table = table_1(runs_dir, args.backend, methods=methods, preset=preset.name)
    if table is not None:
        console.print(table)
    console.print(f"run directories: {runs_dir / '<task>' / args.backend / '<method>' / 'seed<k>'}")
    return 0
