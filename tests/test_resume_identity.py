"""A run killed (kill -9) at a checkpoint and resumed is the run that was never stopped: for GT
Flat at the smoke preset, byte-identical evaluation.csv and learning curves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ifig_bench.experiment.run_dir import RunDir

REPO = Path(__file__).resolve().parents[1]
#: Files that must be byte-identical (timings, status and config hold wall-clock and command lines).
COMPARED = ("evaluation.csv", "curves/gt_flat.csv", "curves/gt_flat_losses.csv")


def _run(runs_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "ifig_bench", "run", "--backend", "mujoco", "--method", "gt-flat", "--task",
            "single", "--preset", "smoke", "--eval-episodes", "5", "--runs-dir", str(runs_dir), "--no-progress",
            *extra]


def test_gt_flat_resumed_at_a_checkpoint_equals_the_uninterrupted_run(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    done = subprocess.run(_run(whole), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]

    rd = RunDir(stopped, "single", "mujoco", "gt-flat", 0)
    proc = subprocess.Popen(_run(stopped), cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not (rd.checkpoints / "train.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "gt-flat never reached its first checkpoint"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not rd.is_done()
    resumed = subprocess.run(_run(stopped, "--resume"), cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "[resume]" in resumed.stdout

    root = RunDir(whole, "single", "mujoco", "gt-flat", 0).root
    different = [name for name in COMPARED if (root / name).read_bytes() != (rd.root / name).read_bytes()]
    assert not different, f"the resumed run differs from the uninterrupted one in {different}"
