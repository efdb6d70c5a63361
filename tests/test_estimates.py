"""The runner's wall-clock estimate (ifig_bench/experiment/estimates.py) on real run folders: the
committed compact `quick` runs (docs/results/quick/runs), copied."""

import json
import shutil
from pathlib import Path

import pytest

from ifig_bench.experiment import machine_speed
from ifig_bench.experiment.estimates import (
    RATES_FILE,
    Rates,
    estimate_run,
    leave_one_out,
    load_rates,
    measure_rates,
    run_phases,
)
from ifig_bench.experiment.machine_speed import REFERENCE_PROBE_S, describe_machine, probe_seconds, run_probe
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
        config = json.loads((run / "config.json").read_text())
        preset = preset_from_dict(config["preset"])
        actual = sum(t["wall_s"] for t in _timings(run).values())
        # its own rates, brought back from the reference CPU to the one it ran on (machine_speed.py),
        # predict a run to within its planned-vs-taken env steps (GT Hier's phases end on episodes)
        on_its_cpu = one.scaled(run_probe(config) / REFERENCE_PROBE_S)
        assert estimate_run(method, "mujoco", preset, on_its_cpu).seconds == pytest.approx(actual, rel=0.03)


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
    merged = load_rates(tmp_path, probe_s=REFERENCE_PROBE_S)  # on the reference CPU: nothing scaled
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


def _made_on_a_cpu(run: Path, probe_s: float) -> None:
    """Mark a copied run as made on a CPU whose probe was ``probe_s``."""
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "machine": {"cpu": "test", "probe_s": probe_s}}))


def test_rates_are_measured_on_the_reference_cpu_and_scaled_to_this_one(tmp_path):
    _copy(GT_FLAT, tmp_path / "plain")
    plain = measure_rates(tmp_path / "plain").phase_s["gt-flat"]["train"]["seconds"]
    slow = _copy(GT_FLAT, tmp_path / "slow")
    _made_on_a_cpu(slow, 2 * REFERENCE_PROBE_S)  # the same wall-clock on a CPU twice as slow
    on_reference = measure_rates(tmp_path / "slow")
    assert on_reference.phase_s["gt-flat"]["train"]["seconds"] == pytest.approx(plain / 2)
    env_plain = measure_rates(tmp_path / "plain").env_step_s["mujoco"]["state"]
    assert on_reference.env_step_s["mujoco"]["state"] == pytest.approx(env_plain / 2)

    committed = Rates.from_dict(json.loads(RATES_FILE.read_text()))
    here = load_rates(tmp_path / "slow", probe_s=3 * REFERENCE_PROBE_S)  # this CPU: 3x the reference's time
    assert here.machine_factor == pytest.approx(3)
    assert here.phase_s["gt-flat"]["train"]["seconds"] == pytest.approx(3 * plain / 2)
    assert here.phase_s["gt-hier"]["controller"]["seconds"] == pytest.approx(
        3 * committed.phase_s["gt-hier"]["controller"]["seconds"])
    assert "scaled x3.00 to this CPU" in here.sources[-1]
    preset = get_preset("quick")
    reference = load_rates(tmp_path / "slow", probe_s=REFERENCE_PROBE_S)
    assert estimate_run("gt-hier", "mujoco", preset, here).seconds == pytest.approx(
        3 * estimate_run("gt-hier", "mujoco", preset, reference).seconds)
    # a phase only the speed suite priced is scaled too
    env = {"state": 500.0, "image": 150.0}
    no_runs = Rates()
    assert "pixel-flat's train" in estimate_run("pixel-flat", "pybullet", preset, no_runs, env).note()
    updates = (estimate_run("pixel-flat", "pybullet", preset, no_runs.scaled(2.0), env).seconds
               - estimate_run("pixel-flat", "pybullet", preset, no_runs, env).seconds)
    assert updates == pytest.approx(estimate_run("pixel-flat", "pybullet", preset, no_runs, env).seconds
                                    - sum(p["env_steps"] for p in run_phases("pixel-flat", preset)) / 150.0)


