"""Which finished phase of a sibling run may stand in for a run's own (experiment/shared_phases.py):
the key's logic on hand-made run folders. That a copied controller is the one the run would have
trained: tests/test_baselines.py (GT Hier + goal alone, or after GT Hier)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.runner import RunConfig
from ifig_bench.experiment.shared_phases import PHASE_KEYS_FILE, find_source, phase_key, record_phase_key
from ifig_bench.methods import get_method
from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer

QUICK = get_preset("quick")


def _config(runs: Path, method: str, seed: int = 0, preset=QUICK, backend: str = "mujoco",
            task: str = "single") -> RunConfig:
    return RunConfig(task, backend, method, seed, preset, runs)


def _finished_phase(config: RunConfig, phase: str, trainer=None, *, completed: bool = True, keyed: bool = True):
    """A run folder whose ``phase`` finished (checkpoint pointer, timing, status) as the runner leaves it."""
    rd = config.run_dir
    rd.root.mkdir(parents=True)
    (rd.root / "config.json").write_text(json.dumps({"method": config.method}))
    (rd.root / "status.json").write_text(json.dumps({"state": "running",
                                                     "completed_phases": [phase] if completed else []}))
    (rd.root / "timings.json").write_text(json.dumps({phase: {"wall_s": 12.0, "env_steps": 600}}))
    rd.checkpoints.mkdir()
    (rd.checkpoints / f"{phase}-000000600").mkdir()
    (rd.checkpoints / f"{phase}.json").write_text(json.dumps({"phase": phase, "step": 600,
                                                               "folder": f"{phase}-000000600", "extra": {}}))
    if keyed:
        record_phase_key(rd, phase, phase_key(trainer or get_method(config.method).trainer(), config, phase))
    return rd.root


def test_gt_hier_and_gt_hier_goal_share_the_controller_phase_only():
    hier, goal = get_method("gt-hier").trainer(), get_method("gt-hier-goal").trainer()
    assert hier.config.high_context != goal.config.high_context  # their high levels differ
    runs = Path("/nonexistent")
    assert phase_key(hier, _config(runs, "gt-hier"), "controller") == \
        phase_key(goal, _config(runs, "gt-hier-goal"), "controller")
    assert phase_key(hier, _config(runs, "gt-hier"), "high") is None
    # on the multi task too, where both spend the longer controller budget ("gt-hier:multi")
    multi = phase_key(hier, _config(runs, "gt-hier", task="multi"), "controller")
    assert multi == phase_key(goal, _config(runs, "gt-hier-goal", task="multi"), "controller")
    assert multi["phase_key"]["budget"]["steps"] == QUICK.budget("gt-hier", "multi").controller.steps
    assert phase_key(get_method("gt-flat").trainer(), _config(runs, "gt-flat"), "train") is None


@pytest.mark.parametrize("task", ["single", "multi"])
def test_gt_hier_relabel_shares_gt_hiers_controller_phase(task):
    runs = Path("/nonexistent")
    relabel = get_method("gt-hier-relabel").trainer()
    assert phase_key(relabel, _config(runs, "gt-hier-relabel", task=task), "controller") == \
        phase_key(get_method("gt-hier").trainer(), _config(runs, "gt-hier", task=task), "controller")


@pytest.mark.parametrize("change", [{"controller_gamma": 0.9}, {"controller_net": (128, 128)},
                                    {"learning_rate": 3e-4}, {"controller_goal_distance": 0.1}])
def test_a_controller_setting_changes_the_key(change):
    runs = Path("/nonexistent")
    base = phase_key(GTHierTrainer(), _config(runs, "gt-hier"), "controller")
    assert phase_key(GTHierTrainer(replace(GTHierConfig(), **change)), _config(runs, "gt-hier"), "controller") != base


def test_a_high_level_setting_leaves_the_key():
    runs = Path("/nonexistent")
    base = phase_key(GTHierTrainer(), _config(runs, "gt-hier"), "controller")
    other = GTHierTrainer(replace(GTHierConfig(), high_net=(64,), high_gamma=0.5, high_goal_anchor="start"))
    assert phase_key(other, _config(runs, "gt-hier"), "controller") == base


def test_the_source_is_the_finished_sibling_of_the_same_seed_engine_and_budget(tmp_path):
    source = _finished_phase(_config(tmp_path, "gt-hier"), "controller")
    _finished_phase(_config(tmp_path, "gt-hier", seed=1), "controller")
    _finished_phase(_config(tmp_path, "gt-hier", backend="pybullet"), "controller")
    wanted = _config(tmp_path, "gt-hier-goal")
    key = phase_key(get_method("gt-hier-goal").trainer(), wanted, "controller")
    assert find_source(wanted, "controller", key) == source
    # another seed or engine: none of the folders above computed it
    for other in (_config(tmp_path, "gt-hier-goal", seed=2), _config(tmp_path, "gt-hier-goal", backend="robosuite")):
        assert find_source(other, "controller", phase_key(get_method("gt-hier-goal").trainer(), other,
                                                          "controller")) is None
    # another controller budget: the stored key does not match
    budget = QUICK.budget("gt-hier-goal")
    smaller = replace(QUICK, budgets={**QUICK.budgets, "gt-hier-goal": replace(budget, controller=replace(
        budget.controller, steps=budget.controller.steps // 2))})
    halved = _config(tmp_path, "gt-hier-goal", preset=smaller)
    assert find_source(halved, "controller", phase_key(get_method("gt-hier-goal").trainer(), halved,
                                                       "controller")) is None
    assert find_source(wanted, "controller", None) is None  # a phase that is not shared


def test_an_unfinished_or_unkeyed_phase_is_no_source(tmp_path):
    wanted = _config(tmp_path, "gt-hier-goal")
    key = phase_key(get_method("gt-hier-goal").trainer(), wanted, "controller")
    unfinished = _finished_phase(_config(tmp_path, "gt-hier"), "controller", completed=False)
    assert find_source(wanted, "controller", key) is None
    # a run made before phase keys existed: nothing says what its controller was computed from
    (unfinished / "status.json").write_text(json.dumps({"completed_phases": ["controller"]}))
    (unfinished / PHASE_KEYS_FILE).unlink()
    assert find_source(wanted, "controller", key) is None
    # a half-written keys file is skipped, not an error of the run that looks
    (unfinished / PHASE_KEYS_FILE).write_text("{")
    assert find_source(wanted, "controller", key) is None


def test_a_run_is_not_its_own_source(tmp_path):
    config = _config(tmp_path, "gt-hier")
    _finished_phase(config, "controller")
    assert find_source(config, "controller", phase_key(get_method("gt-hier").trainer(), config, "controller")) is None


def test_the_runners_estimate_leaves_out_a_phase_it_will_copy(tmp_path):
    from ifig_bench.experiment.runner import estimate_run_config

    wanted = _config(tmp_path, "gt-hier-goal")
    alone = estimate_run_config(wanted)
    _finished_phase(_config(tmp_path, "gt-hier"), "controller")
    reusing = estimate_run_config(wanted)
    assert reusing.reused == ["controller"] and "controller copied from a sibling run" in reusing.note()
    assert 0 < reusing.seconds < alone.seconds and not alone.reused
    assert estimate_run_config(replace(wanted, share_phases=False)).seconds == alone.seconds


# -- a sweep starts a run that can copy a phase once its source has it (experiment/sweep.py) ----
def _cells(runs: Path, methods, seeds=(0,), tasks=("single",), backends=("mujoco",), share_phases=True):
    from ifig_bench.experiment.sweep import Grid

    return Grid(list(backends), list(tasks), list(methods), list(seeds), "quick", runs,
                share_phases=share_phases).cells()


def test_a_sweep_run_waits_for_the_earlier_run_of_its_seed_that_computes_its_controller(tmp_path):
    from ifig_bench.experiment.sweep import shared_phase_waits

    cells = _cells(tmp_path, ["gt-hier", "gt-flat", "gt-hier-goal"], seeds=(0, 1), tasks=("single", "multi"),
                   backends=("mujoco", "pybullet"))
    waits = shared_phase_waits(cells)
    by_label = {c.label(): c for c in cells}
    # exactly GT Hier + goal's runs wait, each for GT Hier's run of its own task, engine and seed
    assert sorted(c.label() for c in waits) == sorted(c.label() for c in cells if c.method == "gt-hier-goal")
    for cell, sources in waits.items():
        source = by_label[f"{cell.task}/{cell.backend}/gt-hier/seed{cell.seed}"]
        assert sources == [(source, "controller")]
    # the other order: GT Hier waits for GT Hier + goal, the earlier of the two in the grid
    reversed_waits = shared_phase_waits(_cells(tmp_path, ["gt-hier-goal", "gt-hier"]))
    assert [(c.method, [(s.method, p) for s, p in v]) for c, v in reversed_waits.items()] == \
        [("gt-hier", [("gt-hier-goal", "controller")])]


def test_a_sweep_run_waits_for_nothing_it_cannot_or_need_not_copy(tmp_path):
    from ifig_bench.experiment.sweep import shared_phase_waits

    assert shared_phase_waits(_cells(tmp_path, ["gt-hier", "gt-hier-goal"], share_phases=False)) == {}
    assert shared_phase_waits(_cells(tmp_path, ["gt-flat", "gt-flat-goal", "ifig"], seeds=(0, 1))) == {}
    # a resumed GT Hier + goal run that already finished its controller waits for nothing
    cells = _cells(tmp_path, ["gt-hier", "gt-hier-goal"])
    cells[1].run_dir.write_status(state="stopped", phase="high", completed_phases=["controller"])
    assert shared_phase_waits(cells) == {}


def test_a_waiting_run_starts_once_its_source_has_the_phase_or_has_ended(tmp_path):
    from ifig_bench.experiment.sweep import may_start, shared_phase_waits

    cells = _cells(tmp_path, ["gt-hier", "gt-hier-goal"])
    source, waiting = cells
    waits = shared_phase_waits(cells)
    assert may_start(source, waits, set(cells))
    assert not may_start(waiting, waits, set(cells))  # the source has not started
    source.run_dir.write_status(state="running", phase="controller", completed_phases=[])
    assert not may_start(waiting, waits, set(cells))  # it is training the controller
    source.run_dir.write_status(state="running", phase="high", completed_phases=["controller"])
    assert may_start(waiting, waits, set(cells))  # it has it: the waiting run will copy it
    source.run_dir.write_status(state="failed", phase="controller", completed_phases=[])
    assert may_start(waiting, waits, {waiting})  # it ended without it: the run trains its own
