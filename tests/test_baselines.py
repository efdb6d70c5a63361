"""The paper's three baselines (Pixel Flat, GT Flat, GT Hierarchical) end to end on the real
engines: smoke runs that must show learning, parameter counts against the architecture
arithmetic, and the small hand-written pieces (UTD schedule, wrappers). Kill -9 and resume:
tests/test_resume_identity.py (a resumed run is byte-identical to an uninterrupted one)."""

from __future__ import annotations

import csv
import json
import pickle
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import DictReplayBuffer

from backends.registry import available_backends
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.presets import PRESETS, get_preset
from ifig_bench.experiment.runner import RunConfig, run_one
from ifig_bench.methods import available_methods, get_method
from ifig_bench.methods.budgets import GTHierBudget, SACBudget
from ifig_bench.methods.flat_sac import policy_observation_space
from ifig_bench.methods.goal_choosing import RelativeGoals
from ifig_bench.methods.gt_hier import (
    CONTROLLER_EVAL_GOALS,
    HAND_BEHIND_PUCK,
    GTHierConfig,
    GTHierTrainer,
    StateGoalEnv,
    controller_goal_set,
    reachable_goal,
)
from ifig_bench.methods.ifig import IFIGConfig, ifig_counts
from ifig_bench.methods.sac import probe_actions, probe_observations, sac_counts, utd_schedule
from ifig_bench.methods.state_coordinates import SCALE, movable_box, movable_indices, movable_objects, normalise
from tasks.layout import sample_layout

REPO = Path(__file__).resolve().parents[1]
BASELINES = ("pixel-flat", "gt-flat", "gt-hier")

#: The smoke preset shrunk for tests: the fewest steps that still give each SAC a few dozen updates.
TEST_PRESET = replace(get_preset("smoke"), eval_episodes=2, figure_episodes=0, budgets={
    **get_preset("smoke").budgets,
    "pixel-flat": SACBudget(steps=300, learning_starts=100, utd=0.25, buffer_size=300, checkpoint_every=150),
    "gt-flat": SACBudget(steps=600, learning_starts=100, utd=1, buffer_size=600, checkpoint_every=300),
    "gt-hier": GTHierBudget(controller=SACBudget(steps=600, learning_starts=100, utd=1, buffer_size=600,
                                                 checkpoint_every=300),
                            high=SACBudget(steps=20, learning_starts=10, utd=2, checkpoint_every=10)),
})
#: Pybullet and robosuite step and render more slowly (robosuite about 40 env steps/s on one core):
#: fewer steps for the state-based SACs, one evaluation episode (the order of several is checked
#: on MuJoCo), and 10 high-level decisions for GT Hier (still 10 updates, 5 loss rows: learning shows).
OTHER_BACKEND_PRESET = replace(TEST_PRESET, eval_episodes=1, budgets={
    **TEST_PRESET.budgets,
    "pixel-flat": replace(TEST_PRESET.budgets["pixel-flat"], checkpoint_every=300),
    "gt-flat": replace(TEST_PRESET.budgets["gt-flat"], steps=400, checkpoint_every=400),
    "gt-hier": GTHierBudget(
        controller=replace(TEST_PRESET.budgets["gt-hier"].controller, steps=400, checkpoint_every=400),
        high=replace(TEST_PRESET.budgets["gt-hier"].high, steps=10, learning_starts=5, checkpoint_every=10)),
})

#: (phase, model file, curve) per baseline.
MODELS = {
    "pixel-flat": [("train", "pixel_flat.zip", "pixel_flat")],
    "gt-flat": [("train", "gt_flat.zip", "gt_flat")],
    "gt-hier": [("controller", "controller.zip", "controller"), ("high", "high_level.zip", "high_level")],
}
MODELS["gt-hier-goal"] = MODELS["gt-hier"]  # its target-form high level (gt_hier.TargetGoals) on GT Hier's phases


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def last_replay_buffer(root: Path, phase: str):
    """The replay buffer of ``phase``'s last checkpoint in run folder ``root`` (as resume loads it)."""
    saved = sorted((root / "checkpoints").glob(f"{phase}-*/replay_buffer.pkl"))
    assert saved, f"no {phase} checkpoint with a replay buffer in {root}"
    with saved[-1].open("rb") as handle:
        return pickle.load(handle)


