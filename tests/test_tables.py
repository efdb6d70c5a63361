"""``table`` and its analysis (ifig_bench.analysis.cross_engine, ifig_bench.analysis.tables) on synthetic run
directories with known numbers, written with the real writers. No engine runs: seconds."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from backends.registry import REALISATIONS
from ifig_bench.analysis import cross_engine
from ifig_bench.analysis.results import collect_runs, collect_transfers
from ifig_bench.analysis.tables import build_report, read_csv_sections, render, table_1
from ifig_bench.cli import main
from ifig_bench.experiment.fingerprint import current_fingerprint
from ifig_bench.files import atomic_write_json, read_json

#: (method, backend) -> per seed (error cm, success %); the single task, preset quick.
KNOWN = {
    ("gt-flat", "mujoco"): {0: (10.0, 10.0), 1: (11.0, 20.0), 2: (12.0, 30.0)},
    ("gt-flat", "pybullet"): {0: (11.0, 20.0), 1: (12.0, 30.0)},  # seed 2 missing
    ("gt-hier", "mujoco"): {0: (5.0, 50.0), 1: (5.2, 52.0), 2: (5.4, 54.0)},
    ("gt-hier", "pybullet"): {0: (8.0, 50.0), 1: (8.2, 52.0), 2: (8.4, 54.0)},  # error 3 cm worse
    ("ifig", "mujoco"): {0: (4.0, 20.0), 1: (4.5, 25.0), 2: (5.0, 30.0)},
    ("ifig", "pybullet"): {0: (6.0, 10.0)},  # seed 1 failed below, seed 2 missing
    ("oracle", "mujoco"): {0: (1.4, 100.0)},
    ("oracle", "pybullet"): {0: (1.5, 90.0)},  # success 10 points lower
    ("still", "mujoco"): {0: (10.9, 0.0)},
    ("still", "pybullet"): {0: (10.9, 0.0)},
    ("pixel-flat", "mujoco"): {0: (7.0, 5.0), 1: (8.0, 6.0)},  # no pybullet runs
}
TRAIN_STEPS = {"gt-flat": 1000, "gt-hier": 1200, "ifig": 1500, "pixel-flat": 900, "oracle": 0, "still": 0, "random": 0}


def write_run(runs_dir, task, backend, method, seed, error_cm=None, success_rate=None, state="done", error=None,
              preset="quick", episodes=100, train_s=None, eval_s=2.0):
    folder = runs_dir / task / backend / method / f"seed{seed}"
    atomic_write_json(folder / "config.json", {"task": task, "backend": backend, "method": method, "seed": seed,
                                               "backend_realisation": REALISATIONS[backend],
                                               "preset": {"name": preset, "eval_episodes": episodes}})
    atomic_write_json(folder / "status.json", {"state": state, "phase": None, "completed_phases": [], "error": error})
    train_s = 10.0 + seed if train_s is None else train_s
    timings = {"evaluate": {"wall_s": eval_s, "env_steps": 500, "physics_s": 1.0, "render_s": 0.0, "learning_s": 0.0}}
    if TRAIN_STEPS[method]:
        timings = {"train": {"wall_s": train_s, "env_steps": TRAIN_STEPS[method], "physics_s": 1.0, "render_s": 0.0,
                             "learning_s": 5.0}, **timings}
    else:
        train_s = 0.0
    atomic_write_json(folder / "timings.json", timings)
    if error_cm is not None:
        atomic_write_json(folder / "metrics.json", {
            "task": task, "backend": backend, "method": method, "episodes": episodes, "error_cm": error_cm,
            "success_rate": success_rate, "physics_faults": 0, "seed": seed, "preset": preset, "eval_set_size": 100,
            "train_wall_s": train_s, "total_wall_s": train_s + eval_s})
    return folder


@pytest.fixture
def runs_dir(tmp_path):
    root = tmp_path / "runs"
    for (method, backend), seeds in KNOWN.items():
        for seed, (error_cm, success_rate) in seeds.items():
            write_run(root, "single", backend, method, seed, error_cm, success_rate)
    # a failed run with stale metrics that must not be averaged
    write_run(root, "single", "pybullet", "ifig", 1, 99.0, 99.0, state="failed", error="RuntimeError: boom")
    return root


@pytest.fixture
def summary(runs_dir):
    return cross_engine.summarise(collect_runs(runs_dir))


def row(frame, **keys):
    match = frame
    for key, value in keys.items():
        match = match[match[key] == value]
    assert len(match) == 1, keys
    return match.iloc[0]


# -- summarise ---------------------------------------------------------------------------------

def test_summary_mean_and_sample_std_are_exact(summary):
    gt_flat = row(summary, backend="mujoco", method="gt-flat")
    assert gt_flat["seeds"] == [0, 1, 2] and gt_flat["n"] == 3 and gt_flat["episodes"] == [100]
    assert gt_flat["error_cm_mean"] == pytest.approx(11.0) and gt_flat["error_cm_std"] == pytest.approx(1.0)
    assert gt_flat["success_rate_mean"] == pytest.approx(20.0) and gt_flat["success_rate_std"] == pytest.approx(10.0)
    two_seeds = row(summary, backend="pybullet", method="gt-flat")
    assert two_seeds["seeds"] == [0, 1]
    assert two_seeds["error_cm_std"] == pytest.approx(math.sqrt(0.5))  # ddof=1
    one_seed = row(summary, backend="mujoco", method="oracle")
    assert one_seed["error_cm_std"] == 0.0 and one_seed["error_cm_ci"] is None


def test_failed_run_is_not_averaged(summary):
    ifig = row(summary, backend="pybullet", method="ifig")
    assert ifig["seeds"] == [0] and ifig["error_cm_mean"] == pytest.approx(6.0)


def test_bootstrap_interval_is_reproducible_and_inside_the_values(runs_dir, summary):
    again = cross_engine.summarise(collect_runs(runs_dir))
    first = row(summary, backend="mujoco", method="gt-flat")["error_cm_ci"]
    second = row(again, backend="mujoco", method="gt-flat")["error_cm_ci"]
    assert first == second
    low, high = first
    assert 10.0 <= low < 11.0 < high <= 12.0
    assert row(summary, backend="pybullet", method="gt-flat")["error_cm_ci"] is None  # 2 seeds
    assert cross_engine.bootstrap_interval([3.0, 3.0, 3.0]) == (3.0, 3.0)


def test_summarise_refuses_to_average_presets(runs_dir):
    write_run(runs_dir, "single", "mujoco", "gt-flat", 5, 1.0, 1.0, preset="smoke")
    with pytest.raises(ValueError, match="several presets"):
        cross_engine.summarise(collect_runs(runs_dir))


# -- verdict -----------------------------------------------------------------------------------

def test_verdicts_computed_by_hand(summary):
    verdicts = cross_engine.verdicts(summary)
    gt_flat = row(verdicts, method="gt-flat")
    assert gt_flat["verdict"] == "holds"
    assert gt_flat["error_cm_engine_spread"] == pytest.approx(0.5)
    pooled = math.sqrt((2 * 1.0 + 1 * 0.5) / 3)  # mujoco 3 seeds std 1, pybullet 2 seeds std sqrt(0.5)
    assert gt_flat["error_cm_seed_spread"] == pytest.approx(pooled)
    assert gt_flat["error_cm_threshold"] == pytest.approx(2 * pooled)

    gt_hier = row(verdicts, method="gt-hier")
    assert gt_hier["verdict"] == "differs"
    assert gt_hier["error_cm_engine_spread"] == pytest.approx(3.0)
    assert gt_hier["error_cm_threshold"] == pytest.approx(0.5)  # 2 x 0.2 is below the floor
    assert "error_cm" in gt_hier["reason"] and "success_rate" not in gt_hier["reason"]

    oracle = row(verdicts, method="oracle")  # reference: 1 seed is enough, seed spread 0, floor decides
    assert oracle["verdict"] == "differs" and oracle["success_rate_threshold"] == pytest.approx(5.0)
    assert "success_rate" in oracle["reason"] and "error_cm" not in oracle["reason"]
    assert row(verdicts, method="still")["verdict"] == "holds"

    ifig = row(verdicts, method="ifig")
    assert ifig["verdict"] == "n/a" and "pybullet (1 seed)" in ifig["reason"] and math.isnan(ifig["error_cm_threshold"])
    pixel = row(verdicts, method="pixel-flat")
    assert pixel["verdict"] == "n/a" and "mujoco only" in pixel["reason"]


def test_an_engine_with_one_seed_is_left_out_of_the_verdict_and_named(tmp_path):
    root = tmp_path / "runs"
    for backend, errors in (("mujoco", (10.0, 10.4, 10.2)), ("pybullet", (10.3, 10.5)), ("robosuite", (14.0,))):
        for seed, error in enumerate(errors):
            write_run(root, "single", backend, "gt-flat", seed, error, 10.0)
    verdict = row(cross_engine.verdicts(cross_engine.summarise(collect_runs(root))), method="gt-flat")
    # robosuite's 14 cm would make it differ; over MuJoCo and PyBullet it holds
    assert verdict["verdict"] == "holds" and verdict["error_cm_engine_spread"] == pytest.approx(0.2)
    assert "over mujoco, pybullet; left out: robosuite (1 seed)" in verdict["reason"]
    assert verdict["engines"] == "mujoco (3), pybullet (2), robosuite (1)"
    write_run(root, "single", "pybullet", "gt-flat", 1, None, state="running")  # PyBullet down to 1 seed
    (root / "single" / "pybullet" / "gt-flat" / "seed1" / "metrics.json").unlink()
    verdict = row(cross_engine.verdicts(cross_engine.summarise(collect_runs(root))), method="gt-flat")
    assert verdict["verdict"] == "n/a" and "too few on pybullet (1 seed), robosuite (1 seed)" in verdict["reason"]


def test_criterion_sentence_comes_from_the_constants(monkeypatch):
    assert "0.5 cm" in cross_engine.criterion_sentence()
    monkeypatch.setitem(cross_engine.VERDICT_FLOORS, "error_cm", 0.75)
    monkeypatch.setattr(cross_engine, "VERDICT_SEED_FACTOR", 3.0)
    sentence = cross_engine.criterion_sentence()
    assert "0.75 cm" in sentence and "max(3 x the seed spread" in sentence


def test_verdict_needs_the_same_episode_counts(runs_dir):
    write_run(runs_dir, "single", "pybullet", "still", 0, 10.9, 0.0, episodes=20)
    verdicts = cross_engine.verdicts(cross_engine.summarise(collect_runs(runs_dir)))
    assert row(verdicts, method="still")["verdict"] == "n/a"


# -- rank agreement ----------------------------------------------------------------------------

def ranking(errors_by_engine: dict[str, dict[str, float]]) -> pd.DataFrame:
    rows = [{"backend": engine, "task": "single", "method": method, "error_cm_mean": error,
             "success_rate_mean": 100 - error}
            for engine, errors in errors_by_engine.items() for method, error in errors.items()]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("second, tau", [
    ({"gt-flat": 1.0, "gt-hier": 2.0, "ifig": 3.0}, 1.0),
    ({"gt-flat": 3.0, "gt-hier": 2.0, "ifig": 1.0}, -1.0),
    ({"gt-flat": 1.0, "gt-hier": 3.0, "ifig": 2.0}, 1 / 3),
])
def test_kendall_tau_of_known_orderings(second, tau):
    agreement = cross_engine.rank_agreement(ranking({"mujoco": {"gt-flat": 5.0, "gt-hier": 6.0, "ifig": 7.0},
                                                     "pybullet": second}))
    for metric in ("error_cm", "success_rate"):
        result = row(agreement, metric=metric)
        assert result["tau_all"] == pytest.approx(tau) and result["n_all"] == 3


def test_kendall_tau_undefined_cases():
    one_common = cross_engine.rank_agreement(ranking({"mujoco": {"gt-flat": 5.0, "ifig": 6.0},
                                                      "pybullet": {"gt-flat": 5.0, "gt-hier": 6.0}}))
    assert (math.isnan(row(one_common, metric="error_cm")["tau_all"])
            and row(one_common, metric="error_cm")["n_all"] == 1)
    tied = cross_engine.rank_agreement(ranking({"mujoco": {"gt-flat": 5.0, "ifig": 6.0},
                                                "pybullet": {"gt-flat": 5.0, "ifig": 5.0}}))
    assert math.isnan(row(tied, metric="error_cm")["tau_all"])


def test_kendall_tau_of_trained_methods_leaves_references_out(summary):
    agreement = row(cross_engine.rank_agreement(summary), metric="error_cm")
    assert agreement["n_all"] == 5 and agreement["n_trained"] == 3  # gt-flat, gt-hier, ifig (no pixel-flat on pybullet)
    # trained errors: mujoco 11, 5.2, 4.5; pybullet 11.5, 8.2, 6.0: same order
    assert agreement["tau_trained"] == pytest.approx(1.0)


# -- timings, transfers, header ---------------------------------------------------------------

def test_timings(runs_dir):
    runs = collect_runs(runs_dir)
    per_method = cross_engine.timing_per_method(runs)
    gt_flat = row(per_method, backend="mujoco", method="gt-flat")
    assert gt_flat["train_wall_s"] == pytest.approx(11.0) and gt_flat["eval_wall_s"] == pytest.approx(2.0)
    assert gt_flat["total_wall_s"] == pytest.approx(13.0) and gt_flat["n"] == 3
    from ifig_bench.analysis.results import collect_phase_timings

    per_phase = cross_engine.timing_per_phase(collect_phase_timings(runs_dir))
    train = row(per_phase, method="gt-flat", phase="train")
    assert train["mujoco"] == pytest.approx(11.0) and train["pybullet"] == pytest.approx(10.5)
    assert list(per_phase.loc[per_phase["method"] == "gt-flat", "phase"]) == ["train", "evaluate"]


def write_transfer(runs_dir, method, source, target, seed, error_cm, success_rate, realisations=None):
    realisations = realisations or (REALISATIONS[source], REALISATIONS[target])
    atomic_write_json(runs_dir / "single" / source / method / f"seed{seed}" / "transfer" / target / "metrics.json", {
        "task": "single", "method": method, "seed": seed, "preset": "quick", "episodes": 100, "error_cm": error_cm,
        "success_rate": success_rate, "physics_faults": 0, "trained_on": source, "evaluated_on": target,
        "trained_on_realisation": realisations[0], "evaluated_on_realisation": realisations[1]})


def test_transfer_matrix(runs_dir, summary):
    write_transfer(runs_dir, "gt-flat", "mujoco", "pybullet", 0, 13.0, 5.0)
    write_transfer(runs_dir, "gt-flat", "mujoco", "pybullet", 1, 15.0, 15.0)
    matrix = cross_engine.transfer_matrix(summary, collect_transfers(runs_dir))
    assert set(matrix["method"]) == {"gt-flat"}
    across = row(matrix, trained_on="mujoco", evaluated_on="pybullet")
    assert across["source"] == "transfer" and across["n"] == 2
    assert across["error_cm"] == pytest.approx(14.0) and across["success_rate"] == pytest.approx(10.0)
    diagonal = row(matrix, trained_on="mujoco", evaluated_on="mujoco")
    assert diagonal["source"] == "run" and diagonal["error_cm"] == pytest.approx(11.0)
    assert row(matrix, trained_on="pybullet", evaluated_on="pybullet")["error_cm"] == pytest.approx(11.5)


def test_a_transfer_to_or_from_an_older_engine_realisation_is_listed_not_used(runs_dir, summary):
    write_transfer(runs_dir, "gt-flat", "mujoco", "pybullet", 0, 13.0, 5.0)
    write_transfer(runs_dir, "gt-flat", "mujoco", "pybullet", 1, 15.0, 15.0,
                   realisations=(REALISATIONS["mujoco"] - 1, REALISATIONS["pybullet"]))
    write_transfer(runs_dir, "gt-flat", "pybullet", "mujoco", 0, 12.0, 5.0,
                   realisations=(REALISATIONS["pybullet"], REALISATIONS["mujoco"] - 1))
    failed = []
    transfers = collect_transfers(runs_dir, failed=failed)
    assert transfers[["trained_on", "seed"]].values.tolist() == [["mujoco", 0]]
    assert len(failed) == 2 and all("outdated: made by realisation" in line for line in failed)
    assert "transfer of gt-flat single mujoco seed1 to pybullet outdated" in failed[0] + failed[1]


def test_header_lists_budget_missing_seeds_and_failed_runs(runs_dir):
    (report,) = build_report(runs_dir)
    header = "\n".join(report.header)
    assert "preset quick" in header and "seeds present: 0,1,2" in header and "evaluation episodes: 100" in header
    assert "gt-flat 1,000" in header and "ifig 1,500" in header and "oracle 0" in header
    assert "gt-flat single pybullet: missing seed 2 (finished: 0,1)" in header
    assert "ifig single pybullet: missing seeds 1,2 (finished: 0); seed1 failed: RuntimeError: boom" in header
    assert "pixel-flat single pybullet: missing seeds 0,1 (none finished)" in header
    assert "oracle single" not in header  # complete: 1 seed expected, 1 present


# -- rendering ---------------------------------------------------------------------------------

def test_every_format_renders(runs_dir):
    write_transfer(runs_dir, "gt-flat", "mujoco", "pybullet", 0, 13.0, 5.0)
    atomic_write_json(runs_dir / "transfer_images" / "mujoco_to_pybullet.json", {
        "from": "mujoco", "to": "pybullet", "tasks": {"single": {
            "layouts": 20, "centroid_gap_px": {"blue": 0.13, "landmark": 0.0}, "max_centroid_gap_px": 0.42,
            "mean_abs_pixel_difference": 3.25}}})
    reports = build_report(runs_dir)
    markdown = render(reports, "md")
    for method in KNOWN_METHODS:
        assert method in markdown
    assert "11.00 +- 1.00 [" in markdown and "| differs" in markdown and "Criterion:" in markdown
    assert "Transfer, single, gt-flat" in markdown and "13.00 cm / 5.0 %" in markdown
    assert "blue 0.13" in markdown and "3.25" in markdown

    sections = read_csv_sections(render(reports, "csv"))
    table = sections["Table 1 on mujoco"]
    gt_flat = table[table["method"] == "gt-flat"].iloc[0]
    assert gt_flat["error_cm_mean"] == pytest.approx(11.0) and gt_flat["seeds"] == "0;1;2"
    assert gt_flat["error_cm_ci_low"] < 11.0 < gt_flat["error_cm_ci_high"]
    verdicts = sections["Cross-engine verdict"]
    assert verdicts.set_index("method").loc["gt-hier", "verdict"] == "differs"

    latex = render(reports, "latex")
    assert "\\begin{tabular}" in latex and "$\\pm$" in latex and "gt-flat" in latex


KNOWN_METHODS = sorted({method for method, _ in KNOWN})


def test_table_1_rich_table(runs_dir):
    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(table_1(runs_dir, "mujoco", preset="quick"))
    text = console.export_text()
    assert "11.00 +- 1.00" in text and "pixel-flat" in text
    assert table_1(runs_dir, "robosuite", preset="quick") is None


# -- command line ------------------------------------------------------------------------------

def test_cli_prints_the_tables(runs_dir, capsys):
    assert main(["table", "--runs-dir", str(runs_dir), "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert "Table 1 on mujoco" in out and "Table 1 on pybullet" in out and "Cross-engine verdict" in out
    assert "Rank agreement" in out and "Wall-clock per phase" in out


def test_cli_writes_output_file(runs_dir, tmp_path):
    target = tmp_path / "out" / "table.csv"
    assert main(["table", "--runs-dir", str(runs_dir), "--format", "csv", "--output", str(target)]) == 0
    assert "Table 1 on mujoco" in read_csv_sections(target.read_text())


def test_cli_never_mixes_presets(runs_dir, capsys):
    write_run(runs_dir, "single", "mujoco", "gt-flat", 7, 1.0, 1.0, preset="smoke")
    assert main(["table", "--runs-dir", str(runs_dir)]) == 0
    out = capsys.readouterr().out
    assert "several presets present (quick, smoke)" in out and "preset smoke" in out
    assert main(["table", "--runs-dir", str(runs_dir), "--preset", "quick"]) == 0
    assert "several presets" not in capsys.readouterr().out


@pytest.mark.parametrize("arguments, message", [
    (["--format", "xml"], "'xml'"),
    (["--preset", "huge"], "'huge'"),
    (["--preset", "paper"], "no runs of preset 'paper'"),
])
def test_cli_bad_values_get_a_clear_error(runs_dir, capsys, arguments, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["table", "--runs-dir", str(runs_dir), *arguments])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err
    if "xml" in message:
        assert "md, csv, latex" in err


def test_cli_missing_or_empty_runs_dir(tmp_path, capsys):
    for folder, message in ((tmp_path / "nowhere", "does not exist"), (tmp_path, "no run directories")):
        with pytest.raises(SystemExit):
            main(["table", "--runs-dir", str(folder)])
        assert message in capsys.readouterr().err


def test_numbers_match_numpy(summary):
    """Guards the fixture itself: the summary is the numpy mean of KNOWN."""
    for (method, backend), seeds in KNOWN.items():
        errors = [error for error, _ in seeds.values()]
        assert row(summary, backend=backend, method=method)["error_cm_mean"] == pytest.approx(np.mean(errors))


def test_the_report_says_which_sweeps_made_the_runs(runs_dir):
    from ifig_bench.experiment.sweep import Grid, Outcome, SweepReport, _write_record

    grid = Grid(["mujoco", "pybullet"], ["single"], ["gt-flat"], [0], "quick", runs_dir)
    cells = grid.cells()
    report = SweepReport([Outcome(cells[0], "done", 120.0), Outcome(cells[1], "failed", 30.0, "boom"),
                          Outcome(cells[0], "skipped")], wall_s=150.0)
    _write_record(grid, report, "local", 2)
    text = render(build_report(runs_dir, "quick"), "md")
    section = text[text.index("## Sweeps that made these runs"):]
    assert "1 / 1 / 1" in section and "mujoco 2.0 min; pybullet 30 s" in section and "usable cores" in section
    sections = read_csv_sections(render(build_report(runs_dir, "quick"), "csv"))
    sweeps = sections["Sweeps that made these runs"]
    assert sweeps["wall_s_mujoco"].iloc[0] == pytest.approx(120.0) and sweeps["failed"].iloc[0] == 1
    # a record of another preset is not this report's
    _write_record(replace_preset(grid, "smoke"), report, "local", 2)
    assert len(read_csv_sections(render(build_report(runs_dir, "quick"), "csv"))["Sweeps that made these runs"]) == 1


def replace_preset(grid, preset):
    from dataclasses import replace

    return replace(grid, preset=preset)


def test_the_random_reference_row_comes_from_the_registry(tmp_path, capsys):
    # two seeds on two engines: Random depends on its seed, so it needs them for a verdict (Still does not)
    root = tmp_path / "runs"
    for backend, shift in (("mujoco", 0.0), ("pybullet", 0.2)):
        write_run(root, "single", backend, "still", 0, 10.9, 0.0)
        for seed in (0, 1):
            write_run(root, "single", backend, "random", seed, 12.0 + shift + seed, 1.0 * seed)
    assert main(["table", "--runs-dir", str(root)]) == 0
    out = capsys.readouterr().out
    table_rows = [line for line in out.splitlines() if line.startswith("| random")]
    assert any("12.50 +- 0.71" in line for line in table_rows), out  # Table 1 on mujoco: seeds 0, 1
    assert out.index("| still") < out.index("| random")  # the registry's order: after Still
    verdicts = cross_engine.verdicts(cross_engine.summarise(collect_runs(root)))
    assert row(verdicts, method="random")["verdict"] == "holds"
    unfinished = write_run(root, "single", "pybullet", "random", 1, None, state="running")  # one seed left there
    (unfinished / "metrics.json").unlink()
    verdicts = cross_engine.verdicts(cross_engine.summarise(collect_runs(root)))
    assert row(verdicts, method="random")["verdict"] == "n/a" and row(verdicts, method="still")["verdict"] == "holds"


def test_table_shows_the_controllers_alone_on_their_fixed_goals(tmp_path):
    root = tmp_path / "runs"
    for seed, (hand, puck) in enumerate([(0.5, 8.0), (0.7, 9.0)]):
        folder = write_run(root, "single", "mujoco", "gt-hier", seed, 11.0, 5.0)
        metrics = read_json(folder / "metrics.json")
        metrics["controller_evaluation"] = {
            "hand": {"goals": 15, "final_distance_cm": hand, "start_distance_cm": 8.9, "others_distance_cm": 0.0},
            "puck": {"goals": 15, "final_distance_cm": puck, "start_distance_cm": 9.0, "others_distance_cm": 1.0}}
        atomic_write_json(folder / "metrics.json", metrics)
    write_run(root, "single", "mujoco", "still", 0, 10.9, 0.0)  # no controller: no row
    sections = {s.title: s for s in build_report(root, "quick")[0].sections}
    section = sections["Controllers alone on fixed goals (final distance of the moved object to its goal)"]
    rows = section.display.set_index("goal moves")
    assert list(section.display["method"]) == ["gt-hier", "gt-hier"] and len(section.data) == 4
    assert rows.loc["hand", "mujoco"] == "0.60 +- 0.14 cm from 8.90 (2 seeds, 15 goals)"
    assert rows.loc["puck", "mujoco"] == "8.50 +- 0.71 cm from 9.00 (2 seeds, 15 goals)"
    # a report without any hierarchical run has no such section
    only_still = tmp_path / "still_only"
    write_run(only_still, "single", "mujoco", "still", 0, 10.9, 0.0)
    assert not any("Controllers" in s.title for s in build_report(only_still, "quick")[0].sections)


def test_a_run_of_an_older_engine_realisation_is_listed_and_never_averaged(runs_dir):
    """backends/registry.py REALISATIONS: a finished MuJoCo run made before the backend's current
    realisation keeps its files but is not averaged with the runs of today's engine."""
    for seed in (0, 1):  # two seeds of one method, outdated alike: named once
        folder = write_run(runs_dir, "single", "mujoco", "pixel-flat", seed, 1.0, 99.0)
        config = read_json(folder / "config.json")
        atomic_write_json(folder / "config.json", {**config, "backend_realisation": REALISATIONS["mujoco"] - 1})
    runs = collect_runs(runs_dir)
    assert set(runs.loc[runs["method"] == "pixel-flat", "state"]) == {"outdated"}
    assert "pixel-flat" not in set(cross_engine.summarise(runs)["method"])
    (report,) = build_report(runs_dir)
    header = "\n".join(report.header)
    assert (f"pixel-flat single mujoco: missing seeds 0,1 (none finished); seeds 0,1 outdated: made by realisation "
            f"{REALISATIONS['mujoco'] - 1} of the mujoco backend") in header
    assert "2 outdated" in header