def test_leave_one_out_predicts_a_run_on_its_own_cpu(tmp_path):
    _copy(GT_FLAT, tmp_path, 0)
    _made_on_a_cpu(_copy(GT_FLAT, tmp_path, 1), 2 * REFERENCE_PROBE_S)
    ratios = {Path(r["run"]).name: r["ratio"] for r in leave_one_out(tmp_path)}
    # the same wall-clock: predicted twice as long on the CPU twice as slow, half on the other
    assert ratios["seed1"] == pytest.approx(2.0, rel=0.02) and ratios["seed0"] == pytest.approx(0.5, rel=0.02)


def test_the_cpu_probe():
    import torch

    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    probe = probe_seconds(iterations=5, repeats=2)
    assert torch.equal(torch.rand(3), expected)  # torch's global random stream untouched
    assert 0 < probe < 1
    assert describe_machine(probe) == {"cpu": describe_machine(probe)["cpu"], "probe_s": probe}
    assert run_probe({}) == run_probe({"machine": None}) == REFERENCE_PROBE_S  # runs made before the probe
    assert run_probe({"machine": {"probe_s": 0.004}}) == 0.004


def test_the_probe_remembered_since_boot_is_the_fastest_reading(tmp_path):
    memory = tmp_path / "cache" / "cpu_probe.json"
    assert machine_speed.remembered_readings(memory, "boot-a cpu") == []  # no file yet
    assert machine_speed.remember_reading(0.004, memory, "boot-a cpu") == [0.004]
    assert machine_speed.remember_reading(0.002, memory, "boot-a cpu") == [0.004, 0.002]
    assert machine_speed.remember_reading(0.003, memory, "boot-a cpu") == [0.004, 0.002, 0.003]
    assert machine_speed.remembered_readings(memory, "boot-a cpu") == [0.004, 0.002, 0.003]
    # another boot (or CPU): the old readings are not this machine's any more
    assert machine_speed.remembered_readings(memory, "boot-b cpu") == []
    assert machine_speed.remember_reading(0.005, memory, "boot-b cpu") == [0.005]
    assert machine_speed.remembered_readings(memory, "boot-a cpu") == []
    # bounded, newest kept
    for i in range(machine_speed.REMEMBERED_READINGS + 5):
        readings = machine_speed.remember_reading(1e-3 * (i + 1), memory, "boot-b cpu")
    assert len(readings) == machine_speed.REMEMBERED_READINGS and readings[-1] == pytest.approx(
        1e-3 * (machine_speed.REMEMBERED_READINGS + 5))
    # a damaged file counts as no readings, and is replaced by a good one
    memory.write_text("{not json")
    assert machine_speed.remembered_readings(memory, "boot-b cpu") == []
    assert machine_speed.remember_reading(0.002, memory, "boot-b cpu") == [0.002]
    # a file that cannot be written: the reading still counts
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    assert machine_speed.remember_reading(0.002, blocked / "cpu_probe.json", "boot-b cpu") == [0.002]


def test_this_cpu_probe_takes_the_minimum_since_boot(tmp_path, monkeypatch):
    monkeypatch.setenv("IFIG_BENCH_CACHE", str(tmp_path))
    assert machine_speed.probe_memory_path() == tmp_path / "cpu_probe.json"
    readings = iter([0.0040, 0.0030, 0.0035, 0.0050, 0.0020])
    monkeypatch.setattr(machine_speed, "probe_seconds", lambda: next(readings))

    def fresh_process():
        machine_speed.this_cpu_probe.cache_clear()
        return machine_speed.this_cpu_probe()

    try:
        assert fresh_process() == 0.0030  # first on this boot: the best of FIRST_READINGS (3) readings
        assert machine_speed.remembered_readings() == [0.0030]
        assert fresh_process() == 0.0030  # a slow reading later does not make the CPU slower
        assert fresh_process() == 0.0020  # a faster one does
        assert machine_speed.remembered_readings() == [0.0030, 0.0050, 0.0020]
    finally:
        machine_speed.this_cpu_probe.cache_clear()
