"""``run`` stopped and restarted: SIGTERM stops it gracefully (message, status, lock, resumable),
and a rerun without --resume is refused from the run directory alone, before any work."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import pytest
from tiny_presets import RESUME_PRESET, cli_command

from ifig_bench.cli import main
from ifig_bench.experiment import runner
from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.run_dir import LOCK_NAME, STOPPED, RunDir
from ifig_bench.experiment.runner import RunConfig, resolved_config
from ifig_bench.methods import get_method

REPO = Path(__file__).resolve().parents[1]


def _args(runs_dir: Path, *extra: str, preset: str = "smoke") -> list[str]:
    return ["run", "--backend", "mujoco", "--method", "gt-flat", "--task", "single", "--preset", preset,
            "--eval-episodes", "2", "--runs-dir", str(runs_dir), "--no-progress", *extra]


def test_sigterm_stops_a_run_gracefully_and_leaves_it_resumable(tmp_path):
    runs_dir = tmp_path / "runs"
    rd = RunDir(runs_dir, "single", "mujoco", "gt-flat", 0)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # the real command line, with RESUME_PRESET (smaller than smoke, its train phase checkpoints twice)
    proc = subprocess.Popen([*cli_command(), *_args(runs_dir, preset=RESUME_PRESET.name)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (rd.checkpoints / "train.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "gt-flat never reached its first checkpoint"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "Traceback" not in err and "stopped (SIGTERM)" in err and "--resume" in err
    assert "[stopped] single/mujoco/gt-flat/seed0 (SIGTERM)" in out
    status = json.loads(rd.status_path.read_text())
    assert status["state"] == STOPPED and "SIGTERM" in status["error"]
    assert (rd.root / LOCK_NAME).read_text() == ""  # no holder named
    with rd.lock():  # and nobody holds it
        pass

    resumed = subprocess.run([*cli_command(), *_args(runs_dir, "--resume", preset=RESUME_PRESET.name)],
                             cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "[resume] single/mujoco/gt-flat/seed0" in resumed.stdout and rd.is_done()


def test_a_rerun_without_resume_is_refused_before_measuring_speed(capsys, monkeypatch, tmp_path):
    preset = replace(get_preset("smoke"), eval_episodes=2)
    config = RunConfig("single", "mujoco", "gt-flat", 0, preset, tmp_path)
    config.run_dir.root.mkdir(parents=True)
    (config.run_dir.config_path).write_text(json.dumps(resolved_config(config, get_method("gt-flat").trainer(), None)))
    config.run_dir.start()  # an unfinished run, as a kill leaves it

    def never(*args, **kwargs):
        raise AssertionError("measured the speed before refusing")

    monkeypatch.setattr(runner, "measure_env_rates", never)
    with pytest.raises(SystemExit) as exit_info:
        main(_args(tmp_path))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"{config.run_dir.root} holds an unfinished run" in err and "pass --resume" in err