def _final_model(root: Path, phase: str, model_file: str) -> SAC:
    pointer = json.loads((root / "checkpoints" / f"{phase}.json").read_text())
    custom = {"buffer_size": 1}
    if model_file == "controller.zip":  # HER's buffer needs an env; acting needs no buffer
        custom.update(replay_buffer_class=DictReplayBuffer, replay_buffer_kwargs={})
    return SAC.load(root / "checkpoints" / pointer["folder"] / model_file, device="cpu", custom_objects=custom)


def check_baseline_run(root: Path, method: str, preset, metrics: dict) -> None:
    """Everything a finished baseline run must show: learning, a complete evaluation, well-formed files."""
    config = json.loads((root / "config.json").read_text())
    assert json.loads((root / "status.json").read_text())["state"] == "done"
    assert config["method"] == method and config["preset"]["eval_episodes"] == preset.eval_episodes
    counts = config["hyperparameters"]["parameter_counts"][config["task"]]
    trainer = get_method(method).trainer()

    for phase, model_file, curve in MODELS[method]:
        model = _final_model(root, phase, model_file)
        recorded = (counts if len(MODELS[method]) == 1
                    else counts[{"controller": "controller", "high": "high_level"}[phase]])
        assert sac_counts(model.policy) == recorded, (phase, recorded)

        # the critic learns: its loss is finite and moves
        losses = [float(r["critic_loss"]) for r in _rows(root / "curves" / f"{curve}_losses.csv")]
        assert len(losses) >= 3 and np.all(np.isfinite(losses)), losses
        assert np.ptp(losses) > 1e-6 * max(1.0, abs(np.mean(losses))), losses
        # the policy changed: its deterministic actions on fixed observations are not the untrained ones
        with np.load(root / "probes" / f"{phase}.npz") as saved:
            observations, initial = probe_observations(saved), saved["initial_actions"]
        final = probe_actions(model, observations)
        assert final.shape == initial.shape and np.all(np.isfinite(final))
        assert np.abs(final - initial).max() > 1e-3, (initial, final)
        episodes = _rows(root / "curves" / f"{curve}.csv")
        assert episodes and [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))

    # evaluation: every episode asked for, in order, with finite metrics
    rows = _rows(root / "evaluation.csv")
    assert [int(r["index"]) for r in rows] == list(range(preset.eval_episodes))
    for r in rows:
        assert (np.isfinite(float(r["error_cm"])) and r["success"] in ("0", "1") and r["instruction"]
                and int(r["steps"]) >= 1)
    assert metrics["episodes"] == preset.eval_episodes and np.isfinite(metrics["error_cm"])
    assert 0 <= metrics["success_rate"] <= 100

    timings = json.loads((root / "timings.json").read_text())
    assert list(timings) == [*trainer.phases, "evaluate"]
    for t in timings.values():
        assert t["wall_s"] > 0 and t["learning_s"] >= 0
    planned = {p["phase"]: p["env_steps"] for p in trainer.plan(preset.budget(method))}
    for phase in trainer.phases:
        assert timings[phase]["env_steps"] >= planned[phase], (phase, timings[phase], planned)
    rendered = {phase: t["render_s"] > 0 for phase, t in timings.items()}
    assert all(rendered.values()) if trainer.needs_images else not any(rendered.values()), rendered
    assert not list(root.rglob(".*")), "temporary files left behind"


@pytest.mark.parametrize("method", BASELINES)
def test_baseline_smoke_run_on_mujoco_learns_and_writes_a_complete_run(method, tmp_path):
    config = RunConfig("single", "mujoco", method, 0, TEST_PRESET, tmp_path)
    metrics = run_one(config, progress=False, echo=lambda *a: None)
    check_baseline_run(config.run_dir.root, method, TEST_PRESET, metrics)


def _controller_parameters(root: Path) -> dict:
    policy = _final_model(root, "controller", "controller.zip").policy
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}


