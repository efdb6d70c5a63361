"""A run killed (kill -9) at a checkpoint and resumed is the run that was never stopped: for every
trained method, byte-identical evaluation.csv, learning curves (and GT Hier's controller
evaluation) to an uninterrupted run. The runs use RESUME_PRESET (tests/tiny_presets.py): smaller
than smoke, with every checkpoint that smoke's phases have that matters here.

Each method is killed once in each phase that checkpoints more than once, in order (IFIG: after
its first Skew-Fit round, then after its first meta-controller checkpoint; GT Hier: in its
controller phase, then in its high level), resumed after each kill. Pixel Flat's first
checkpoint falls mid-episode (SB3 collects 4 steps per update there), so it also proves the
mid-episode replay (ifig_bench/methods/resume.py). The other phases (IFIG's exploration and VAE)
checkpoint only at their end: a kill in them redoes them from their start. Pixel BC's cloning is
killed after its first checkpoint: resumed, it collects the same demonstrations again and goes on
from the checkpoint's actor, optimiser and generator.

Byte-identity to a clean run implies what the earlier kill tests checked (no path or episode
lost or logged twice, curves in order); this one also checks that no temporary file is left.
Environment tests of the same machinery, without training: tests/test_resume_units.py.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from tiny_presets import RESUME_PRESET, cli_command

from ifig_bench.experiment.run_dir import RunDir

REPO = Path(__file__).resolve().parents[1]
#: Phases killed in, in order, per method.
KILLS = {"gt-flat": ("train",), "pixel-flat": ("train",), "gt-hier": ("controller", "high"),
         "ifig": ("skewfit", "meta"), "pixel-flat-bc": ("clone",)}
#: Besides evaluation.csv and every curve: files that must be identical too (timings, status,
#: metrics and config hold wall-clock and command lines; probes/*.npz hold zip timestamps).
EXTRA = {"gt-hier": ("controller_evaluation.json",)}
EVAL_EPISODES = "2"


def _run(runs_dir: Path, method: str, *extra: str) -> list[str]:
    return [*cli_command(), "run", "--backend", "mujoco", "--method", method, "--task",
            "single", "--preset", RESUME_PRESET.name, "--eval-episodes", EVAL_EPISODES, "--runs-dir", str(runs_dir),
            "--no-progress", *extra]


def _compared(root: Path, method: str) -> list[str]:
    curves = sorted(str(p.relative_to(root)) for p in (root / "curves").glob("*.csv"))
    return ["evaluation.csv", *curves, *EXTRA.get(method, ())]


@pytest.mark.parametrize("method", [m if m == "gt-flat" else pytest.param(m, marks=pytest.mark.slow) for m in KILLS])
def test_resumed_at_checkpoints_equals_the_uninterrupted_run(tmp_path, method):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    done = subprocess.run(_run(whole, method), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]

    rd = RunDir(stopped, "single", "mujoco", method, 0)
    extra: tuple[str, ...] = ()
    for phase in KILLS[method]:
        proc = subprocess.Popen(_run(stopped, method, *extra), cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 600
        while not (rd.checkpoints / f"{phase}.json").exists():
            assert proc.poll() is None and time.monotonic() < deadline, f"{method} never checkpointed {phase!r}"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert phase not in rd.completed_phases(), f"the kill came after {phase!r} ended: it tests nothing there"
        extra = ("--resume",)
    resumed = subprocess.run(_run(stopped, method, "--resume"), cwd=tmp_path, env=env, capture_output=True,
                             text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "[resume]" in resumed.stdout and rd.is_done()
    assert not list(rd.root.rglob(".*")), "temporary files left behind"

    root = RunDir(whole, "single", "mujoco", method, 0).root
    names = _compared(root, method)
    assert names == _compared(rd.root, method)
    different = [name for name in names if (root / name).read_bytes() != (rd.root / name).read_bytes()]
    assert not different, f"the resumed {method} run differs from the uninterrupted one in {different}"
