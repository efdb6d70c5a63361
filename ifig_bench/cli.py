"""``python -m ifig_bench <command>``: the command line.

Each command lives in ``ifig_bench/commands/<name>.py`` with ``register(subparsers)``, which
adds its parser and sets ``func`` (called with the parsed arguments, returns an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Command modules, in the order ``--help`` lists them.
COMMANDS = ("evaluate", "render", "occlusion", "speed", "run", "sweep", "transfer", "table", "plot", "export")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ifig_bench",
        description="IFIG puck arrangement across physics engines: do RL results hold when you change the engine?",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in COMMANDS:
        importlib.import_module(f"ifig_bench.commands.{name}").register(subparsers)
    return parser


def os_error_line(exc: OSError) -> str:
    """An OSError as one line that names the file: ``cannot use '/x/y.png': Permission denied``."""
    if exc.filename is None:
        return str(exc)
    paths = " -> ".join(repr(str(f)) for f in (exc.filename, exc.filename2) if f is not None)
    return f"cannot use {paths}: {exc.strerror or exc}"


def main(argv: list[str] | None = None) -> int:
    from gymnasium.error import Error as GymnasiumError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, RuntimeError, GymnasiumError) as exc:  # bad input and unavailable engines: one clear line
        parser.exit(2, f"error: {exc}\n")
    except OSError as exc:  # a file or folder that cannot be read or written: one line naming it
        parser.exit(2, f"error: {os_error_line(exc)}\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