def test_gt_hier_goal_trains_alone_or_reuses_gt_hiers_controller_and_gets_the_same_one(tmp_path):
    """GT Hier + goal's smoke run trained alone, and in a runs directory where GT Hier's run of
    its seed has finished: there it copies that controller (experiment/shared_phases.py) and
    trains only its high level. The copy is the controller it trains alone, parameter for
    parameter: the phase key names everything the phase computes from."""
    alone = RunConfig("single", "mujoco", "gt-hier-goal", 0, TEST_PRESET, tmp_path / "alone", share_phases=False)
    check_baseline_run(alone.run_dir.root, "gt-hier-goal", TEST_PRESET,
                       run_one(alone, progress=False, echo=lambda *a: None))

    shared = tmp_path / "shared"
    run_one(RunConfig("single", "mujoco", "gt-hier", 0, TEST_PRESET, shared), progress=False, echo=lambda *a: None)
    said = []
    reusing = RunConfig("single", "mujoco", "gt-hier-goal", 0, TEST_PRESET, shared)
    metrics = run_one(reusing, progress=False, echo=said.append)
    root, source = reusing.run_dir.root, (shared / "single" / "mujoco" / "gt-hier" / "seed0").resolve()
    check_baseline_run(root, "gt-hier-goal", TEST_PRESET, metrics)
    assert any(line.startswith("[reuse]") and "'controller'" in line for line in said), said
    # the source named within the runs directory, so the record stays true wherever it is read
    assert metrics["reused_phases"] == {"controller": "single/mujoco/gt-hier/seed0"}
    timings = json.loads((root / "timings.json").read_text())
    assert timings["controller"]["reused_from"] == "single/mujoco/gt-hier/seed0"
    assert "reused_from" not in timings["high"]
    assert metrics["train_wall_s"] >= timings["controller"]["wall_s"]  # the method's whole cost
    assert (json.loads((root / "controller_evaluation.json").read_text())
            == json.loads((source / "controller_evaluation.json").read_text()))

    copied, trained = _controller_parameters(root), _controller_parameters(alone.run_dir.root)
    assert copied.keys() == trained.keys()
    for name in copied:
        assert np.array_equal(copied[name].numpy(), trained[name].numpy()), name
    # the high levels differ (another observation and action form): only the controller is shared
    assert "high" not in metrics["reused_phases"]


@pytest.mark.slow
@pytest.mark.parametrize("backend", [b for b in available_backends() if b != "mujoco"])
def test_all_baselines_on_the_other_backends(backend, tmp_path):
    for method in BASELINES:
        config = RunConfig("single", backend, method, 0, OTHER_BACKEND_PRESET, tmp_path)
        metrics = run_one(config, progress=False, echo=lambda *a: None)
        check_baseline_run(config.run_dir.root, method, OTHER_BACKEND_PRESET, metrics)


def test_baselines_are_registered_in_table_order():
    assert available_methods()[:4] == ["pixel-flat", "gt-flat", "gt-hier", "ifig"]
    for method in BASELINES:
        trainer = get_method(method).trainer()
        assert trainer.phases and trainer.plan(get_preset("quick").budget(method))
        json.dumps(trainer.hyperparameters())


# -- parameter counts -------------------------------------------------------------------------
def _mlp(sizes) -> int:
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def _sac(obs_dim: int, act_dim: int, hidden) -> tuple[int, int]:
    """(actor, twin critics) of an SB3 SAC MLP: actor = trunk + mean head + log-std head."""
    hidden = list(hidden)
    actor = _mlp([obs_dim, *hidden]) + 2 * (hidden[-1] * act_dim + act_dim)
    critic = 2 * _mlp([obs_dim + act_dim, *hidden, 1])
    return actor, critic


