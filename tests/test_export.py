"""``export``: compact copies of finished runs keep what the tables and plots read and drop
checkpoints, buffers and models."""

from __future__ import annotations

import pandas as pd
import pytest

from backends.registry import REALISATIONS
from ifig_bench.analysis.cross_engine import summarise
from ifig_bench.analysis.export import export_compact
from ifig_bench.analysis.results import collect_runs
from ifig_bench.analysis.tables import build_report, render
from ifig_bench.cli import main
from ifig_bench.files import atomic_write_csv, atomic_write_json, atomic_write_text


def _run(runs_dir, task, backend, method, seed, done=True):
    folder = runs_dir / task / backend / method / f"seed{seed}"
    atomic_write_json(folder / "config.json", {"task": task, "backend": backend, "method": method, "seed": seed,
                                               "backend_realisation": REALISATIONS[backend],
                                               "preset": {"name": "quick", "eval_episodes": 100}})
    atomic_write_json(folder / "status.json", {"state": "done" if done else "running", "error": None})
    atomic_write_json(folder / "timings.json", {"train": {"wall_s": 5.0, "env_steps": 100}})
    atomic_write_csv(folder / "curves" / "gt_flat.csv", [{"env_step": 250, "episode_return": -3.0}])
    atomic_write_csv(folder / "evaluation.csv", [{"index": 0, "error_cm": 9.0, "success": 0}])
    atomic_write_text(folder / "checkpoints" / "train-000000100" / "replay_buffer.pkl", "x" * 10_000)
    atomic_write_text(folder / "controller.zip", "model")
    if done:
        atomic_write_json(folder / "metrics.json", {"task": task, "backend": backend, "method": method, "seed": seed,
                                                    "episodes": 100, "error_cm": 9.0 + seed, "success_rate": 1.0,
                                                    "physics_faults": 0, "preset": "quick", "train_wall_s": 5.0,
                                                    "total_wall_s": 6.0})
        atomic_write_json(folder / "transfer" / "pybullet" / "metrics.json", {"task": task, "method": method})
    return folder


def test_export_keeps_results_drops_checkpoints_and_is_idempotent(tmp_path, capsys):
    runs, dest = tmp_path / "runs", tmp_path / "compact"
    _run(runs, "single", "mujoco", "gt-flat", 0)
    _run(runs, "single", "mujoco", "gt-flat", 1)
    atomic_write_json(runs / "single" / "mujoco" / "gt-flat" / "seed1" / "demonstrations.json", {"episodes": 3})
    _run(runs, "single", "pybullet", "gt-flat", 0, done=False)
    atomic_write_json(runs / "transfer_images" / "mujoco_to_pybullet.json", {"from": "mujoco"})
    atomic_write_json(runs / "sweeps" / "2026-01-01T00-00-00.json", {"outcomes": []})

    counts = export_compact(runs, dest)
    assert counts["runs"] == 2 and counts["not_finished"] == 1
    copied = {p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file()}
    run0 = "single/mujoco/gt-flat/seed0/"
    assert {run0 + f for f in ("config.json", "status.json", "metrics.json", "timings.json", "evaluation.csv",
                               "curves/gt_flat.csv", "transfer/pybullet/metrics.json")} <= copied
    assert "single/mujoco/gt-flat/seed1/demonstrations.json" in copied  # GT Hier + relabel + demos' record
    assert "transfer_images/mujoco_to_pybullet.json" in copied and "sweeps/2026-01-01T00-00-00.json" in copied
    assert not any("checkpoints" in p or p.endswith(".zip") for p in copied)
    assert not any(p.startswith("single/pybullet") for p in copied)  # unfinished: left out

    # the copy reads as the original does: the same Table 1 numbers
    pd.testing.assert_frame_equal(summarise(collect_runs(dest, "quick")), summarise(collect_runs(runs, "quick")))
    assert "9.50" in render(build_report(dest, "quick"), "md")  # mean error of seeds 0 and 1

    assert export_compact(runs, dest)["files_copied"] == 0  # nothing new: nothing copied
    assert main(["export", "--runs-dir", str(runs), "--to", str(dest)]) == 0
    assert "exported 2 finished runs" in capsys.readouterr().out


def test_export_refuses_its_own_runs_dir_and_a_missing_one(tmp_path, capsys):
    with pytest.raises(ValueError, match="is the runs directory itself"):
        export_compact(tmp_path, tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["export", "--runs-dir", str(tmp_path / "nope"), "--to", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and "nope" in capsys.readouterr().err
