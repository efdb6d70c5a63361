"""Sweeps end to end on the real engine: a smoke grid on the local process pool and on a local
Ray instance completes, skips finished runs on a second call, and reports an injected failure
without stopping the other runs; plus the grid and argument logic."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ifig_bench.cli import main
from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.run_dir import RunDir
from ifig_bench.experiment.sweep import Cell, Grid, default_workers, run_sweep
from ifig_bench.files import atomic_write_json, read_json

#: The injected failure: a run folder left by an earlier sweep with another preset. run_one
#: refuses to resume it (it would mix budgets), which is the failure the sweep must report.
FOREIGN_PRESET = "quick"


def _inject_incompatible_run(runs_dir: Path, task: str, backend: str, method: str, seed: int) -> RunDir:
    rd = RunDir(runs_dir, task, backend, method, seed)
    atomic_write_json(rd.config_path, {"task": task, "backend": backend, "method": method, "seed": seed,
                                       "preset": get_preset(FOREIGN_PRESET).to_dict(), "hyperparameters": {}})
    rd.write_status(state="running", phase=None, completed_phases=[], error=None)
    return rd


def _sweep_args(runs_dir: Path, *extra: str) -> list[str]:
    return ["sweep", "--backends", "mujoco", "--tasks", "single", "--preset", "smoke", "--runs-dir", str(runs_dir),
            "--eval-episodes", "2", "--no-progress", *extra]


def test_grid_is_seed_major_and_complete(tmp_path):
    grid = Grid(backends=["mujoco", "pybullet"], tasks=["single", "multi"], methods=["still", "gt-flat", "ifig"],
                seeds=[0, 1], preset="smoke", runs_dir=tmp_path)
    cells = grid.cells()
    # still does not train: one seed is all it needs (its evaluation would repeat itself)
    assert len(cells) == 2 * 2 * (2 * 2 + 1) == len(set(cells))
    assert {c.seed for c in cells if c.method == "still"} == {0}
    # every seed-0 run comes before any seed-1 run: a stopped sweep leaves comparable slices
    assert [c.seed for c in cells] == [0] * 12 + [1] * 8
    # then method-major: a method's runs on every task and engine are next to each other
    assert [c.method for c in cells[:12]] == ["still"] * 4 + ["gt-flat"] * 4 + ["ifig"] * 4
    assert all(Path(c.runs_dir).is_absolute() for c in cells)
    assert cells[0].run_dir.root == tmp_path.resolve() / "single" / "mujoco" / "still" / "seed0"


def test_cell_carries_the_eval_override_into_its_run_config(tmp_path):
    config = Cell("multi", "mujoco", "oracle", 3, "smoke", str(tmp_path), eval_episodes=5).run_config()
    assert config.preset.eval_episodes == 5 and config.preset.name == "smoke" and config.seed == 3


def test_default_workers_fit_the_machine():
    assert default_workers(1) >= 1
    assert default_workers(1000) == 1


@pytest.mark.parametrize("args, message", [
    (["--backends", "mujoco,bullet"], "unknown backend 'bullet'"),
    (["--methods", "ifig,sac"], "unknown method 'sac'"),
    (["--tasks", "triple"], "unknown task 'triple'"),
    (["--seeds", "0,-1"], "bad seeds '0,-1'"),
    (["--executor", "slurm"], "unknown executor 'slurm'; allowed: local, ray"),
])
def test_bad_arguments_name_the_value_and_the_allowed_ones(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "--runs-dir", str(tmp_path), *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_unknown_executor_in_the_api_is_refused(tmp_path):
    grid = Grid(["mujoco"], ["single"], ["still"], [0], "smoke", tmp_path)
    with pytest.raises(ValueError, match="unknown executor 'dask'; allowed: local, ray"):
        run_sweep(grid, executor="dask", progress=False, echo=lambda _: None)


def _metrics_mtimes(runs_dir: Path) -> dict[str, float]:
    return {str(p): p.stat().st_mtime_ns for p in runs_dir.glob("*/*/*/seed*/metrics.json")}


def _check_sweep_and_rerun(runs_dir: Path, capsys, executor_args: list[str], methods: str, seeds: str,
                           broken: tuple[str, int]):
    """Run the grid with one injected failure (the run ``broken`` = (method, seed)), then again:
    the shared assertions of both executors."""
    broken_dir = _inject_incompatible_run(runs_dir, "single", "mujoco", *broken)
    broken_label = f"single/mujoco/{broken[0]}/seed{broken[1]}"
    grid = Grid(["mujoco"], ["single"], methods.split(","), [int(s) for s in seeds.split(",")], "smoke", runs_dir)
    expected = {f"{c.method}/seed{c.seed}" for c in grid.cells()} - {f"{broken[0]}/seed{broken[1]}"}
    assert len(expected) >= 2

    code = main(_sweep_args(runs_dir, "--methods", methods, "--seeds", seeds, *executor_args))
    out = capsys.readouterr().out
    assert code == 1, out  # a failed run makes the sweep's exit code 1 ...
    assert "1 run(s) failed" in out and broken_label in out and "preset 'quick'" in out
    done = {f"{p.parts[-2]}/{p.parts[-1]}" for p in (runs_dir / "single" / "mujoco").glob("*/seed*")
            if RunDir(runs_dir, "single", "mujoco", p.parts[-2], int(p.name[4:])).is_done()}
    assert done == expected  # ... and every other run finished
    assert read_json(broken_dir.status_path)["state"] == "running"  # the foreign run was left as it was
    for label in expected:
        method, seed = label.split("/")
        metrics = read_json(runs_dir / "single" / "mujoco" / method / seed / "metrics.json")
        assert metrics["episodes"] == 2 and metrics["preset"] == "smoke"
    records = sorted((runs_dir / "sweeps").glob("*.json"))
    assert records, "the sweep leaves a record of itself"
    record = json.loads(records[-1].read_text())
    states = {o["label"]: o["state"] for o in record["outcomes"]}
    assert states[broken_label] == "failed" and list(states.values()).count("done") == len(expected)
    assert record["machine"]["usable_cpus"] >= 1 and record["grid"]["preset"] == "smoke"

    before = _metrics_mtimes(runs_dir)
    code = main(_sweep_args(runs_dir, "--methods", methods, "--seeds", seeds, *executor_args))
    out = capsys.readouterr().out
    assert code == 1  # the foreign folder still refuses
    assert out.count("[skipped]") == len(expected) and "1 to run" in out  # only the refused one is tried again
    assert _metrics_mtimes(runs_dir) == before  # finished runs were not touched


@pytest.mark.slow
def test_local_pool_sweep_completes_skips_and_reports_a_failure(tmp_path, capsys):
    runs_dir = tmp_path / "runs"
    _check_sweep_and_rerun(runs_dir, capsys, ["--workers", "2"], methods="still,oracle,gt-flat", seeds="0,1",
                           broken=("gt-flat", 1))
    # the trained method really trained in its worker process: curves and a checkpoint
    curve = (runs_dir / "single" / "mujoco" / "gt-flat" / "seed0" / "curves" / "gt_flat.csv").read_text().splitlines()
    assert len(curve) > 1
    log = (runs_dir / "single" / "mujoco" / "gt-flat" / "seed0" / "sweep.log").read_text()
    assert "[start] single/mujoco/gt-flat/seed0" in log and "[done]" in log


@pytest.mark.slow
def test_ray_sweep_completes_skips_and_reports_a_failure(tmp_path, capsys):
    pytest.importorskip("ray", reason="the Ray executor needs the extra: pip install -e '.[ray]'")
    _check_sweep_and_rerun(tmp_path / "runs", capsys, ["--executor", "ray", "--workers", "2"],
                           methods="still,oracle,gt-flat", seeds="0", broken=("gt-flat", 0))


def test_a_run_in_use_by_another_process_is_refused_and_freed_when_it_dies(tmp_path):
    """Two sweeps over overlapping grids must not interleave one run's checkpoints: the second is
    refused (the sweep reports it as failed, the others go on); a holder killed with kill -9
    leaves no stale lock."""
    import subprocess
    import sys

    from ifig_bench.experiment.run_dir import RunBusy

    rd = RunDir(tmp_path, "single", "mujoco", "still", 0)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                               "from ifig_bench.experiment.run_dir import RunDir\n"
                               f"with RunDir({str(tmp_path)!r}, 'single', 'mujoco', 'still', 0).lock():\n"
                               "    print('held', flush=True); time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunBusy, match=f"in use by pid {holder.pid}"):
            with rd.lock():
                pass
        outcome = run_sweep(Grid(["mujoco"], ["single"], ["still"], [0], "smoke", tmp_path, eval_episodes=1),
                            progress=False, echo=lambda _: None).outcomes[0]
        assert outcome.state == "failed" and "in use by" in outcome.error
    finally:
        holder.kill()
        holder.wait()
    with rd.lock():  # the kernel released the dead holder's lock
        pass


@pytest.mark.slow
def test_a_stopped_sweep_stops_its_runs_and_keeps_the_record_of_what_finished(tmp_path):
    """SIGTERM to a sweep: the run in flight is stopped (resumable), the finished one is kept,
    and the sweep's record lists it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    runs_dir = tmp_path / "runs"
    sweep = subprocess.Popen([sys.executable, "-m", "ifig_bench", *_sweep_args(runs_dir, "--methods", "still,gt-flat",
                                                                               "--seeds", "0", "--workers", "1")],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
    trained = RunDir(runs_dir, "single", "mujoco", "gt-flat", 0)
    deadline = time.monotonic() + 240
    while not (trained.checkpoints / "train.json").exists():  # gt-flat trains: still is done
        assert sweep.poll() is None and time.monotonic() < deadline, "gt-flat never reached its first checkpoint"
        time.sleep(0.5)
    sweep.send_signal(signal.SIGTERM)
    output, _ = sweep.communicate(timeout=60)
    assert sweep.returncode == 128 + signal.SIGTERM, output
    assert RunDir(runs_dir, "single", "mujoco", "still", 0).is_done() and not trained.is_done()
    with trained.lock():  # its process is gone: nothing holds the run any more
        pass
    record = json.loads(sorted((runs_dir / "sweeps").glob("*.json"))[-1].read_text())
    assert [(o["label"], o["state"]) for o in record["outcomes"]] == [("single/mujoco/still/seed0", "done")]


def test_dry_run_lists_the_grid_and_runs_nothing(tmp_path, capsys):
    runs_dir = tmp_path / "runs"
    unfinished = RunDir(runs_dir, "single", "mujoco", "gt-flat", 0)
    atomic_write_json(unfinished.config_path, {"preset": get_preset("smoke").to_dict()})
    unfinished.write_status(state="running", phase="train", completed_phases=[])
    assert main(_sweep_args(runs_dir, "--methods", "still,gt-flat", "--seeds", "0,1", "--dry-run")) == 0
    out = capsys.readouterr().out
    assert "3 to run" in out and "[to run] single/mujoco/still/seed0: new" in out
    assert "[to run] single/mujoco/gt-flat/seed0: running, resumes at phase 'train'" in out
    assert out.count(" in all") == 3 and "estimated: ~" in out and "measured_rates.json" in out  # estimates
    assert not (runs_dir / "single" / "mujoco" / "still").exists() and not (runs_dir / "sweeps").exists()


def test_local_sweep_trains_a_shared_controller_once(tmp_path, capsys):
    """GT Hier and GT Hier + goal of one seed in one sweep, two workers: GT Hier + goal starts only
    once GT Hier has its controller, and copies it (experiment/shared_phases.py) instead of
    training a second one beside it."""
    runs_dir = tmp_path / "runs"
    code = main(_sweep_args(runs_dir, "--methods", "gt-hier,gt-hier-goal", "--seeds", "0", "--workers", "2"))
    out = capsys.readouterr().out
    assert code == 0, out
    source, copy = (RunDir(runs_dir, "single", "mujoco", method, 0) for method in ("gt-hier", "gt-hier-goal"))
    assert source.is_done() and copy.is_done()
    assert "reused_from" not in read_json(source.timings_path)["controller"]
    assert read_json(copy.timings_path)["controller"]["reused_from"] == "single/mujoco/gt-hier/seed0"
    assert read_json(copy.metrics_path)["reused_phases"] == {"controller": "single/mujoco/gt-hier/seed0"}
    assert "[reuse]" in copy.path("sweep.log").read_text()
