"""The runner's wall-clock estimate (ifig_bench/experiment/estimates.py) on real run folders: the
committed compact `quick` runs (docs/results/quick/runs), copied."""

import json
import shutil
from pathlib import Path

import pytest

from ifig_bench.experiment.estimates import (
    RATES_FILE,
    Rates,
    estimate_run,
    leave_one_out,
    load_rates,
    measure_rates,
)
from ifig_bench.experiment.presets import get_preset, preset_from_dict
from ifig_bench.experiment.runner import RunConfig, estimate_seconds

QUICK_RUNS = Path(__file__).parent.parent / "docs" / "results" / "quick" / "runs"
GT_FLAT = QUICK_RUNS / "single" / "mujoco" / "gt-flat" / "seed0"
GT_HIER = QUICK_RUNS / "single" / "mujoco" / "gt-hier" / "seed0"


def _copy(run: Path, runs_dir: Path, seed: int | None = None) -> Path:
    parts = run.relative_to(QUICK_RUNS).parts
    to = runs_dir.joinpath(*parts[:-1], f"seed{seed}" if seed is not None else parts[-1])
    shutil.copytree(run, to)
    return to


def _timings(run: Path) -> dict:
    return json.loads((run / "timings.json").read_text())


def test_rates_of_a_run_reproduce_its_wall_clock(tmp_path):
    for run in (GT_FLAT, GT_HIER):
        _copy(run, tmp_path)
    rates = measure_rates(tmp_path)
    train = _timings(GT_FLAT)["train"]
    learner = train["wall_s"] - train["physics_s"] - train["render_s"]
    assert rates.phase_s["gt-flat"]["train"]["unit"] == "update"
    assert rates.phase_s["gt-flat"]["train"]["seconds"] == pytest.approx(learner / 45_000)  # quick: 50k - 5k starts
    assert set(rates.phase_s["gt-hier"]) == {"controller", "high", "evaluate"}
    assert set(rates.env_step_s) == {"mujoco"} and set(rates.env_step_s["mujoco"]) == {"state"}
    for run, method in ((GT_FLAT, "gt-flat"), (GT_HIER, "gt-hier")):
        other = tmp_path / (GT_HIER if method == "gt-flat" else GT_FLAT).relative_to(QUICK_RUNS)
        one = measure_rates(tmp_path, exclude=[other])
        assert set(one.phase_s) == {method}
        preset = preset_from_dict(json.loads((run / "config.json").read_text())["preset"])
        actual = sum(t["wall_s"] for t in _timings(run).values())
        # its own rates predict a run to within its planned-vs-taken env steps (GT Hier's phases end on episodes)
        assert estimate_run(method, "mujoco", preset, one).seconds == pytest.approx(actual, rel=0.03)


def test_unfinished_runs_are_not_measured_and_later_runs_override(tmp_path):
    fast, slow = _copy(GT_FLAT, tmp_path, 0), _copy(GT_FLAT, tmp_path, 1)
    status = json.loads((slow / "status.json").read_text())
    (slow / "status.json").write_text(json.dumps({**status, "state": "running"}))
    rates = measure_rates(tmp_path)
    assert rates.phase_s["gt-flat"]["train"]["runs"] == 1
    timings = _timings(fast)
    timings["train"]["wall_s"] += 45_000 * 0.01  # 10 ms more per update
    (fast / "timings.json").write_text(json.dumps(timings))
    committed = Rates.from_dict(json.loads(RATES_FILE.read_text()))
    merged = load_rates(tmp_path)
    measured = measure_rates(tmp_path).phase_s["gt-flat"]["train"]["seconds"]
    assert merged.phase_s["gt-flat"]["train"]["seconds"] == measured != committed.phase_s["gt-flat"]["train"]["seconds"]
    assert merged.phase_s["gt-hier"] == committed.phase_s["gt-hier"]  # what the folder did not measure: kept
    assert any(str(tmp_path) in s for s in merged.sources) and any("measured_rates.json" in s for s in merged.sources)


def test_an_engine_nobody_measured_needs_env_rates(tmp_path):
    _copy(GT_FLAT, tmp_path)
    rates = measure_rates(tmp_path)
    with pytest.raises(ValueError, match="'pybullet'"):
        estimate_run("gt-flat", "pybullet", get_preset("quick"), rates)
    estimate = estimate_run("gt-flat", "pybullet", get_preset("quick"), rates, {"state": 500.0, "image": 150.0})
    assert estimate.seconds > 0 and "pybullet's env steps" in estimate.note()
    # an unmeasured phase is priced by the speed suite's update rates, and says so
    pixels = estimate_run("pixel-flat", "pybullet", get_preset("quick"), rates, {"state": 500.0, "image": 150.0})
    assert "pixel-flat's train" in pixels.note()


def test_the_runner_estimate_grows_with_the_budget(tmp_path):
    small = estimate_seconds(RunConfig("single", "mujoco", "gt-hier", 0, get_preset("smoke"), tmp_path))
    quick = estimate_seconds(RunConfig("single", "mujoco", "gt-hier", 0, get_preset("quick"), tmp_path))
    assert 0 < small < quick


def test_the_committed_table_is_made_from_the_committed_runs():
    """docs/results/quick/update.sh regenerates both; a table left behind fails here."""
    committed = json.loads(RATES_FILE.read_text())
    measured = measure_rates(QUICK_RUNS).to_dict()
    assert json.dumps(committed["phase_s"], sort_keys=True) == json.dumps(measured["phase_s"], sort_keys=True)
    assert json.dumps(committed["env_step_s"], sort_keys=True) == json.dumps(measured["env_step_s"], sort_keys=True)


def test_leave_one_out_predicts_each_run_from_the_others(tmp_path):
    for seed in (0, 1):
        _copy(GT_FLAT, tmp_path, seed)
    rows = leave_one_out(tmp_path)
    assert len(rows) == 2 and all(r["ratio"] == pytest.approx(1.0, rel=0.02) for r in rows)  # identical runs


def _a_run_with_a_copied_controller() -> Path:
    """A committed GT Hier or GT Hier + goal run whose controller phase was copied from its
    sibling of the same seed (whichever of the two trained it first)."""
    for run in sorted(QUICK_RUNS.glob("*/mujoco/gt-hier*/seed*")):
        if "reused_from" in _timings(run).get("controller", {}):
            return run
    raise AssertionError("no committed MuJoCo GT Hier run copied its controller")


def test_a_copied_phase_is_measured_for_the_method_that_copied_it(tmp_path):
    """A GT Hier run and a GT Hier + goal run of one seed share their controller
    (experiment/shared_phases.py): the copy carries the source's timing, the same computation,
    so the copying method's controller rate is the source's, not unknown."""
    run = _a_run_with_a_copied_controller()
    copied = _timings(run)["controller"]
    _copy(run, tmp_path)
    rates = measure_rates(tmp_path)
    controller = rates.phase_s[run.parts[-2]]["controller"]
    engine_s = copied.get("physics_s", 0) + copied.get("render_s", 0)
    assert controller["unit"] == "update"
    # the updates its budget on its task plans (quick: 60k steps - 2k starts; 150k - 2k on the multi task)
    updates = get_preset("quick").budget(run.parts[-2], run.parts[-4]).controller.updates()
    assert controller["seconds"] == pytest.approx((copied["wall_s"] - engine_s) / updates)
