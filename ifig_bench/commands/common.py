"""Argument helpers shared by the commands: validated choices with errors that list the allowed values."""

from __future__ import annotations

import argparse
from pathlib import Path

from backends.registry import available_backends
from tasks.spec import TASKS


def choice(kind: str, allowed, allow_all: bool = False):
    """One of ``allowed`` (with ``allow_all``, "all" gives the whole list and one name a list of one)."""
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
        "--backend", type=choice("backend", available_backends(), allow_all), default=default,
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


def name_list(kind: str, allowed, everything: str = "all"):
    """Comma-separated names from ``allowed`` (a list, or a function returning it, for registries
    filled at import time); ``everything`` means all of them. Order kept, duplicates dropped."""

    def parse(value: str) -> list[str]:
        names_allowed = list(allowed() if callable(allowed) else allowed)
        names = names_allowed if value == everything else [v.strip() for v in value.split(",") if v.strip()]
        bad = [n for n in names if n not in names_allowed]
        if bad or not names:
            raise argparse.ArgumentTypeError(f"unknown {kind} {', '.join(map(repr, bad)) or repr(value)}; "
                                             f"allowed: {', '.join(names_allowed)}, {everything}")
        return list(dict.fromkeys(names))

    parse.__name__ = kind
    return parse


def _methods() -> list[str]:
    from ifig_bench.methods import available_methods

    return available_methods()


#: ``--method(s)``: comma-separated method names or "all".
method_list = name_list("method", _methods)


def _presets() -> list[str]:
    from ifig_bench.experiment.presets import PRESETS

    return list(PRESETS)


def preset_name(value: str) -> str:
    return choice("preset", _presets())(value)


preset_name.__name__ = "preset"


def _bounded_int(value: str, low: int, high: int | None, expected: str) -> int:
    """``value`` as an integer in [low, high] (no upper bound for None), else argparse's error
    ``expected <expected>, got '<value>'``."""
    try:
        number = int(value)
    except ValueError:
        number = None
    if number is None or number < low or (high is not None and number > high):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {value!r}")
    return number


def positive_int(value: str) -> int:
    return _bounded_int(value, 1, None, "a positive integer")


positive_int.__name__ = "positive integer"


def path_argument(value: str) -> Path:
    """A file or folder path; an empty one (which would mean the current folder) is refused."""
    if not value.strip():
        raise argparse.ArgumentTypeError(f"expected a path, got {value!r}")
    return Path(value)


path_argument.__name__ = "path"


def episode_count(value: str) -> int:
    """How many of the fixed evaluation set's first episodes to use: 1 to ``EVAL_SET_SIZE``."""
    from tasks.spec import EVAL_SET_SIZE

    return _bounded_int(value, 1, EVAL_SET_SIZE,
                        f"a number of episodes from 1 to {EVAL_SET_SIZE} (the fixed evaluation set's)")


episode_count.__name__ = "episode count"


#: How ``--seeds`` is written, for every command that takes it (run, sweep, transfer).
SEEDS_SYNTAX = "seeds: a list 0,1,2, a range 0-2, or both (0-2,5); a bare number is that one seed (3 means seed 3)"


def seed_list(value: str) -> list[int]:
    """``--seeds``: comma-separated items, each a seed ``3`` or an inclusive range ``0-2``.
    Order kept, duplicates dropped."""
    seeds = []
    try:
        for item in value.split(","):
            first, dash, last = item.strip().partition("-")
            low, high = int(first), int(last if dash else first)
            if low < 0 or high < low:
                raise ValueError(item)
            seeds.extend(range(low, high + 1))
    except ValueError:
        seeds = []
    if not seeds:
        raise argparse.ArgumentTypeError(f"bad seeds {value!r}: expected non-negative integers like 0,1,2 or a "
                                         f"range 0-2 (a bare number is that one seed)")
    return list(dict.fromkeys(seeds))


seed_list.__name__ = "seeds"


def non_negative_int(value: str) -> int:
    return _bounded_int(value, 0, None, "a non-negative integer")


non_negative_int.__name__ = "non-negative integer"


def non_negative_float(value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        number = -1.0
    if not number >= 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {value!r}")
    return number


non_negative_float.__name__ = "number"
