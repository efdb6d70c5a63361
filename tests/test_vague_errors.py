"""Errors that name what is wrong: an empty or cut-short run file names the file and what to do,
``table`` reads around it, and a layout of the wrong type is refused as such."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import pytest

from backends.registry import REALISATIONS
from ifig_bench.cli import main
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.runner import RunConfig, run_one

REPO = Path(__file__).resolve().parents[1]
QUICK_RUNS = REPO / "docs" / "results" / "quick" / "runs"
RUN_ARGS = ["run", "--method", "still", "--task", "single", "--preset", "smoke", "--eval-episodes", "2",
            "--no-progress"]


def _cut(path: Path, how: str) -> None:
    """Leave ``path`` empty or cut off mid-way, as a crash or a full disk would."""
    text = path.read_text()
    path.write_text("" if how == "empty" else text[: len(text) // 2])


@pytest.fixture(scope="module")
def finished_still_run(tmp_path_factory) -> Path:
    """A finished smoke run of Still on MuJoCo (a few seconds): its runs directory."""
    runs = tmp_path_factory.mktemp("runs")
    preset = replace(get_preset("smoke"), eval_episodes=2)
    run_one(RunConfig("single", "mujoco", "still", 0, preset, runs), progress=False,
            echo=lambda *a: None)
    return runs


@pytest.mark.parametrize("how", ["empty", "truncated"])
@pytest.mark.parametrize("name", ["metrics.json", "config.json", "status.json"])
def test_an_unreadable_run_file_is_named_with_what_to_do(capsys, tmp_path, finished_still_run, name, how):
    runs = tmp_path / "runs"
    shutil.copytree(finished_still_run, runs)
    folder = runs / "single" / "mujoco" / "still" / "seed0"
    _cut(folder / name, how)
    with pytest.raises(SystemExit) as exit_info:
        main([*RUN_ARGS, "--runs-dir", str(runs), "--resume"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"cannot read '{folder / name}'" in err
    assert f"remove the run folder '{folder}' and run it again" in err


def _committed_runs_as_current(runs: Path) -> None:
    """Copy the committed `quick` runs (single task) to ``runs``, each stamped with its backend's
    current realisation: they are real run files to break here; whether an engine has changed
    since they were made (tests/test_registry.py, tests/test_tables.py) is not what these test."""
    shutil.copytree(QUICK_RUNS / "single", runs / "single")
    for config in runs.glob("single/*/*/seed*/config.json"):
        stored = json.loads(config.read_text())
        config.write_text(json.dumps({**stored, "backend_realisation": REALISATIONS[stored["backend"]]}))


def test_table_reports_every_readable_run_and_lists_the_unreadable_ones_as_failed(capsys, tmp_path):
    runs = tmp_path / "runs"
    _committed_runs_as_current(runs)
    broken = {"gt-flat": "metrics.json", "random": "config.json", "still": "status.json"}
    for method, name in broken.items():
        _cut(runs / "single" / "mujoco" / method / "seed0" / name, "truncated")
    assert main(["table", "--runs-dir", str(runs), "--format", "md"]) == 0
    out = capsys.readouterr().out
    for method, name in broken.items():
        folder = runs / "single" / "mujoco" / method / "seed0"
        assert f"{method} single mujoco: missing seed 0" in out
        assert f"seed0 failed: cannot read '{folder / name}'" in out
    assert "| gt-hier " in out and "| gt-flat-goal " in out  # the readable runs are all in Table 1
    assert "| random " in out  # seeds 1 and 2 are readable


@pytest.mark.parametrize("how", ["empty", "truncated"])
def test_table_lists_an_unreadable_transfer_among_the_failed_and_reports_the_rest(capsys, tmp_path, how):
    """A transfer's metrics.json cut short: table still reports every run and the readable
    transfer, and names the unreadable file among the failed."""
    runs = tmp_path / "runs"
    _committed_runs_as_current(runs)
    seed0 = runs / "single" / "mujoco" / "{}" / "seed0"
    # Still needs no training: its transfer to PyBullet is PyBullet's own run (tests/test_transfer.py)
    direct = json.loads((runs / "single" / "pybullet" / "still" / "seed0" / "metrics.json").read_text())
    keys = ("task", "method", "seed", "preset", "episodes", "error_cm", "success_rate", "physics_faults",
            "eval_set_size")
    for method in ("still", "random"):
        folder = Path(str(seed0).format(method)) / "transfer" / "pybullet"
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text(json.dumps(
            {**{k: direct[k] for k in keys}, "method": method, "trained_on": "mujoco", "evaluated_on": "pybullet",
             "trained_on_realisation": REALISATIONS["mujoco"], "evaluated_on_realisation": REALISATIONS["pybullet"],
             "wall_s": 1.0}, indent=1))
    broken = Path(str(seed0).format("random")) / "transfer" / "pybullet" / "metrics.json"
    _cut(broken, how)
    assert main(["table", "--runs-dir", str(runs), "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert "missing, failed or unfinished (not averaged)" in out
    assert (f"transfer of random single mujoco seed0 to pybullet failed: cannot read '{broken}'" in out
            and f"remove the folder '{broken.parent}' and run `transfer` again" in out)
    assert "## Transfer, single, still" in out and f"{direct['error_cm']:.2f} cm" in out
    assert "## Transfer, single, random" not in out
    assert "| gt-hier " in out and "| gt-flat " in out  # every run is still in Table 1


@pytest.mark.parametrize("layout, named", [
    ("abc", "layout 'abc' is a str; expected a dict of xy pairs"),
    (["hand", "blue", "landmark"], "layout ['hand', 'blue', 'landmark'] is a list; expected a dict"),
    ({"hand": "ab", "blue": [0.0, 0.6], "landmark": [0.1, 0.6]}, "layout['hand'] = 'ab': expected two finite"),
    ({"hand": {"x": 0}, "blue": [0.0, 0.6], "landmark": [0.1, 0.6]}, "layout['hand'] = {'x': 0}: expected two"),
])
def test_a_layout_of_the_wrong_type_is_a_clear_value_error(layout, named):
    env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=False)
    try:
        with pytest.raises(ValueError, match="^" + re.escape(named)):
            env.reset(options={"layout": layout})
    finally:
        env.close()
