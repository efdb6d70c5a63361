"""``transfer`` end to end on the real engines: a smoke run of GT Flat and Still trained on MuJoCo,
evaluated on PyBullet; the files it writes, skipping and resuming, the image agreement, and
clear errors for bad input."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import gymnasium as gym
import pytest

from backends.registry import REALISATIONS
from ifig_bench.analysis.results import collect_transfers
from ifig_bench.cli import main
from ifig_bench.env import ENV_ID
from ifig_bench.evaluation import evaluate
from ifig_bench.experiment.transfer import transfer_one
from ifig_bench.files import read_csv
from ifig_bench.methods.reference import StillPolicy

#: One pytest-xdist worker runs them all (README: --dist loadgroup), so the module's trained runs
#: and their transfer (the ``runs`` and ``first_transfer`` fixtures) are made once.
pytestmark = pytest.mark.xdist_group("transfer")

EPISODES = 2
METHODS = ("gt-flat", "still")
#: transfer/<engine>/metrics.json holds exactly these keys (the `table` command reads them).
METRIC_KEYS = {"task", "method", "seed", "preset", "episodes", "error_cm", "success_rate", "physics_faults",
               "trained_on", "evaluated_on", "trained_on_realisation", "evaluated_on_realisation", "eval_set_size",
               "wall_s"}


def _cli(argv: list[str]) -> str:
    """Run the command line in-process; returns what it printed."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    return out.getvalue()


