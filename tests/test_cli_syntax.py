"""What the command line says and means: help that names only real options, and one ``--seeds``
syntax for every command that takes it."""

from __future__ import annotations

import argparse
import re

import pytest

from ifig_bench.cli import COMMANDS, build_parser


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_names_only_options_the_command_has(command):
    sub = _subparsers()[command]
    options = {s for a in sub._actions for s in a.option_strings}
    text = re.sub(r"`[^`]*`", "", sub.format_help())  # quoted commands (`pytest --benchmark-json`) are not its own
    named = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*[a-z]", text))
    assert named <= options, f"{command} --help names options it does not have: {sorted(named - options)}"


@pytest.mark.parametrize("command", COMMANDS)
def test_help_prints_no_doubled_percent_signs(command):
    # argparse %-formats option help but not a parser's description: "%%" there is printed as is
    assert "%%" not in _subparsers()[command].format_help()


@pytest.mark.parametrize("command", ["run", "sweep", "transfer"])
@pytest.mark.parametrize("value, seeds", [("3", [3]), ("0", [0]), ("0-2", [0, 1, 2]), ("0,1,2", [0, 1, 2]),
                                          ("2,0,2", [2, 0]), ("0-1,5", [0, 1, 5])])
def test_seeds_mean_the_same_for_every_command(command, value, seeds):
    assert build_parser().parse_args([command, "--seeds", value]).seeds == seeds
    assert "a bare number is that one seed" in " ".join(_subparsers()[command].format_help().split())


@pytest.mark.parametrize("command", ["run", "sweep", "transfer"])
@pytest.mark.parametrize("value", ["", "-1", "2-0", "a", "0,,1", "1-", "0-2-4"])
def test_bad_seeds_are_refused_alike_by_every_command(capsys, command, value):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([command, "--seeds", value])
    assert exit_info.value.code == 2
    assert f"argument --seeds: bad seeds {value!r}: expected non-negative integers" in capsys.readouterr().err
