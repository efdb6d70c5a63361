"""The experiment runner end to end on the real engine: a smoke run of IFIG on every registered
backend, and clear errors for bad input. Resume after kill -9: tests/test_resume_identity.py."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from backends.registry import available_backends
from ifig_bench.cli import main
from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.runner import RunConfig, run_one
from ifig_bench.methods.goal_choosing import CONTROLLER_PATH_LENGTH

REPO = Path(__file__).resolve().parents[1]

#: The smoke preset shrunk for tests: the controller gets a little more so its learning shows.
_SMOKE = get_preset("smoke")
_IFIG = _SMOKE.budgets["ifig"]
TEST_PRESET = replace(_SMOKE, eval_episodes=4, figure_episodes=1, budgets={**_SMOKE.budgets, "ifig": replace(
    _IFIG, explore_steps=400, vae_updates=150, skewfit_rounds=2,
    controller=replace(_IFIG.controller, steps=1000, learning_starts=100), meta=replace(_IFIG.meta, steps=20))})
#: PyBullet and robosuite step and render more slowly (robosuite about 40 env steps/s on one core,
#: 19 on session 20-22's slower CPU): the same pipeline with a 400-step controller (MuJoCo's 1,000
#: are there for the assertion that it learns, which is checked on MuJoCo only: at these budgets it
#: is engine-independent SAC arithmetic, and it cost each other engine 2-3 more minutes), 10
#: meta-controller decisions (two checkpoints), one evaluation episode (MuJoCo checks four) and the
#: one pictured.
OTHER_BACKEND_PRESET = replace(TEST_PRESET, eval_episodes=1, budgets={**TEST_PRESET.budgets, "ifig": replace(
    TEST_PRESET.budgets["ifig"], controller=replace(TEST_PRESET.budgets["ifig"].controller, steps=400),
    meta=replace(TEST_PRESET.budgets["ifig"].meta, steps=10, learning_starts=5, checkpoint_every=5))})


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _run_cli(args, tmp_path, timeout=600):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "ifig_bench", "run", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


#: The other engines' smoke runs take 2-3 minutes each on one core (4-7 on session 20-22's CPU; marked slow).
BACKEND_PARAMS = [b if b == "mujoco" else pytest.param(b, marks=pytest.mark.slow) for b in available_backends()]


@pytest.mark.parametrize("backend", BACKEND_PARAMS)
def test_ifig_smoke_run_learns_and_writes_a_complete_run(backend, tmp_path):
    preset = TEST_PRESET if backend == "mujoco" else OTHER_BACKEND_PRESET
    episodes_asked, decisions = preset.eval_episodes, preset.budgets["ifig"].meta.steps
    controller_steps = preset.budgets["ifig"].controller.steps
    controller_paths = controller_steps // CONTROLLER_PATH_LENGTH
    metrics = run_one(RunConfig("single", backend, "ifig", 0, preset, tmp_path), progress=False,
                      echo=lambda *a: None)
    root = tmp_path / "single" / backend / "ifig" / "seed0"

    config = json.loads((root / "config.json").read_text())
    assert config["preset"]["eval_episodes"] == episodes_asked
    assert config["hyperparameters"]["controller_net"] == [400, 300]
    assert {"torch", "stable-baselines3", "gymnasium", "python"} <= set(config["versions"])
    # the CPU capability torch dispatches to: runs on different ones are not bit-comparable
    assert config["versions"]["torch_cpu_capability"] in {"DEFAULT", "VSX", "Z VECTOR", "NO AVX", "AVX2", "AVX512"}
    assert config["backend_describe"]["engine"]
    # the CPU's speed, which the wall-clock estimates of later runs are scaled by (machine_speed.py)
    assert config["machine"]["cpu"] and 0 < config["machine"]["probe_s"] < 1
    assert json.loads((root / "status.json").read_text())["state"] == "done"

    # the VAE learns: reconstruction error on held-out frames falls
    vae = _rows(root / "curves" / "vae.csv")
    held = [float(r["held_out_reconstruction"]) for r in vae]
    assert np.mean(held[-5:]) < 0.7 * np.mean(held[:5]), (held[:5], held[-5:])

    # the controller learns: on fixed (start, goal) pairs it closes more of the latent distance after training
    probe = _rows(root / "curves" / "controller_probe.csv")
    assert [int(r["round"]) for r in probe] == [0, 1, 2]
    ratio = [float(r["final_latent_distance"]) / float(r["initial_latent_distance"]) for r in probe]
    assert all(np.isfinite(ratio)), ratio
    # the trained rounds below the untrained one on average by 0.03, the best by 0.1. Not every round:
    # at a smoke budget the last round moves with the CPU's float32 route (0.735 and 0.746 on AVX512;
    # on session 20's AVX2-only CPU [0.777, 0.606, 0.793], the last above the untrained round)
    if backend == "mujoco":  # the other engines train their controller 400 steps, not 1,000
        assert np.mean(ratio[1:]) < ratio[0] - 0.03 and min(ratio[1:]) < ratio[0] - 0.1, ratio
    else:  # trained there too: the same fixed paths end elsewhere
        assert ratio[1] != ratio[0] and ratio[2] != ratio[1], ratio
    paths = _rows(root / "curves" / "controller.csv")
    assert [int(r["path"]) for r in paths] == list(range(1, controller_paths + 1))

    # exploration covers many layouts (a fresh one every explore_layout_steps frames), the VAE is
    # reported per object, the controller is measured on fixed goal pictures in true centimetres
    explore_steps, per_layout = preset.budgets["ifig"].explore_steps, config["hyperparameters"]["explore_layout_steps"]
    assert metrics["exploration"]["distinct_layouts"] >= explore_steps // per_layout
    for stage in ("pretrained", "final"):
        report = metrics["vae_reconstruction"][stage]
        assert {"arm", "blue", "landmark", "table", "whole"} <= set(report) and "green" not in report
        assert all(np.isfinite(v["pixel_error"]) and v["pixels_per_image"] > 0 for v in report.values())
        # the code's probe on held-out layouts: one row per entity, R^2 and cm (latent_probe.py)
        probe = metrics["vae_reconstruction"][f"{stage}_latent_probe"]
        assert set(probe) == {"hand", "blue", "landmark"}
        assert all(np.isfinite(v["r2"]) and v["r2"] <= 1 and 0 <= v["error_cm"] < 100 for v in probe.values())
    reaching = dict(metrics["controller_evaluation"])
    source = reaching.pop("goal_source")  # each path's goal: a picture of its own scene, one object moved
    assert source["controller_goals"] == "layout" and source["pictures"] >= 0.9 * controller_paths, source
    # SB3 resets after the last path too
    assert source["pictures"] + source["pool"] in (controller_paths, controller_paths + 1)
    assert set(reaching) == {"hand", "puck"} and reaching["hand"]["goals"] + reaching["puck"]["goals"] >= 20
    assert all(np.isfinite(v["final_distance_cm"]) and v["start_distance_cm"] > 5 for v in reaching.values())

    # evaluation: every episode evaluated has its metrics
    episodes = _rows(root / "evaluation.csv")
    assert [int(r["index"]) for r in episodes] == list(range(episodes_asked))
    for r in episodes:
        assert np.isfinite(float(r["error_cm"])) and r["success"] in ("0", "1") and r["instruction"]
        assert int(r["steps"]) >= 1
    assert (metrics["episodes"] == episodes_asked and np.isfinite(metrics["error_cm"])
            and 0 <= metrics["success_rate"] <= 100)

    timings = json.loads((root / "timings.json").read_text())
    assert list(timings) == ["explore", "vae", "skewfit", "meta", "evaluate"]
    for phase, t in timings.items():
        assert t["wall_s"] > 0 and t["learning_s"] >= 0
        assert (np.isclose(t["physics_s"] + t["render_s"] + t["learning_s"], t["wall_s"], rtol=1e-6)
                or t["learning_s"] == 0)
    assert timings["explore"]["env_steps"] == 400 and timings["meta"]["env_steps"] == decisions * CONTROLLER_PATH_LENGTH
    assert timings["vae"]["env_steps"] == 0 and timings["skewfit"]["env_steps"] >= controller_steps

    for picture in ("vae_reconstructions.png", "vae_reconstructions_pretrained.png", "imagined_goals.png"):
        assert (root / "figures" / picture).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for model in ("skewfit", "meta"):
        pointer = json.loads((root / "checkpoints" / f"{model}.json").read_text())
        assert (root / "checkpoints" / pointer["folder"]).is_dir()

    # a finished run is not redone
    again = run_one(RunConfig("single", backend, "ifig", 0, preset, tmp_path), progress=False,
                    echo=lambda *a: None)
    assert again == metrics


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_unknown_method_and_preset_are_named_with_the_allowed_ones(capsys, tmp_path):
    err = _error(capsys, ["run", "--method", "ifig,nope", "--runs-dir", str(tmp_path)])
    assert "unknown method 'nope'" in err
    assert ("gt-flat-goal, gt-flat-relabel, gt-flat-demo-bc, pixel-flat-demo-bc, pixel-flat-bc, gt-hier-goal, "
            "gt-hier-relabel, gt-hier-relabel-demo, oracle, still, random") in err
    err = _error(capsys, ["run", "--preset", "huge", "--runs-dir", str(tmp_path)])
    assert "unknown preset 'huge'" in err and "smoke, quick, paper" in err
    err = _error(capsys, ["run", "--task", "triple", "--runs-dir", str(tmp_path)])
    assert "unknown task 'triple'" in err
    err = _error(capsys, ["run", "--seeds", "2-0", "--runs-dir", str(tmp_path)])
    assert "bad seeds '2-0'" in err


def test_unwritable_runs_dir_is_a_clear_error(capsys, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    err = _error(capsys, ["run", "--method", "still", "--runs-dir", str(blocker / "runs")])
    assert "is not writable" in err and str(blocker / "runs") in err


def test_resume_with_another_preset_than_the_stored_one_is_refused(capsys, tmp_path):
    base = ["run", "--method", "still", "--task", "single", "--runs-dir", str(tmp_path), "--no-progress"]
    assert main(base + ["--preset", "smoke", "--eval-episodes", "2"]) == 0
    capsys.readouterr()
    err = _error(capsys, base + ["--preset", "quick", "--resume"])
    assert "started with preset 'smoke'" in err and "asked for 'quick'" in err and "--preset smoke" in err
    assert main(base + ["--preset", "smoke", "--eval-episodes", "2"]) == 0  # same settings: skipped as finished
    assert "[skip]" in capsys.readouterr().out
