"""Pixel BC (cloned_flat.py): a real run on MuJoCo with the oracle's rendered episodes, and the
budget and configuration checks."""

from __future__ import annotations

import csv
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from tiny_presets import RESUME_PRESET, cli_command

from ifig_bench.experiment.run_dir import RunDir
from ifig_bench.methods import get_method
from ifig_bench.methods.budgets import CloningBudget
from ifig_bench.methods.cloned_flat import CloningConfig
from ifig_bench.methods.sac import sac_policy

REPO = Path(__file__).resolve().parents[1]


def test_a_pixel_bc_run_clones_the_oracle_and_writes_every_file(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([*cli_command(), "run", "--backend", "mujoco", "--method", "pixel-flat-bc", "--task",
                           "single", "--preset", RESUME_PRESET.name, "--eval-episodes", "2", "--runs-dir",
                           str(tmp_path), "--no-progress"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    run = RunDir(tmp_path, "single", "mujoco", "pixel-flat-bc", 0)
    assert run.is_done()
    budget = RESUME_PRESET.budget("pixel-flat-bc")
    shown = json.loads((run.root / "demonstrations.json").read_text())
    assert shown["episodes"] == budget.demonstrations and shown["success"] == 100.0
    with (run.root / "curves" / "pixel_flat_bc_losses.csv").open(newline="") as handle:
        losses = list(csv.DictReader(handle))
    assert [int(r["update"]) for r in losses] == list(range(20, budget.updates + 1, 20))
    values = [float(r["bc_loss"]) for r in losses]
    assert all(np.isfinite(values)) and values[-1] < values[0]  # it fits the oracle's actions
    metrics = json.loads((run.root / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and np.isfinite(metrics["error_cm"])
    config = json.loads((run.root / "config.json").read_text())
    assert config["hyperparameters"]["image_shift"] == 4 and config["hyperparameters"]["learning_rate"] == 1e-3
    # the policy evaluated is the cloned actor, not the one the model started from
    model = SAC.load(run.root / "checkpoints" / f"clone-{budget.updates:09d}" / "pixel_flat_bc.zip", device="cpu",
                     custom_objects={"buffer_size": 1})
    fresh = sac_policy(model.observation_space, model.action_space, CloningConfig().policy_kwargs(),
                       multi_input=True)
    assert not torch.equal(model.actor.mu.weight, fresh.actor.mu.weight)


def test_the_cloning_budget_and_config_name_bad_values():
    with pytest.raises(ValueError, match=r"CloningBudget.updates 0 must be a whole number >= 1"):
        CloningBudget(demonstrations=4, updates=0, checkpoint_every=1)
    with pytest.raises(ValueError, match=r"CloningBudget.demonstrations 2.5 must"):
        CloningBudget(demonstrations=2.5, updates=4, checkpoint_every=1)
    with pytest.raises(ValueError, match="image shift -2 must"):
        CloningConfig(image_shift=-2)
    with pytest.raises(ValueError, match="batch_size 0 must"):
        CloningConfig(batch_size=0)


def test_pixel_bc_plans_its_rendering_and_updates_and_has_pixel_flat_s_actor():
    trainer = get_method("pixel-flat-bc").trainer()
    plan = trainer.plan(CloningBudget(demonstrations=1500, updates=10_000, checkpoint_every=2500))
    assert plan == [{"phase": "clone", "env_steps": 1500 * 16, "updates": {"bc_cnn": 10_000}}]
    assert trainer.needs_images
    pixel_flat = get_method("pixel-flat").parameter_counts("single")
    counts = trainer.parameter_counts("single")
    assert counts["actor"] == pixel_flat["actor"] and counts["trained_total"] == counts["actor"]
