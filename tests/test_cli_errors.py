"""Bad input on the command line: one line naming the bad value (and the allowed ones), exit
code 2, never a traceback, and nothing written or computed before the refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from ifig_bench.cli import main
from ifig_bench.commands import render
from tasks.spec import EVAL_SET_SIZE

REPO = Path(__file__).resolve().parents[1]
#: Finished compact runs tracked in the repository (what `table` and `export` read).
QUICK_RUNS = REPO / "docs" / "results" / "quick" / "runs"


def _error(capsys, argv) -> str:
    """The one-line error of ``main(argv)``, which must exit with code 2."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert "error:" in last
    return last


@pytest.mark.parametrize("argv, named", [
    (["render", "--out", "/proc/x.png"], "/proc/x.png"),
    (["render", "--seed", "-5", "--out", "x.png"], "'-5'"),
    (["table", "--runs-dir", str(QUICK_RUNS), "--output", "/proc/x.md"], "/proc/x.md"),
    (["export", "--runs-dir", str(QUICK_RUNS), "--to", "/proc/x"], "/proc/x"),
])
def test_unwritable_outputs_and_bad_seeds_are_one_line_errors(capsys, monkeypatch, argv, named):
    def never(*args, **kwargs):
        raise AssertionError("rendered before checking the output")

    monkeypatch.setattr(render, "render_layout", never)
    assert named in _error(capsys, argv)


def test_an_os_error_the_commands_do_not_foresee_is_one_line_naming_the_file(capsys, tmp_path):
    # the speed report reads a benchmark JSON: a folder given instead is an OSError deep inside
    assert _error(capsys, ["speed", "--json", str(tmp_path)]) == f"error: cannot use '{tmp_path}': Is a directory"


@pytest.mark.parametrize("command", ["run", "sweep", "transfer", "table", "plot", "export"])
def test_an_empty_runs_dir_is_refused_not_read_as_the_current_folder(capsys, monkeypatch, tmp_path, command):
    monkeypatch.chdir(tmp_path)
    extra = ["--to", "out"] if command == "export" else []
    assert "argument --runs-dir: expected a path, got ''" in _error(capsys, [command, "--runs-dir", "", *extra])
    assert list(tmp_path.iterdir()) == []


def test_render_into_a_missing_folder_is_refused_and_creates_nothing(capsys, tmp_path):
    out = tmp_path / "missing" / "dir" / "x.png"
    err = _error(capsys, ["render", "--out", str(out)])
    assert f"folder '{out.parent}' does not exist" in err
    assert not (tmp_path / "missing").exists()


@pytest.mark.parametrize("argv", [["evaluate", "--episodes", "100000"], ["run", "--eval-episodes", "5000"],
                                  ["sweep", "--eval-episodes", "0"], ["transfer", "--eval-episodes", "101"]])
def test_too_many_evaluation_episodes_are_refused_alike_by_every_command(capsys, argv):
    option, value = argv[1:]
    assert _error(capsys, argv).endswith(f"argument {option}: expected a number of episodes from 1 to {EVAL_SET_SIZE} "
                                         f"(the fixed evaluation set's), got '{value}'")