def _transfer_args(runs: Path) -> list[str]:
    return ["transfer", "--from", "mujoco", "--to", "pybullet", "--task", "single", "--method", ",".join(METHODS),
            "--runs-dir", str(runs), "--no-progress"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """Runs directory with GT Flat and Still trained (smoke) on MuJoCo and transferred to PyBullet."""
    runs = tmp_path_factory.mktemp("transfer") / "runs"
    _cli(["run", "--backend", "mujoco", "--task", "single", "--method", ",".join(METHODS), "--preset", "smoke",
          "--runs-dir", str(runs), "--eval-episodes", str(EPISODES), "--no-progress"])
    return runs


@pytest.fixture(scope="module")
def first_transfer(runs) -> str:
    return _cli(_transfer_args(runs))


def _run_root(runs: Path, method: str) -> Path:
    return runs / "single" / "mujoco" / method / "seed0"


def _transfer_root(runs: Path, method: str) -> Path:
    return _run_root(runs, method) / "transfer" / "pybullet"


@pytest.mark.parametrize("method", METHODS)
def test_transfer_writes_metrics_timing_and_the_same_episodes(runs, first_transfer, method):
    folder = _transfer_root(runs, method)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert set(metrics) == METRIC_KEYS
    assert (metrics["task"], metrics["method"], metrics["seed"], metrics["preset"]) == ("single", method, 0, "smoke")
    assert (metrics["trained_on"], metrics["evaluated_on"]) == ("mujoco", "pybullet")
    assert (metrics["trained_on_realisation"], metrics["evaluated_on_realisation"]) == (
        REALISATIONS["mujoco"], REALISATIONS["pybullet"])
    assert metrics["episodes"] == EPISODES and metrics["eval_set_size"] == 100
    assert math.isfinite(metrics["error_cm"]) and 0 <= metrics["success_rate"] <= 100
    assert metrics["physics_faults"] == 0 and metrics["wall_s"] > 0

    source = read_csv(_run_root(runs, method) / "evaluation.csv")
    transferred = read_csv(folder / "evaluation.csv")
    assert len(transferred) == EPISODES and list(transferred[0]) == list(source[0])
    assert [(r["index"], r["instruction"]) for r in transferred] == [(r["index"], r["instruction"]) for r in source]
    assert metrics["error_cm"] == pytest.approx(sum(float(r["error_cm"]) for r in transferred) / EPISODES)

    timing = json.loads((folder / "timing.json").read_text())
    assert set(timing) == {"wall_s", "env_steps", "physics_s", "render_s", "learning_s"}
    assert timing["env_steps"] == sum(int(r["steps"]) for r in transferred) and timing["wall_s"] == metrics["wall_s"]
    # the source run itself is untouched: no figures, no second evaluation
    assert len(read_csv(_run_root(runs, method) / "evaluation.csv")) == EPISODES


def test_still_transfers_to_the_still_error_of_the_target_engine(runs, first_transfer):
    """Still's error does not depend on training, so its transfer must equal a direct PyBullet
    evaluation; it differs from MuJoCo's own in the last digits (the pucks settle differently)."""
    env = gym.make(ENV_ID, task="single", backend="pybullet", include_image=False)
    try:
        direct = evaluate(env, StillPolicy(), task="single", backend="pybullet",
                          method="still", limit=EPISODES, progress=False)
    finally:
        env.close()
    transferred = [float(r["error_cm"]) for r in read_csv(_transfer_root(runs, "still") / "evaluation.csv")]
    on_mujoco = [float(r["error_cm"]) for r in read_csv(_run_root(runs, "still") / "evaluation.csv")]
    assert transferred == pytest.approx([e.error_cm for e in direct.episodes], abs=1e-9)
    assert transferred != on_mujoco, "the transfer did not run on the target engine"


def test_summary_lists_both_engines_and_the_image_agreement(first_transfer):
    for method in METHODS:
        assert any(line.split()[:4] == [method, "single", "0", "pybullet"] for line in first_transfer.splitlines())
    assert "A = mujoco" in first_transfer and "pictures mujoco vs pybullet, single (10 layouts)" in first_transfer


def test_image_agreement_is_recorded_once_per_pair_and_task(runs, first_transfer):
    payload = json.loads((runs / "transfer_images" / "mujoco_to_pybullet.json").read_text())
    assert (payload["from"], payload["to"], list(payload["tasks"])) == ("mujoco", "pybullet", ["single"])
    figures = payload["tasks"]["single"]
    assert set(figures) == {"layouts", "centroid_gap_px", "max_centroid_gap_px", "mean_abs_pixel_difference"}
    assert figures["layouts"] == 10 and set(figures["centroid_gap_px"]) == {"blue", "landmark"}
    assert all(0 <= gap < 1.5 for gap in figures["centroid_gap_px"].values())
    assert max(figures["centroid_gap_px"].values()) <= figures["max_centroid_gap_px"] < 1.5
    assert 0 < figures["mean_abs_pixel_difference"] < 255  # the engines' pictures differ, a little


def test_second_transfer_skips_and_changes_no_file(runs, first_transfer):
    written = sorted([*(runs / "single").rglob("transfer/*/*"), *(runs / "transfer_images").iterdir()])
    before = {path: path.stat().st_mtime_ns for path in written}
    output = _cli(_transfer_args(runs))
    assert output.count("[skip]") == len(METHODS) and "[images]" not in output
    assert {path: path.stat().st_mtime_ns for path in written} == before
    assert sorted([*(runs / "single").rglob("transfer/*/*"), *(runs / "transfer_images").iterdir()]) == written


def test_results_reader_sees_the_transfers(runs, first_transfer):
    frame = collect_transfers(runs)
    assert sorted(frame["method"]) == sorted(METHODS)
    assert set(frame["trained_on"]) == {"mujoco"} and set(frame["evaluated_on"]) == {"pybullet"}


def _copy_of_run(runs: Path, method: str, tmp_path: Path) -> Path:
    """The finished run (and its transfer) copied into a runs directory of its own."""
    copy = tmp_path / "runs" / "single" / "mujoco" / method / "seed0"
    shutil.copytree(_run_root(runs, method), copy)
    return copy


def test_a_killed_transfer_resumes_episode_by_episode(runs, first_transfer, tmp_path):
    run = _copy_of_run(runs, "still", tmp_path)
    folder = run / "transfer" / "pybullet"
    lines = (folder / "evaluation.csv").read_text().splitlines(keepends=True)
    (folder / "evaluation.csv").write_text("".join(lines[:2]))  # header and the first episode: killed after it
    (folder / "metrics.json").unlink()
    messages = []
    metrics = transfer_one(run, "pybullet", progress=False, echo=messages.append)
    assert metrics["episodes"] == EPISODES and "[transfer]" in messages[0]
    assert (folder / "evaluation.csv").read_text().splitlines(keepends=True)[:2] == lines[:2]
    assert len(read_csv(folder / "evaluation.csv")) == EPISODES

    # more episodes than before: the finished ones are kept, the set is extended in order
    metrics = transfer_one(run, "pybullet", eval_episodes=3, progress=False, echo=messages.append)
    rows = read_csv(folder / "evaluation.csv")
    assert metrics["episodes"] == 3 and [int(r["index"]) for r in rows] == [0, 1, 2]
    assert (folder / "evaluation.csv").read_text().splitlines(keepends=True)[:3] == lines[:3]

    # fewer: cut to the first episode, files and metrics alike
    metrics = transfer_one(run, "pybullet", eval_episodes=1, progress=False, echo=messages.append)
    assert metrics["episodes"] == 1 and (folder / "evaluation.csv").read_text().splitlines(keepends=True) == lines[:2]
    assert metrics["error_cm"] == pytest.approx(float(read_csv(folder / "evaluation.csv")[0]["error_cm"]))


def test_an_unfinished_source_run_is_refused(runs, first_transfer, tmp_path):
    run = _copy_of_run(runs, "still", tmp_path)
    status = json.loads((run / "status.json").read_text())
    (run / "status.json").write_text(json.dumps({**status, "state": "running"}))
    with pytest.raises(ValueError, match="not a finished run"):
        transfer_one(run, "robosuite", progress=False, echo=lambda *a: None)


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_same_or_unknown_engine_is_named_with_the_allowed_ones(capsys, tmp_path):
    err = _error(capsys, ["transfer", "--from", "mujoco", "--to", "mujoco", "--runs-dir", str(tmp_path)])
    assert "--to mujoco" in err and "pybullet, robosuite, all" in err
    err = _error(capsys, ["transfer", "--from", "mujoco", "--to", "bullet", "--runs-dir", str(tmp_path)])
    assert "unknown backend 'bullet'" in err and "mujoco, pybullet, robosuite, all" in err
    err = _error(capsys, ["transfer", "--from", "havok", "--to", "pybullet", "--runs-dir", str(tmp_path)])
    assert "unknown backend 'havok'" in err and "mujoco, pybullet, robosuite" in err


def test_no_finished_source_runs_names_the_folder_and_the_run_command(capsys, runs, first_transfer):
    err = _error(capsys, ["transfer", "--from", "pybullet", "--to", "mujoco", "--task", "single",
                          "--runs-dir", str(runs)])
    assert "no finished runs trained on 'pybullet'" in err and str(runs / "single" / "pybullet") in err
    assert "python -m ifig_bench run --backend pybullet" in err
    err = _error(capsys, ["transfer", "--from", "mujoco", "--to", "pybullet", "--method", "oracle",
                          "--runs-dir", str(runs)])
    assert "method oracle" in err and str(runs / "multi" / "mujoco") in err
