"""Argument helpers shared by the commands: validated choices with errors that list the allowed values."""

from __future__ import annotations

import argparse

from backends.registry import available_backends
from tasks.spec import TASKS


def _choice(kind: str, allowed: list[str], allow_all: bool):
    def parse(value: str):
        if allow_all and value == "all":
            return list(allowed)
        if value not in allowed:
            extra = ", all" if allow_all else ""
            raise argparse.ArgumentTypeError(f"unknown {kind} {value!r}; allowed: {', '.join(allowed)}{extra}")
        return [value] if allow_all else value

    parse.__name__ = kind  # argparse names the type in its messages
    return parse


def add_backend_argument(parser: argparse.ArgumentParser, allow_all: bool = False, default: str = "mujoco") -> None:
    choices = ", ".join(available_backends()) + (", all" if allow_all else "")
    parser.add_argument(
        "--backend", type=_choice("backend", available_backends(), allow_all), default=default,
        help=f"physics engine ({choices}; default {default})",
    )


def add_task_argument(parser: argparse.ArgumentParser, allow_both: bool = False, default: str = "single") -> None:
    tasks = list(TASKS)

    def parse(value: str):
        if allow_both and value == "both":
            return tasks
        if value not in tasks:
            extra = ", both" if allow_both else ""
            raise argparse.ArgumentTypeError(f"unknown task {value!r}; allowed: {', '.join(tasks)}{extra}")
        return [value] if allow_both else value

    parse.__name__ = "task"
    parser.add_argument(
        "--task", type=parse, default=default,
        help=f"task ({', '.join(tasks)}{', both' if allow_both else ''}; default {default})",
    )