def test_gaps_of_a_method_split_by_configuration_are_named_on_its_split_task_only():
    """GT Hier with two configurations on the single task (split labels there) and one on the
    multi task (its bare name): neither the bare name is missing on single nor a split label on multi."""
    rows = []
    for engine in ("mujoco", "pybullet"):
        for seed in (0, 1):
            rows.append(("multi", engine, "gt-hier", seed))
            rows.append(("single", engine, "gt-hier@9a61f0", seed))
    rows += [("single", "mujoco", "gt-hier@61309f", 0), ("single", "mujoco", "gt-hier@61309f", 1)]
    runs = pd.DataFrame(rows, columns=["task", "backend", "method", "seed"]).assign(state="done", error=None)
    gaps = cross_engine.grid_gaps(runs)
    assert gaps == ["gt-hier@61309f single pybullet: missing seeds 0,1 (none finished)"]


def test_a_superseded_configuration_is_not_missing_anywhere_and_the_current_one_is_expected():
    """GT Hier on the single task: an old configuration's runs on robosuite, the registered one's on
    MuJoCo and PyBullet. The old label is named once as superseded, never as missing; the current
    label is missing on robosuite."""
    current = current_fingerprint("gt-hier", "single", "quick")
    rows = [("single", engine, f"gt-hier@{current[:6]}", seed, current) for engine in ("mujoco", "pybullet")
            for seed in (0, 1)]
    rows += [("single", "robosuite", "gt-hier@9a61f0", seed, "9a61f0aaaaaa") for seed in (0, 1)]
    runs = pd.DataFrame(rows, columns=["task", "backend", "method", "seed", "fingerprint"]).assign(
        state="done", error=None, preset="quick")
    assert cross_engine.grid_gaps(runs) == [
        f"gt-hier@9a61f0 single: a superseded configuration (the current one is {current[:6]}), not expected; "
        f"its runs are kept on robosuite",
        f"gt-hier@{current[:6]} single robosuite: missing seeds 0,1 (none finished)"]
