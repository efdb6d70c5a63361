"""What a method learnt: per-family scores, and configuration fingerprints that keep runs of
different settings apart in ``table``. Pure logic and synthetic run directories: seconds."""

from __future__ import annotations

import pytest

from backends.registry import REALISATIONS
from ifig_bench.analysis.results import collect_runs, separate_configurations
from ifig_bench.analysis.tables import build_report, render
from ifig_bench.evaluation import family_scores
from ifig_bench.experiment.fingerprint import configuration_fingerprint, fingerprint_of_config
from ifig_bench.experiment.presets import get_preset
from ifig_bench.files import atomic_write_json
from ifig_bench.methods import get_method
from tasks.instructions import FAMILIES, instruction_set, parse_instruction


def test_every_instruction_has_one_family_and_the_families_split_the_sets():
    for task, counts in (("single", {"arm": 4, "puck-self": 4, "puck-relative": 7}),
                         ("multi", {"arm": 4, "puck-self": 8, "puck-relative": 10})):
        found = {f: sum(i.family == f for i in instruction_set(task)) for f in FAMILIES}
        assert found == counts
    assert parse_instruction("ARM WEST SELF", "single").family == "arm"
    assert parse_instruction("GREEN NORTH SELF", "multi").family == "puck-self"
    assert parse_instruction("BLUE NEAR GREEN", "multi").family == "puck-relative"


def test_family_scores_on_hand_made_episodes():
    episodes = [("ARM NORTH SELF", 1.0, True), ("ARM WEST SELF", 3.0, False),
                ("BLUE SOUTH SELF", 10.0, False), ("BLUE ON LANDMARK", 4.0, True), ("BLUE NEAR LANDMARK", 8.0, False)]
    scores = family_scores("single", episodes)
    assert scores["arm"] == {"episodes": 2, "error_cm": 2.0, "success_rate": 50.0}
    assert scores["puck-self"] == {"episodes": 1, "error_cm": 10.0, "success_rate": 0.0}
    assert scores["puck-relative"] == {"episodes": 2, "error_cm": 6.0, "success_rate": 50.0}
    assert family_scores("single", episodes[:2]).keys() == {"arm"}  # absent families are left out


def test_fingerprint_follows_settings_not_seed_engine_or_task():
    trainer = get_method("gt-flat").trainer()
    hyper = trainer.hyperparameters()
    budget = {"steps": 10, "learning_starts": 1, "utd": 1, "buffer_size": None, "checkpoint_every": 5}
    base = configuration_fingerprint("gt-flat", hyper, budget)
    assert base == configuration_fingerprint("gt-flat", dict(hyper), dict(budget))
    assert base != configuration_fingerprint("gt-flat", {**hyper, "learning_rate": 3e-3}, budget)
    assert base != configuration_fingerprint("gt-flat", hyper, {**budget, "steps": 11})
    assert base != configuration_fingerprint("gt-flat-goal", hyper, budget)
    # a config.json without a stored fingerprint gets the one its stored settings give
    preset = get_preset("smoke").to_dict()
    config = {"task": "single", "backend": "mujoco", "method": "gt-flat", "seed": 3, "preset": preset,
              "hyperparameters": hyper}
    computed = fingerprint_of_config(config)
    assert computed == fingerprint_of_config({**config, "seed": 0, "backend": "pybullet", "task": "multi"})
    assert fingerprint_of_config({**config, "fingerprint": "abc"}) == "abc"
    assert fingerprint_of_config({}) is None
    # a method with a budget of its own on one task ("gt-hier:multi") has another fingerprint there
    quick = get_preset("quick").to_dict()
    hier = {"backend": "mujoco", "method": "gt-hier", "seed": 0, "preset": quick,
            "hyperparameters": get_method("gt-hier").trainer().hyperparameters()}
    single, multi = (fingerprint_of_config({**hier, "task": t}) for t in ("single", "multi"))
    assert single != multi
    assert single == configuration_fingerprint("gt-hier", hier["hyperparameters"], quick["budgets"]["gt-hier"])


def _run(root, method, seed, error, fingerprint, backend="mujoco", task="single"):
    folder = root / task / backend / method / f"seed{seed}"
    atomic_write_json(folder / "config.json", {"task": task, "backend": backend, "method": method, "seed": seed,
                                               "fingerprint": fingerprint, "backend_realisation": REALISATIONS[backend],
                                               "preset": {"name": "quick", "eval_episodes": 100}})
    atomic_write_json(folder / "status.json", {"state": "done"})
    atomic_write_json(folder / "timings.json", {"train": {"wall_s": 1.0, "env_steps": 10}, "evaluate": {"wall_s": 1.0}})
    atomic_write_json(folder / "metrics.json", {"episodes": 100, "error_cm": error, "success_rate": 0.0,
                                                "physics_faults": 0, "train_wall_s": 1.0, "total_wall_s": 2.0,
                                                "per_family": {"arm": {"episodes": 27, "error_cm": error / 2,
                                                                       "success_rate": 50.0}}})


