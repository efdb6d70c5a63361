"""``evaluate``: run a reference policy (a method that needs no training, from the registry) on a
task's fixed evaluation set and print its score."""

from __future__ import annotations

import json

import gymnasium as gym
from rich.console import Console
from rich.table import Table

from ifig_bench.commands.common import add_backend_argument, add_task_argument, episode_count, non_negative_int
from ifig_bench.env import ENV_ID
from ifig_bench.evaluation import evaluate
from ifig_bench.methods import METHODS

#: The registry's methods that need no training.
REFERENCE_METHODS = tuple(name for name, method in METHODS.items() if not method.trains)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help=f"score a reference policy ({', '.join(REFERENCE_METHODS)}) on the fixed evaluation set",
        description="Run a reference policy on the task's fixed evaluation set (100 layouts and instructions) "
        "and print mean final error (cm) and success rate (%).",
    )
    add_backend_argument(parser, allow_all=True)
    add_task_argument(parser, allow_both=True, default="both")
    parser.add_argument("--method", choices=REFERENCE_METHODS, default=REFERENCE_METHODS[0],
                        help=f"policy (default {REFERENCE_METHODS[0]})")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="the policy's seed, where it has one (default 0)")
    parser.add_argument("--episodes", type=episode_count, default=None,
                        help="only the first N episodes (default: all 100)")
    parser.add_argument("--json", action="store_true", help="print JSON (error_cm, success_rate, per-episode records)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    results = []
    for backend in args.backend:
        for task in args.task:
            env = gym.make(ENV_ID, task=task, backend=backend, include_image=False)
            try:
                results.append(
                    evaluate(
                        env, METHODS[args.method].make_policy(task, args.seed), task=task, backend=backend,
                        method=args.method, limit=args.episodes, progress=not args.no_progress,
                    )
                )
            finally:
                env.close()
    if args.json:
        payload = [r.to_dict() for r in results]
        print(json.dumps(payload[0] if len(payload) == 1 else payload, indent=1))
        return 0
    table = Table(title=f"{args.method} on the fixed evaluation set")
    for column in ("task", "backend", "episodes", "error (cm)", "success (%)", "physics faults"):
        table.add_column(column, justify="right" if column not in ("task", "backend") else "left")
    for r in results:
        table.add_row(r.task, r.backend, str(len(r.episodes)), f"{r.error_cm:.2f}", f"{r.success_rate:.1f}",
                      str(r.physics_faults))
    Console().print(table)
    return 0
