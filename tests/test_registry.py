"""The method registry and the presets: every record has what tables, plots, the runner and sweep
need; the Random reference row; presets give every trained method a budget of its type; a
config.json of the older flat format still loads (the shim)."""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from matplotlib.colors import is_color_like

from backends.registry import realisation
from ifig_bench.cli import main
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.presets import PRESETS, get_preset, preset_from_dict, upgrade_preset_dict
from ifig_bench.experiment.runner import RunConfig, check_compatible, estimate_seconds
from ifig_bench.experiment.sweep import Grid
from ifig_bench.methods import METHODS, Method, get_method
from ifig_bench.methods.budgets import CloningBudget, SACBudget
from ifig_bench.methods.reference import RandomPolicy
from tasks.evaluation_set import evaluation_set

#: A config.json as runs made before budgets were grouped per method wrote it (a smoke GT Flat run
#: on MuJoCo; versions and the engine description left out).
OLD_CONFIG = Path(__file__).parent / "data" / "old_format_config.json"
RATES = {"image": 100.0, "state": 400.0}


@pytest.mark.parametrize("name", list(METHODS))
def test_every_record_has_what_its_readers_need(name, tmp_path):
    method = get_method(name)
    assert method.name == name and method.label and method.description and is_color_like(method.colour)
    trainer = method.trainer()
    json.dumps(trainer.hyperparameters())  # config.json
    assert isinstance(trainer.needs_images, bool)
    for preset in PRESETS.values():
        config = RunConfig("single", "mujoco", name, 0, preset, tmp_path)
        assert estimate_seconds(config, RATES) > 0  # the runner's estimate
        budget = preset.budget(name)
        if method.trains:
            assert isinstance(budget, method.budget_type), (preset.name, name)
            assert trainer.plan(budget) and [p["phase"] for p in trainer.plan(budget)] == list(trainer.phases)
        else:
            assert budget is None and trainer.phases == () and trainer.plan(budget) == []
    if method.trains:  # the plots' learning curve and the parameter count of config.json
        if method.budget_type is CloningBudget:  # no training episodes: no Figure 5 line
            assert method.curve is None
        else:
            assert method.curve is not None and method.curve.name and method.curve.x_column
        assert method.parameter_counts("multi")["trained_total"] > 0
    else:  # evaluate, and the runner, make its policy from the record
        policy = method.make_policy("multi", 0)
        env = gym.make(ENV_ID, task="multi", backend="mujoco", include_image=False)
        try:
            observation, info = env.reset(options=evaluation_set("multi")[0].reset_options())
            policy.reset(observation, info)
            action = policy.act(observation, info)
            assert action.shape == (2,) and env.action_space.contains(action)
        finally:
            env.close()
    # sweep: a seed-free method runs its first seed only, every other method all of them
    grid = Grid(["mujoco"], ["single"], [name], [0, 1, 2], "smoke", tmp_path)
    assert [c.seed for c in grid.cells()] == ([0] if method.seed_free else [0, 1, 2])


def test_a_record_must_be_trained_or_a_reference_with_what_that_needs():
    with pytest.raises(ValueError, match="one of them"):
        Method("x", "X", "x", "tab:red")
    with pytest.raises(ValueError, match="needs a budget_type"):
        Method("x", "X", "x", "tab:red", make_trainer=lambda: None)
    with pytest.raises(ValueError, match="needs a curve"):
        Method("x", "X", "x", "tab:red", make_trainer=lambda: None, budget_type=SACBudget)
    Method("x", "X", "x", "tab:red", make_trainer=lambda: None, budget_type=CloningBudget)  # a cloning method


def test_random_is_uniform_seeded_per_episode_and_resumable():
    episodes = evaluation_set("single")[:2]
    infos = [{"instruction": e.instruction.text, "goals": {"blue": [0.1 * k, 0.6]}} for k, e in enumerate(episodes)]

    def actions(seed, info, n=200):
        policy = RandomPolicy(seed)
        policy.reset({}, info)
        return np.stack([policy.act({}, info) for _ in range(n)])

    first = actions(0, infos[0])
    assert first.dtype == np.float32 and first.min() >= -1 and first.max() <= 1 and first.std() > 0.5
    np.testing.assert_array_equal(first, actions(0, infos[0]))  # the same episode, the same actions
    assert not np.array_equal(first, actions(1, infos[0]))  # the seed matters
    assert not np.array_equal(first, actions(0, infos[1]))  # so does the episode
    # a policy that ran another episode first acts the same (a resumed evaluation)
    policy = RandomPolicy(0)
    policy.reset({}, infos[1])
    policy.act({}, infos[1])
    policy.reset({}, infos[0])
    np.testing.assert_array_equal(np.stack([policy.act({}, infos[0]) for _ in range(200)]), first)