def test_table_never_averages_runs_of_different_configurations(tmp_path):
    root = tmp_path / "runs"
    _run(root, "gt-flat", 0, 10.0, "aaaaaa111111")
    _run(root, "gt-flat", 1, 12.0, "aaaaaa111111")
    _run(root, "gt-flat", 2, 20.0, "bbbbbb222222")  # made by other settings
    _run(root, "still", 0, 11.0, "cccccc333333")
    runs, notes = separate_configurations(collect_runs(root))
    assert sorted(runs["method"]) == ["gt-flat@aaaaaa", "gt-flat@aaaaaa", "gt-flat@bbbbbb", "still"]
    assert len(notes) == 1 and "gt-flat (single): runs of 2 configurations" in notes[0]
    text = render(build_report(root), "md")
    assert "gt-flat@aaaaaa" in text and "gt-flat@bbbbbb" in text
    assert "11.00 +- 1.41" in text  # seeds 0 and 1 averaged together; seed 2 is its own row
    assert "14.00" not in text  # never the mean of all three
    assert "Per instruction family" in text and "5.50 +- 0.71 cm / 50.0 +- 0.0 %" in text


def test_configurations_are_kept_apart_per_task(tmp_path):
    """A method whose preset budget differs on one task ("gt-hier:multi") has one fingerprint per
    task: its rows keep their name; only a task with two configurations splits them."""
    root = tmp_path / "runs"
    _run(root, "gt-hier", 0, 9.0, "aaaaaa111111")
    _run(root, "gt-hier", 0, 7.0, "bbbbbb222222", task="multi")
    runs, notes = separate_configurations(collect_runs(root))
    assert sorted(runs["method"]) == ["gt-hier", "gt-hier"] and notes == []
    _run(root, "gt-hier", 1, 8.0, "cccccc333333", task="multi")  # the multi task's older configuration
    runs, notes = separate_configurations(collect_runs(root))
    assert sorted(runs["method"]) == ["gt-hier", "gt-hier@bbbbbb", "gt-hier@cccccc"]
    assert runs.loc[runs["task"] == "single", "method"].tolist() == ["gt-hier"]
    assert len(notes) == 1 and notes[0].startswith("gt-hier (multi): runs of 2 configurations")


@pytest.mark.parametrize("method", ["gt-flat", "gt-flat-goal", "gt-hier"])
def test_every_ground_truth_method_has_one_fingerprint_per_preset(method):
    """The runner records it; two presets give two configurations."""
    trainer = get_method(method).trainer()
    hyper = trainer.hyperparameters()
    smoke, quick = (configuration_fingerprint(method, hyper,
                                              get_preset(p).to_dict()["budgets"][
                                                  get_method(method).budget_key_in(get_preset(p).budgets)])
                    for p in ("smoke", "quick"))
    assert smoke != quick and len(smoke) == 12


def test_a_hyperparameter_added_later_keeps_old_fingerprints_at_its_old_value():
    hyper = get_method("ifig").trainer().hyperparameters()
    budget = {"steps": 10}
    assert hyper["vae"]["object_weight"] == 1.0
    before = {**hyper, "vae": {k: v for k, v in hyper["vae"].items() if k != "object_weight"}}
    # the same settings, with and without the field that did not exist when older runs were made
    assert configuration_fingerprint("ifig", hyper, budget) == configuration_fingerprint("ifig", before, budget)
    changed = {**hyper, "vae": {**hyper["vae"], "object_weight": 10.0}}
    assert configuration_fingerprint("ifig", changed, budget) != configuration_fingerprint("ifig", hyper, budget)
    # the rule belongs to the method it was added to
    assert configuration_fingerprint("gt-flat", hyper, budget) != configuration_fingerprint("gt-flat", before, budget)
    assert hyper["vae"]["object_weight"] == 1.0  # the caller's dict is not changed


def test_the_committed_ifig_runs_keep_their_fingerprint_with_the_encoder_readout_field():
    hyper = get_method("ifig").trainer().hyperparameters()
    assert hyper["vae"]["encoder_readout"] == "paper"
    budget = {"steps": 10}
    before = {**hyper, "vae": {k: v for k, v in hyper["vae"].items() if k != "encoder_readout"}}
    assert configuration_fingerprint("ifig", hyper, budget) == configuration_fingerprint("ifig", before, budget)
    keypoints = {**hyper, "vae": {**hyper["vae"], "encoder_readout": "keypoints"}}
    assert configuration_fingerprint("ifig", keypoints, budget) != configuration_fingerprint("ifig", hyper, budget)
