"""``plot`` and ifig_bench/plots.py on synthetic run directories written with the real writers:
the curve numbers (y = -return, flat x / 10, common-grid mean and std over seeds), the Table 1
summary, what is reported missing, the PNGs the command writes and its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from backends.registry import REALISATIONS
from ifig_bench.analysis import plots
from ifig_bench.analysis.results import collect_runs
from ifig_bench.cli import main
from ifig_bench.files import atomic_write_csv, atomic_write_json

#: (curve file, x column) of each trained method, as the agents write them.
CURVES = {"pixel-flat": ("pixel_flat", "env_step"), "gt-flat": ("gt_flat", "env_step"),
          "gt-hier": ("high_level", "decision"), "ifig": ("meta", "meta_step")}


def write_run(runs_dir: Path, task: str, backend: str, method: str, seed: int, *, preset: str = "quick",
              state: str = "done", error_cm: float = 10.0, success_rate: float = 5.0, steps=(), returns=(),
              picture_colour=None, realisation=None) -> Path:
    """A run directory as the runner leaves it; ``steps``/``returns`` fill its learning curve."""
    root = runs_dir / task / backend / method / f"seed{seed}"
    atomic_write_json(root / "config.json", {"task": task, "backend": backend, "method": method, "seed": seed,
                                             "backend_realisation": realisation or REALISATIONS[backend],
                                             "preset": {"name": preset, "eval_episodes": 100}})
    atomic_write_json(root / "status.json", {"state": state})
    atomic_write_json(root / "timings.json", {})
    if state == "done":
        atomic_write_json(root / "metrics.json", {
            "task": task, "backend": backend, "method": method, "episodes": 100, "error_cm": error_cm,
            "success_rate": success_rate, "physics_faults": 0, "seed": seed, "preset": preset, "eval_set_size": 100,
            "train_wall_s": 1.0, "total_wall_s": 2.0})
    if method in CURVES and len(steps):
        name, x_column = CURVES[method]
        rows = [{x_column: step, "episode": k + 1, "episode_return": ret, "error_cm": 9.0}
                for k, (step, ret) in enumerate(zip(steps, returns))]
        atomic_write_csv(root / "curves" / f"{name}.csv", rows)
    if picture_colour is not None:
        (root / "figures").mkdir(parents=True)
        Image.new("RGB", (120, 40), picture_colour).save(root / "figures" / "imagined_goals.png")
    return root


def curve(x, y) -> pd.DataFrame:
    return pd.DataFrame({"x": np.asarray(x, float), "cumulative_distance": np.asarray(y, float)})


def test_mean_and_std_across_two_seeds_on_the_common_grid():
    first, second = curve([0, 10, 20], [1, 3, 5]), curve([0, 10, 20], [3, 5, 7])
    unsmoothed = plots.mean_std_across_seeds([first, second], window=1, points=3)
    np.testing.assert_allclose(unsmoothed["x"], [0, 10, 20])
    np.testing.assert_allclose(unsmoothed["mean"], [2, 4, 6])
    np.testing.assert_allclose(unsmoothed["std"], [2 ** 0.5] * 3)  # ddof 1
    # window 2: the first seed becomes [1, 2, 4], the second [3, 4, 6]
    smoothed = plots.mean_std_across_seeds([first, second], window=2, points=3)
    np.testing.assert_allclose(smoothed["mean"], [2, 3, 5])
    np.testing.assert_allclose(smoothed["std"], [2 ** 0.5] * 3)


def test_the_grid_spans_only_the_steps_every_seed_reached():
    # the second seed starts at 5 and runs to 25: the grid is [5, 20]; interpolated values
    # first [2, 3, 4, 5], second [3, 4, 5, 6]
    shifted = plots.mean_std_across_seeds([curve([0, 10, 20], [1, 3, 5]), curve([5, 15, 25], [3, 5, 7])],
                                          window=1, points=4)
    np.testing.assert_allclose(shifted["x"], [5, 10, 15, 20])
    np.testing.assert_allclose(shifted["mean"], [2.5, 3.5, 4.5, 5.5])
    np.testing.assert_allclose(shifted["std"], [0.5 * 2 ** 0.5] * 4)
    single = plots.mean_std_across_seeds([curve([0, 10], [4, 8])], window=1, points=3)
    np.testing.assert_allclose(single["mean"], [4, 6, 8])
    np.testing.assert_allclose(single["std"], [0, 0, 0])
    assert plots.mean_std_across_seeds([curve([0, 1], [1, 1]), curve([5, 6], [1, 1])]).empty


def test_smoothing_is_a_trailing_rolling_mean():
    np.testing.assert_allclose(plots.smooth([0, 10, 20, 30], window=3), [0, 5, 10, 20])


def test_curves_negate_the_return_and_divide_flat_steps_by_ten(tmp_path):
    flat = write_run(tmp_path, "single", "mujoco", "gt-flat", 0, steps=[250, 500], returns=[-20.0, -30.5])
    pixel = write_run(tmp_path, "single", "mujoco", "pixel-flat", 0, steps=[100, 350], returns=[-1.0, -2.0])
    hier = write_run(tmp_path, "single", "mujoco", "gt-hier", 0, steps=[10, 20], returns=[-40.0, -35.0])
    ifig = write_run(tmp_path, "single", "mujoco", "ifig", 0, steps=[10, 20], returns=[-25.0, -5.0])
    for path, method, x, y in [(flat, "gt-flat", [25, 50], [20, 30.5]), (pixel, "pixel-flat", [10, 35], [1, 2]),
                               (hier, "gt-hier", [10, 20], [40, 35]), (ifig, "ifig", [10, 20], [25, 5])]:
        loaded = plots.learning_curve(path, method)
        np.testing.assert_allclose(loaded["x"], x)
        np.testing.assert_allclose(loaded["cumulative_distance"], y)
    assert plots.learning_curve(tmp_path / "nowhere", "ifig").empty


def test_gathered_curves_average_seeds_and_note_unfinished_and_empty_runs(tmp_path):
    write_run(tmp_path, "single", "mujoco", "gt-hier", 0, steps=[10, 20], returns=[-10.0, -20.0])
    write_run(tmp_path, "single", "mujoco", "gt-hier", 1, steps=[10, 20], returns=[-30.0, -40.0])
    write_run(tmp_path, "single", "pybullet", "ifig", 0, state="running", steps=[10, 20, 30], returns=[-1.0] * 3)
    write_run(tmp_path, "single", "pybullet", "gt-flat", 0, state="running")
    write_run(tmp_path, "single", "mujoco", "still", 0)
    lines, notes = plots.gather_learning_curves(collect_runs(tmp_path))
    by_key = {(line.backend, line.method): line for line in lines}
    assert set(by_key) == {("mujoco", "gt-hier"), ("pybullet", "ifig")}
    hier = by_key[("mujoco", "gt-hier")]
    assert hier.seeds == [0, 1] and hier.unfinished_seeds == []
    # window 10 over 2 episodes: [10, 15] and [30, 35]; at x = 10 mean 20, std 10 * sqrt 2 (ddof 1)
    assert hier.summary["mean"].iloc[0] == pytest.approx(20.0)
    assert hier.summary["std"].iloc[0] == pytest.approx(10.0 * 2 ** 0.5)
    assert hier.summary["mean"].iloc[-1] == pytest.approx(25.0)
    assert by_key[("pybullet", "ifig")].unfinished_seeds == [0]
    assert "unfinished" in by_key[("pybullet", "ifig")].label
    assert any("pybullet/ifig/seed0: running" in n for n in notes)
    assert any("pybullet/gt-flat/seed0: no learning curve" in n for n in notes)


def test_a_run_of_an_older_engine_realisation_is_not_drawn(tmp_path):
    write_run(tmp_path, "single", "mujoco", "gt-hier", 0, steps=[10, 20], returns=[-10.0, -20.0])
    write_run(tmp_path, "single", "mujoco", "gt-hier", 1, steps=[10, 20], returns=[-90.0, -90.0],
              realisation=REALISATIONS["mujoco"] - 1)
    lines, notes = plots.gather_learning_curves(collect_runs(tmp_path))
    (hier,) = lines
    assert hier.seeds == [0] and hier.summary["mean"].iloc[0] == pytest.approx(10.0)
    assert any("mujoco/gt-hier/seed1: outdated, not drawn (made by realisation" in n for n in notes)


def test_table1_summary_uses_finished_runs_only(tmp_path):
    write_run(tmp_path, "multi", "mujoco", "oracle", 0, error_cm=1.0, success_rate=100.0)
    write_run(tmp_path, "multi", "mujoco", "oracle", 1, error_cm=3.0, success_rate=90.0)
    write_run(tmp_path, "multi", "mujoco", "oracle", 2, state="running")
    write_run(tmp_path, "multi", "robosuite", "still", 0, error_cm=6.5, success_rate=0.0)
    summary = plots.table1_summary(collect_runs(tmp_path)).set_index(["backend", "method"])
    oracle = summary.loc[("mujoco", "oracle")]
    assert oracle["seeds"] == 2
    assert oracle["error_cm_mean"] == pytest.approx(2.0) and oracle["error_cm_std"] == pytest.approx(2 ** 0.5)
    assert (oracle["success_rate_mean"] == pytest.approx(95.0)
            and oracle["success_rate_std"] == pytest.approx(5.0 * 2 ** 0.5))
    assert summary.loc[("robosuite", "still"), "error_cm_mean"] == pytest.approx(6.5)
    assert len(summary) == 2


def test_missing_seeds_methods_and_engines_are_listed(tmp_path):
    for seed in (0, 2):
        write_run(tmp_path, "single", "mujoco", "gt-flat", seed, steps=[250], returns=[-1.0])
    write_run(tmp_path, "single", "pybullet", "ifig", 0, state="failed")
    runs = collect_runs(tmp_path)
    seeds = plots.expected_seeds(runs, "quick")
    assert seeds == [0, 1, 2]
    lines = {line.split(":")[0]: line for line in plots.missing_runs(runs, "single", seeds)}
    assert "gt-flat seed1" in lines["single/mujoco"] and "gt-flat seed0" not in lines["single/mujoco"]
    assert "ifig seed0" in lines["single/mujoco"] and "oracle seed2" in lines["single/mujoco"]
    assert "unfinished: ifig seed0 (failed)" in lines["single/pybullet"]
    assert lines["single/robosuite"] == "single/robosuite: no runs"


def full_runs_dir(runs_dir: Path) -> Path:
    """Two engines, two seeds on MuJoCo, IFIG pictures on both engines for the single task."""
    for backend, colour in (("mujoco", "red"), ("pybullet", "blue")):
        for seed in ((0, 1) if backend == "mujoco" else (0,)):
            for method in ("gt-flat", "gt-hier", "ifig"):
                steps = np.arange(1, 31) * (250 if method == "gt-flat" else 10)
                write_run(runs_dir, "single", backend, method, seed, steps=steps,
                          returns=-np.linspace(50, 30 + seed, 30),
                          picture_colour=colour if method == "ifig" else None)
            for method in ("oracle", "still"):
                write_run(runs_dir, "single", backend, method, seed, error_cm=1.0 + seed, success_rate=100.0 - seed)
    write_run(runs_dir, "multi", "mujoco", "still", 0)
    return runs_dir


def test_the_command_writes_every_figure_and_lists_what_is_missing(tmp_path, capsys):
    runs_dir, output = full_runs_dir(tmp_path / "runs"), tmp_path / "figs"
    assert main(["plot", "--runs-dir", str(runs_dir), "--output", str(output)]) == 0
    printed = capsys.readouterr().out
    expected = ["learning_curves_single.png", "table1_bars_single.png", "imagined_goals_single.png",
                "learning_curves_multi.png", "table1_bars_multi.png"]
    assert sorted(p.name for p in output.iterdir()) == sorted(expected)
    for name in expected:
        assert str(output / name) in printed
        assert (output / name).stat().st_size > 0
        with Image.open(output / name) as image:
            image.verify()
            assert image.format == "PNG" and image.width > 300 and image.height > 200
    assert "single/pybullet: no pixel-flat seed0, pixel-flat seed1" in printed
    assert "single/robosuite: no runs" in printed
    assert "multi: no IFIG run has figures/imagined_goals.png" in printed


def test_the_imagined_goals_figure_shows_each_engines_picture(tmp_path):
    runs_dir = full_runs_dir(tmp_path / "runs")
    report = plots.plot_runs(runs_dir, tmp_path / "figs", tasks=["single"])
    with Image.open(tmp_path / "figs" / "imagined_goals_single.png") as image:
        pixels = np.asarray(image.convert("RGB")).reshape(-1, 3)
    assert ((pixels == [255, 0, 0]).all(axis=1)).sum() > 1000  # mujoco's red picture
    assert ((pixels == [0, 0, 255]).all(axis=1)).sum() > 1000  # pybullet's blue one
    assert len(report.written) == 3


def test_the_default_output_is_the_runs_dir_figures_folder_and_task_filters(tmp_path):
    runs_dir = full_runs_dir(tmp_path / "runs")
    assert main(["plot", "--runs-dir", str(runs_dir), "--task", "multi", "--preset", "quick"]) == 0
    assert sorted(p.name for p in (runs_dir / "figures").iterdir()) == ["learning_curves_multi.png",
                                                                       "table1_bars_multi.png"]


def run_failing(capsys, *args: str) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(["plot", *args])
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_bad_task_and_preset_name_the_bad_value(tmp_path, capsys):
    runs_dir = full_runs_dir(tmp_path / "runs")
    assert "'triple'" in run_failing(capsys, "--runs-dir", str(runs_dir), "--task", "triple")
    error = run_failing(capsys, "--runs-dir", str(runs_dir), "--preset", "paper")
    assert "'paper'" in error and "quick" in error


def test_several_presets_need_a_choice_and_are_never_mixed(tmp_path, capsys):
    runs_dir = full_runs_dir(tmp_path / "runs")
    write_run(runs_dir, "single", "mujoco", "gt-flat", 5, preset="smoke", steps=[250], returns=[-1.0])
    error = run_failing(capsys, "--runs-dir", str(runs_dir))
    assert "smoke" in error and "quick" in error and "--preset" in error
    assert main(["plot", "--runs-dir", str(runs_dir), "--preset", "smoke", "--task", "single"]) == 0
    assert "single/mujoco: no pixel-flat seed0" in capsys.readouterr().out  # smoke: seeds 0..5, quick's ignored


def test_a_missing_or_empty_runs_dir_is_named(tmp_path, capsys):
    assert str(tmp_path / "absent") in run_failing(capsys, "--runs-dir", str(tmp_path / "absent"))
    (tmp_path / "empty").mkdir()
    error = run_failing(capsys, "--runs-dir", str(tmp_path / "empty"))
    assert str(tmp_path / "empty") in error and "no run directories" in error


def test_the_random_reference_row_is_plotted_from_the_registry(tmp_path, capsys):
    for seed in (0, 1):
        write_run(tmp_path, "multi", "mujoco", "random", seed, error_cm=7.0 + seed, success_rate=2.0 * seed)
    write_run(tmp_path, "multi", "mujoco", "still", 0, error_cm=6.7, success_rate=0.0)
    write_run(tmp_path, "multi", "pybullet", "still", 0, error_cm=6.7, success_rate=0.0)
    runs = collect_runs(tmp_path)
    assert plots.method_order(runs["method"]) == ["still", "random"]
    summary = plots.table1_summary(runs).set_index(["backend", "method"])
    assert summary.loc[("mujoco", "random"), "error_cm_mean"] == pytest.approx(7.5) and summary.loc[
        ("mujoco", "random"), "seeds"] == 2
    lines = {line.split(":")[0]: line for line in plots.missing_runs(runs, "multi", [0, 1])}
    assert ("random" not in lines["multi/mujoco"]
            and "still seed1, random seed0, random seed1" in lines["multi/pybullet"])
    assert main(["plot", "--runs-dir", str(tmp_path), "--output", str(tmp_path / "figs"), "--task", "multi"]) == 0
    assert "random seed0, random seed1" in capsys.readouterr().out
    assert (tmp_path / "figs" / "table1_bars_multi.png").stat().st_size > 0
    # Random has no learning curve: it trains nothing
    lines, _ = plots.gather_learning_curves(runs)
    assert lines == []