@pytest.mark.parametrize("task,instruction_dim", [("single", 11), ("multi", 12)])
def test_parameter_counts_match_the_architecture(task, instruction_dim):
    # Pixel Flat: 48 -> 15 (k5 s3) -> 13 (k3 s1) -> 11 (k3 s1); 64 x 11 x 11 flattened + instruction
    cnn = (3 * 25 * 32 + 32) + (32 * 9 * 64 + 64) + (64 * 9 * 64 + 64)
    features = 64 * 11 * 11 + instruction_dim
    actor, critic = _sac(features, 2, [64, 64])
    pixel = get_method("pixel-flat").trainer().hyperparameters()["parameter_counts"][task]
    assert pixel == {"actor": actor + cnn, "actor_features_extractor": cnn, "critic": critic + cnn,
                     "critic_features_extractor": cnn, "critic_target": critic + cnn,
                     "trained_total": actor + critic + 2 * cnn}

    actor, critic = _sac(6 + instruction_dim, 2, [256, 256])  # the paper's "2-layer MLP with 256 hidden units"
    flat = get_method("gt-flat").trainer().hyperparameters()["parameter_counts"][task]
    assert flat["actor"] == actor and flat["critic"] == critic and flat["trained_total"] == actor + critic
    actor, critic = _sac(6 + instruction_dim + 6, 2, [256, 256])  # + goal offsets of hand, A, B
    goal = get_method("gt-flat-goal").trainer().hyperparameters()["parameter_counts"][task]
    assert goal["actor"] == actor and goal["critic"] == critic

    hier = get_method("gt-hier").trainer().hyperparameters()["parameter_counts"][task]
    goal_dim = 4 if task == "single" else 6  # hand and the pucks; the landmark is in no goal
    low_actor, low_critic = _sac(6 + 2 * goal_dim, 2, [256, 256])  # [s; achieved; desired]
    # the target form: (dx, dy) and one score per movable object (hand and the pucks)
    high_actor, high_critic = _sac(6 + instruction_dim, 2 + goal_dim // 2, [128, 128])
    assert hier["controller"]["actor"] == low_actor and hier["controller"]["critic"] == low_critic
    assert hier["high_level"]["actor"] == high_actor and hier["high_level"]["critic"] == high_critic
    assert hier["trained_total"] == low_actor + low_critic + high_actor + high_critic

    ifig = ifig_counts(task)
    latent = IFIGConfig().vae.latent_dim
    c_actor, c_critic = _sac(3 * latent, 2, [400, 300])
    m_actor, m_critic = _sac(latent + instruction_dim, latent, [128, 128])
    assert ifig["controller"]["trained_total"] == c_actor + c_critic
    assert ifig["meta_controller"]["trained_total"] == m_actor + m_critic
    ratio = ifig["trained_total"] / pixel["trained_total"]
    print(f"\n{task}: IFIG {ifig['trained_total']:,} trained parameters (VAE {ifig['vae']:,}) vs Pixel Flat "
          f"{pixel['trained_total']:,}: {ratio:.2f}x (the paper: 0.97x)")
    assert 0.1 < ratio < 1.0


def test_pixel_flat_replay_stores_uint8_images_and_its_paper_size_is_stated():
    space = policy_observation_space("single")
    buffer = DictReplayBuffer(10, space, spaces.Box(-1, 1, (2,), np.float32), device="cpu")
    assert buffer.observations["image"].dtype == np.uint8 and buffer.next_observations["image"].dtype == np.uint8
    arrays = [*buffer.observations.values(), *buffer.next_observations.values(), buffer.actions, buffer.rewards,
              buffer.dones, buffer.timeouts]
    per_transition = sum(a.nbytes for a in arrays) / 10
    assert per_transition == 2 * (48 * 48 * 3 + 11 * 4) + 2 * 4 + 3 * 4  # 13,932 bytes
    paper_gb = per_transition * PRESETS["paper"].budgets["pixel-flat"].buffer_size / 1e9
    print(f"\nPixel Flat replay: {per_transition:.0f} B per transition; paper preset "
          f"({PRESETS['paper'].budgets['pixel-flat'].buffer_size:,} transitions): {paper_gb:.1f} GB")
    assert 13 < paper_gb < 15


# -- small hand-written pieces --------------------------------------------------------------------
def test_utd_schedule():
    assert utd_schedule(1) == (1, 1) and utd_schedule(0.25) == (4, 1) and utd_schedule(2) == (1, 2)
    for bad in (0, -1, 0.3, 1.5):
        with pytest.raises(ValueError):
            utd_schedule(bad)
    for preset in PRESETS.values():  # every preset's ratios are realisable
        b = preset.budgets
        for budget in (b["pixel-flat"], b["gt-flat"], b["gt-hier"].controller, b["gt-hier"].high, b["ifig"].controller,
                       b["ifig"].meta):
            utd_schedule(budget.utd)


def test_state_goal_env_rewards_distance_to_the_goal_and_resets_every_ten_paths():
    base = gym.make(ENV_ID, task="multi", backend="mujoco", include_image=False)
    env = StateGoalEnv(base, seed=0, path_length=5, paths_per_reset=2)
    obs, _ = env.reset()
    assert obs["observation"].shape == (6,) and obs["desired_goal"].shape == (6,)  # hand, blue, green
    layouts = []
    for path in range(4):
        layouts.append(base.unwrapped.layout)
        for t in range(5):
            obs, r, terminated, truncated, info = env.step(np.array([0.5, -0.5], np.float32))
            assert not terminated and truncated == (t == 4)
            assert np.isclose(r, -np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]), atol=1e-5)
            np.testing.assert_allclose(obs["achieved_goal"], normalise(base.unwrapped.backend.state().vector("multi")),
                                       atol=1e-5)
        obs, _ = env.reset()
    assert layouts[0] is layouts[1] and layouts[1] is not layouts[2] and layouts[2] is layouts[3]
    batch = env.compute_reward(np.zeros((3, 6)), np.ones((3, 6)), [{}] * 3)
    np.testing.assert_allclose(batch, -np.sqrt(6), rtol=1e-6)
    env.close()