def test_random_appears_in_evaluate(capsys):
    assert main(["evaluate", "--backend", "mujoco", "--task", "single", "--method", "random", "--seed", "3",
                 "--episodes", "2", "--json", "--no-progress"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["method"] == "random" and result["episodes"] == 2 and np.isfinite(result["error_cm"])


# -- presets and the shim for older run directories ---------------------------------------------

def test_presets_give_each_sac_phase_one_budget_type_and_the_baselines_ifigs_env_steps():
    for preset in PRESETS.values():
        b = preset.budgets
        for sac in (b["pixel-flat"], b["gt-flat"], b["gt-hier"].controller, b["gt-hier"].high, b["ifig"].controller,
                    b["ifig"].meta):
            assert isinstance(sac, SACBudget) and sac.steps > sac.learning_starts >= 0
        if preset.name != "smoke":
            assert b["pixel-flat"].steps == b["gt-flat"].steps == b["ifig"].env_steps()
    assert [f.name for f in fields(PRESETS["quick"])] == ["name", "seeds", "eval_episodes", "figure_episodes",
                                                          "budgets"]


def test_a_task_entry_gives_a_method_another_budget_on_that_task_only():
    quick = get_preset("quick")
    hier, multi = quick.budget("gt-hier"), quick.budget("gt-hier", "multi")
    assert quick.budget("gt-hier", "single") == hier and multi != hier
    assert multi.controller.steps > hier.controller.steps
    assert multi.high == hier.high  # the same high level (one update per decision on both tasks)
    # GT Hier + goal: its own entry on the multi task, with the same controller (one shared phase)
    assert quick.budget("gt-hier-goal", "multi").controller == multi.controller
    # ... and a high level of its own there (more decisions), its single-task budget unchanged
    assert quick.budget("gt-hier-goal", "multi").high.steps > quick.budget("gt-hier-goal", "single").high.steps
    assert quick.budget("gt-hier-goal", "single") == quick.budget("gt-hier-goal")
    # a variant without a budget of its own spends its base method's, on every task
    assert quick.budget("gt-flat-goal", "multi") == quick.budget("gt-flat")
    assert get_method("gt-hier").budget_key_in(quick.budgets, "multi") == "gt-hier:multi"
    assert get_method("gt-flat-goal").budget_key_in(quick.budgets, "multi") == "gt-flat"
    # a multi-task run started with the older 60k controller is not resumed with the longer one
    old = replace(quick, budgets={k: v for k, v in quick.budgets.items() if ":" not in k})
    config = RunConfig("multi", "mujoco", "gt-hier", 0, quick, Path("/nonexistent"))
    trainer = get_method("gt-hier").trainer()
    stored = {"preset": json.loads(json.dumps(old.to_dict())),
              "hyperparameters": json.loads(json.dumps(trainer.hyperparameters())),
              "backend_realisation": realisation("mujoco")}
    with pytest.raises(ValueError, match="budget of gt-hier:multi"):
        check_compatible(stored, config, trainer)
    check_compatible(stored, replace(config, task="single"), trainer)  # the single task's budget is unchanged


def test_a_preset_survives_its_config_json_round_trip():
    for preset in PRESETS.values():
        assert preset_from_dict(json.loads(json.dumps(preset.to_dict()))) == preset


def test_an_old_flat_config_json_loads_as_todays_preset(tmp_path):
    stored = json.loads(OLD_CONFIG.read_text())
    assert "gt_flat_steps" in stored["preset"] and "budgets" not in stored["preset"]
    today, loaded = get_preset("smoke"), preset_from_dict(stored["preset"])
    # GT Hier + goal has no budget of its own (in the old format or today's): it spends GT Hier's;
    # Pixel BC (session 35) came after the old format, which has no budget for it
    assert loaded == replace(today, budgets={k: v for k, v in today.budgets.items()
                                             if k not in ("gt-hier-goal", "pixel-flat-bc")})
    assert loaded.budget("gt-hier-goal") == today.budget("gt-hier-goal")
    upgraded = upgrade_preset_dict(stored["preset"])
    assert upgraded["budgets"]["gt-hier"]["high"] == {"steps": 20, "learning_starts": 10, "utd": 2, "buffer_size": None,
                                                      "checkpoint_every": 10}
    # an old run of today's settings is the same run to the runner: it may be skipped or resumed
    # with today's smoke preset ...
    config = RunConfig("single", "mujoco", "gt-flat", 0, get_preset("smoke"), tmp_path)
    trainer = get_method("gt-flat").trainer()
    with pytest.raises(ValueError, match="other gt-flat hyperparameters"):  # (the stored ones are older)
        check_compatible(stored, config, trainer)
    stored["hyperparameters"] = json.loads(json.dumps(trainer.hyperparameters()))
    # (it was made by MuJoCo's first realisation, before the arm's posture spring: refused as such)
    with pytest.raises(ValueError, match="made by realisation 1 of the mujoco backend and this code is realisation 2"):
        check_compatible(stored, config, trainer)
    stored["backend_realisation"] = realisation("mujoco")
    check_compatible(stored, config, trainer)
    # ... and not with another one
    with pytest.raises(ValueError, match="started with preset 'smoke'"):
        check_compatible(stored, RunConfig("single", "mujoco", "gt-flat", 0, get_preset("quick"), tmp_path),
                         get_method("gt-flat").trainer())


def test_a_run_made_before_a_hyperparameter_existed_resumes_while_the_code_keeps_its_old_value(tmp_path):
    # IFIG's single-task PyBullet runs were made before VAEConfig.object_weight (session 14): the
    # resume check reads their settings as the fingerprint does (fingerprint.ADDED_LATER)
    trainer = get_method("ifig").trainer()
    config = RunConfig("single", "pybullet", "ifig", 0, get_preset("quick"), tmp_path)
    stored = {"method": "ifig", "preset": get_preset("quick").to_dict(), "backend_realisation": realisation("pybullet"),
              "hyperparameters": json.loads(json.dumps(trainer.hyperparameters()))}
    del stored["hyperparameters"]["vae"]["object_weight"]
    check_compatible(stored, config, trainer)
    stored["hyperparameters"]["vae"]["object_weight"] = 10.0  # set to anything else, it is a setting like any other
    with pytest.raises(ValueError, match="other ifig hyperparameters"):
        check_compatible(stored, config, trainer)
    stored["hyperparameters"]["vae"]["object_weight"] = 1.0
    stored["hyperparameters"]["batch_size"] += 1  # and a setting that always existed still counts
    with pytest.raises(ValueError, match="other ifig hyperparameters"):
        check_compatible(stored, config, trainer)


def test_an_old_flat_preset_missing_a_newer_methods_fields_keeps_what_it_has():
    stored = json.loads(OLD_CONFIG.read_text())["preset"]
    older = {k: v for k, v in stored.items() if not k.startswith("gt_hier_")}
    budgets = upgrade_preset_dict(older)["budgets"]
    assert "gt-hier" not in budgets and set(budgets) == {"pixel-flat", "gt-flat", "ifig"}


def test_table_reads_a_runs_directory_of_the_old_format(tmp_path, capsys):
    """An old-format run is read; on MuJoCo it was made by the backend's first realisation, so it is
    listed as outdated and not averaged; on an engine still at its first realisation it counts."""
    for backend, error_cm in (("mujoco", 9.5), ("pybullet", 8.25)):
        run = tmp_path / "runs" / "single" / backend / "gt-flat" / "seed0"
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({**json.loads(OLD_CONFIG.read_text()), "backend": backend}))
        (run / "status.json").write_text(json.dumps({"state": "done"}))
        (run / "metrics.json").write_text(json.dumps({"episodes": 20, "error_cm": error_cm, "success_rate": 5.0,
                                                      "physics_faults": 0, "train_wall_s": 1.0, "total_wall_s": 2.0}))
    assert main(["table", "--runs-dir", str(tmp_path / "runs"), "--preset", "smoke"]) == 0
    out = capsys.readouterr().out
    assert "gt-flat" in out and "8.25" in out and "9.50" not in out
    assert "gt-flat single mujoco: missing seed 0 (none finished); seed0 outdated: made by realisation 1" in out