def test_the_landmark_is_in_no_goal_and_controller_goals_move_one_object_a_reachable_distance():
    assert movable_objects("single") == ("hand", "blue") and list(movable_indices("single")) == [0, 1, 2, 3]
    assert (movable_objects("multi") == ("hand", "blue", "green")
            and list(movable_indices("multi")) == [0, 1, 2, 3, 4, 5])
    rng = np.random.default_rng(0)
    low, high = movable_box("multi")
    for _ in range(200):
        state = sample_layout("multi", rng).state_vector()
        goal = reachable_goal(state, "multi", rng, 0.15)
        assert np.all(goal >= low - 1e-9) and np.all(goal <= high + 1e-9)
        moved = np.linalg.norm(goal.reshape(3, 2) - state.reshape(3, 2), axis=1)
        pucks_moved = moved[1:] > 1e-9
        assert pucks_moved.sum() <= 1  # at most one puck moves; the other stays
        if pucks_moved.any():
            puck = 1 + int(np.argmax(pucks_moved))
            assert moved[puck] <= 0.15 + 1e-9
            # the hand's goal is just behind the puck's goal, along the push
            push = goal.reshape(3, 2)[puck] - state.reshape(3, 2)[puck]
            behind = goal.reshape(3, 2)[puck] - HAND_BEHIND_PUCK * push / np.linalg.norm(push)
            assert np.allclose(goal[:2], np.clip(behind, low[:2], high[:2]))
        else:
            assert moved[0] <= 0.15 + 1e-9


@pytest.mark.parametrize("anchor", ["start", "current"])
def test_relative_goals_zero_action_means_stay_and_steps_are_bounded(anchor):
    """GTHierConfig's step form (GT Hier's in sessions 8-10, from the episode's start) measures its
    steps from the anchor (GT Hier and GT Hier + goal now pick targets: tests/test_target_goals.py)."""
    trainer = GTHierTrainer(GTHierConfig(high_goal_anchor=anchor))
    goal_map = trainer.goal_map("single")
    code = normalise(sample_layout("single", np.random.default_rng(3)).state_vector())
    start = normalise(sample_layout("single", np.random.default_rng(4)).state_vector())
    base = start if anchor == "start" else code
    assert isinstance(goal_map, RelativeGoals) and goal_map.anchor == anchor
    assert goal_map.action_space.shape == (4,)  # hand and blue; the landmark is left out
    np.testing.assert_allclose(goal_map(code, np.zeros(4), start=start), base[:4], atol=1e-6)
    step = goal_map(code, np.array([1.0, 0.0, 0.0, -1.0]), start=start) - base[:4]
    cap = trainer.config.high_goal_step / SCALE
    low, high = normalise(movable_box("single")[0]), normalise(movable_box("single")[1])
    np.testing.assert_allclose(step, np.clip(base[:4] + [cap, 0, 0, -cap], low, high) - base[:4], atol=1e-5)
    # actions are clipped to [-1, 1], goals to the box
    assert np.all(goal_map(code, 50 * np.ones(4), start=start) <= high + 1e-6)


def test_controller_goal_set_is_fixed_and_reproducible():
    first, second = controller_goal_set("multi"), controller_goal_set("multi")
    assert len(first) == CONTROLLER_EVAL_GOALS
    assert [g.entity for g in first[:3]] == ["hand", "blue", "green"]
    for a, b in zip(first, second):
        assert a.layout == b.layout and a.entity == b.entity and np.array_equal(a.goal, b.goal)
    assert controller_goal_set("single")[0].layout.task == "single"
