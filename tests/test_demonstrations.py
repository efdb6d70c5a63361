"""Oracle demonstrations in GT Hier's high-level replay (GTHierConfig.high_demonstrations): the
oracle's action asks for the instructed object's true goal, the stored decisions are what the env
gives, and the configuration's checks. Real MuJoCo env; a scripted controller where the controller
is not the subject."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer, TargetGoals, add_demonstrations
from ifig_bench.methods.state_coordinates import movable_objects, normalise
from tasks.instructions import instruction_set


def _toward(code, goal):
    """The hand toward the goal's first two numbers (a deterministic scripted controller)."""
    return np.clip(10.0 * (np.asarray(goal[:2]) - np.asarray(code[:2])), -1, 1).astype(np.float32)


@pytest.mark.parametrize("task", ["single", "multi"])
def test_the_oracle_action_targets_the_instructed_objects_goal(task):
    goals = TargetGoals(task, 0.3, 0.15, "start")
    env = make_env(task, "mujoco", False)
    seen, within = set(), 0
    for k, instruction in enumerate(instruction_set(task)):
        obs, info = env.reset(seed=40 + k, options={"instruction": instruction})
        start = normalise(obs["state"])
        action = goals.oracle_action(info, start)
        instructed, goal = next(iter(info["goals"].items()))
        entity, target = goals.target(start, action, start=start)
        assert movable_objects(task)[entity] == instructed
        assert sorted(action[2:].tolist()) == [-1.0] * (len(action) - 3) + [1.0]
        if np.all(np.abs(action[:2]) < 1.0):  # a goal within reach: the target is the goal itself
            np.testing.assert_allclose(target, goal, atol=1e-5)
            within += 1
        seen.add(instructed)
    env.close()
    assert seen == set(movable_objects(task)) and within >= len(instruction_set(task)) // 2
    with pytest.raises(ValueError, match="only with the start anchor, not 'current'"):
        TargetGoals(task, 0.3, 0.15, "current").oracle_action(info, start)


def test_demonstrations_store_the_oracles_decisions_as_the_env_gives_them():
    config = GTHierConfig(high_goal_form="target", high_goal_anchor="start", high_target_reach=0.3,
                          high_instruction_relabel_fraction=0.8, high_demonstrations=3)
    trainer = GTHierTrainer(config)
    env = trainer.goal_choosing_env(make_env("single", "mujoco", False), _toward)
    model = FastSAC("MlpPolicy", env, buffer_size=64, device="cpu", **config.high_replay_buffer("single"))
    shown = add_demonstrations(model, env, 3, seed=7)
    buffer = model.replay_buffer
    assert shown["decisions"] == buffer.size() and 3 <= buffer.size() <= 3 * env.goals_per_episode
    # the first stored decision is the one the env gives from seed 7's layout under the stored action
    obs, info = env.reset(seed=7)
    np.testing.assert_array_equal(obs, buffer.observations[0, 0])
    next_obs, reward, terminated, truncated, _ = env.step(buffer.actions[0, 0])
    np.testing.assert_array_equal(next_obs, buffer.next_observations[0, 0])
    assert reward == pytest.approx(float(buffer.rewards[0, 0]), abs=1e-5)
    assert bool(buffer.dones[0, 0]) == (terminated or truncated)
    # three episodes, one oracle action each (start anchor), a success (terminated) never stored as
    # a time limit, and the success rate they report
    ends = np.flatnonzero(buffer.dones[:buffer.size(), 0])
    assert len(ends) == 3 and ends[-1] == buffer.size() - 1
    firsts = np.concatenate([[0], ends[:-1] + 1])
    for first, end in zip(firsts, ends):
        assert np.all(buffer.actions[first:end + 1, 0] == buffer.actions[first, 0])
        if end - first + 1 < env.goals_per_episode:
            assert not buffer.timeouts[end, 0]
    assert shown["success"] == pytest.approx(100 * np.mean(~buffer.timeouts[ends, 0].astype(bool)), abs=0.1)
    env.close()


def test_the_configuration_names_bad_demonstrations_and_keeps_gt_hiers_fingerprint():
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match=f"high_demonstrations {bad!r} must be a whole number >= 0"):
            GTHierConfig(high_demonstrations=bad)
    with pytest.raises(ValueError, match="needs high_goal_form 'target' and high_goal_anchor 'start'.*'step'"):
        GTHierConfig(high_demonstrations=5)
    assert "high_demonstrations" not in GTHierConfig().to_dict()
    with pytest.raises(ValueError, match=r"need the target form.s goals \(TargetGoals\), got RelativeGoals"):
        env = GTHierTrainer(GTHierConfig()).goal_choosing_env(make_env("single", "mujoco", False), _toward)
        add_demonstrations(None, env, 1, seed=0)


def test_gt_hier_relabel_demo_smoke_run_learns_and_keeps_its_demonstrations(tmp_path):
    """The registered method through the runner: GT Hier's budget (20 decisions, so 2 demonstrated
    episodes, the cap), the demonstrations first in the high level's buffer, every check of a
    baseline run."""
    import json

    from test_baselines import MODELS, TEST_PRESET, check_baseline_run, last_replay_buffer

    from ifig_bench.experiment.runner import RunConfig, run_one
    from ifig_bench.methods import get_method
    from ifig_bench.methods.demonstrations import DEMONSTRATIONS_FILE

    method = "gt-hier-relabel-demo"
    config_of_method = get_method(method).trainer().config
    assert config_of_method.high_demonstrations == 300 and config_of_method.high_demonstration_relabel is False
    MODELS.setdefault(method, MODELS["gt-hier"])
    config = RunConfig("multi", "mujoco", method, 0, TEST_PRESET, tmp_path)
    metrics = run_one(config, progress=False, echo=lambda *a: None)
    check_baseline_run(config.run_dir.root, method, TEST_PRESET, metrics)
    shown = json.loads((config.run_dir.root / DEMONSTRATIONS_FILE).read_text())
    assert shown["episodes"] == 2 and 2 <= shown["decisions"] <= 20
    buffer = last_replay_buffer(config.run_dir.root, "high")
    assert buffer.size() == shown["decisions"] + TEST_PRESET.budgets["gt-hier"].high.steps
    # the demonstrated decisions: one oracle action per episode, its entity's score 1, the others' -1
    actions = buffer.actions[:shown["decisions"], 0]
    assert np.all(np.sort(actions[:, 2:], axis=1) == [-1.0, -1.0, 1.0])
    # they keep their own instruction; the learner's own episodes are relabelled
    kept = buffer._keeps_instruction[:buffer.episodes]
    assert kept[:2].all() and not kept[2:].any() and buffer.episodes > 2


def test_demonstrations_kept_under_their_own_instruction_are_never_relabelled():
    """relabel=False (GTHierConfig.high_demonstration_relabel False): every sampled demonstrated
    decision keeps its stored instruction, reward and termination, while the decisions added after
    are relabelled at the buffer's fraction."""
    config = GTHierConfig(high_goal_form="target", high_goal_anchor="start", high_target_reach=0.3,
                          high_instruction_relabel_fraction=1.0, high_demonstrations=3,
                          high_demonstration_relabel=False)
    trainer = GTHierTrainer(config)
    env = trainer.goal_choosing_env(make_env("single", "mujoco", False), _toward)
    model = FastSAC("MlpPolicy", env, buffer_size=128, device="cpu", **config.high_replay_buffer("single"))
    shown = add_demonstrations(model, env, 3, seed=7, relabel=False)
    buffer, kept = model.replay_buffer, shown["decisions"]
    assert not buffer.keep_new_instructions  # only while the demonstrations were added
    # decisions of the env's own, after the demonstrations (relabelled: fraction 1)
    obs, _ = env.reset(seed=8)
    for _ in range(2 * env.goals_per_episode):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        buffer.add(obs[None], next_obs[None], action[None], np.array([reward], np.float32), np.array([done]),
                   [{**info, "TimeLimit.truncated": bool(truncated and not terminated)}])
        obs = env.reset()[0] if done else next_obs
    np.random.seed(0)
    indices = np.arange(buffer.size())
    samples = buffer._get_samples(np.tile(indices, 20))
    observations = samples.observations.numpy().reshape(20, -1, buffer.observations.shape[-1])
    rewards = samples.rewards.numpy().reshape(20, -1)
    for draw in range(20):
        np.testing.assert_array_equal(observations[draw, :kept], buffer.observations[:kept, 0])
        np.testing.assert_allclose(rewards[draw, :kept], buffer.rewards[:kept, 0], atol=1e-5)
    own = observations[:, kept:] != buffer.observations[None, kept:buffer.size(), 0]
    assert own.any(), "the env's own decisions were never given another instruction"
    with pytest.raises(ValueError, match="relabel=False needs an instruction-relabelling replay buffer, got "
                                         "ReplayBuffer"):
        plain = FastSAC("MlpPolicy", env, buffer_size=16, device="cpu")
        add_demonstrations(plain, env, 1, seed=0, relabel=False)
    env.close()


def test_the_demonstration_relabel_flag_is_checked_and_keeps_the_fingerprint():
    base = {"high_goal_form": "target", "high_goal_anchor": "start", "high_target_reach": 0.3,
            "high_instruction_relabel_fraction": 0.8, "high_demonstrations": 300}
    assert "high_demonstration_relabel" not in GTHierConfig(**base).to_dict()
    assert GTHierConfig(**base, high_demonstration_relabel=False).to_dict()["high_demonstration_relabel"] is False
    with pytest.raises(ValueError, match="high_demonstration_relabel 0 must be True or False"):
        GTHierConfig(**base, high_demonstration_relabel=0)
    with pytest.raises(ValueError, match="needs high_demonstrations > 0 and high_instruction_relabel_fraction > 0, "
                                         "got 300 and 0.0"):
        GTHierConfig(**{**base, "high_instruction_relabel_fraction": 0.0}, high_demonstration_relabel=False)


def test_a_buffer_pickled_before_the_flag_existed_keeps_no_episode():
    """A resumed run's buffer saved by the code before ``high_demonstration_relabel``: no
    ``_keeps_instruction``; it samples (and relabels) as before, and keeps episodes added later."""
    import pickle

    config = GTHierConfig(high_goal_form="target", high_goal_anchor="start", high_target_reach=0.3,
                          high_instruction_relabel_fraction=1.0, high_demonstrations=2)
    env = GTHierTrainer(config).goal_choosing_env(make_env("single", "mujoco", False), _toward)
    model = FastSAC("MlpPolicy", env, buffer_size=64, device="cpu", **config.high_replay_buffer("single"))
    add_demonstrations(model, env, 2, seed=7)
    old = model.replay_buffer
    del old._keeps_instruction, old.keep_new_instructions  # as pickled before the flag existed
    restored = pickle.loads(pickle.dumps(old))
    samples = restored._get_samples(np.arange(restored.size()))
    assert samples.observations.shape[0] == restored.size() and not restored._keeps_instruction.any()
    model.replay_buffer = restored
    add_demonstrations(model, env, 1, seed=9, relabel=False)
    assert restored._keeps_instruction[:restored.episodes].tolist() == [False, False, True]
    env.close()


# -- GT Flat's demonstrations (GTFlatConfig.demonstrations, the scripted OraclePolicy) -----------
@pytest.mark.parametrize("task", ["single", "multi"])
def test_the_flat_oracle_acts_as_the_oracle_on_the_raw_observation(task):
    """FlatOracle reads the state back from GT Flat's normalised observation: the same action as
    OraclePolicy on the env's own observation, step by step along the oracle's episode."""
    from ifig_bench.methods.flat_sac import FlatOracle, state_instruction, state_instruction_goal
    from ifig_bench.methods.reference import OraclePolicy

    env = make_env(task, "mujoco", False)
    for select in (state_instruction, state_instruction_goal):
        obs, info = env.reset(seed=11)
        oracle, flat = OraclePolicy(task), FlatOracle(task)
        oracle.reset(obs, info)
        flat.reset(select(obs, info), info)
        for _ in range(40):
            action = oracle.act(obs, info)
            np.testing.assert_allclose(flat.act(select(obs, info), info), action, atol=1e-4)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        assert terminated  # the oracle finishes an episode in well under 40 steps
    env.close()


def test_flat_demonstrations_store_the_env_s_transitions_and_leave_the_learner_s_stream_alone():
    """store_demonstrations with FlatOracle on GT Flat's training env: every stored transition is the
    env's (same next observation and reward when replayed), the episodes end in success, and SB3's
    own first episode after them starts from the model's seed as it would without them."""
    from gymnasium.wrappers import TransformReward

    from ifig_bench.methods.demonstrations import store_demonstrations
    from ifig_bench.methods.flat_sac import FlatOracle, StateInstructionObservation

    def training_env():
        return TransformReward(StateInstructionObservation(make_env("single", "mujoco", False)), lambda r: 10.0 * r)

    env = training_env()
    model = FastSAC("MlpPolicy", env, buffer_size=400, learning_starts=10, seed=3, device="cpu")
    shown = store_demonstrations(model, env, FlatOracle("single"), 4, seed=1_000_005)
    buffer = model.replay_buffer
    assert shown == {"decisions": buffer.size(), "success": 100.0} and 4 < buffer.size() < 4 * 60
    ends = np.flatnonzero(buffer.dones[:buffer.size(), 0])
    assert len(ends) == 4 and ends[-1] == buffer.size() - 1 and not buffer.timeouts[ends, 0].any()
    replay = training_env()
    obs, _ = replay.reset(seed=1_000_005)
    for t in range(ends[0] + 1):
        np.testing.assert_array_equal(obs, buffer.observations[t, 0])
        obs, reward, terminated, truncated, _ = replay.step(buffer.actions[t, 0])
        np.testing.assert_array_equal(obs, buffer.next_observations[t, 0])
        assert reward == pytest.approx(float(buffer.rewards[t, 0]), abs=1e-5)
    assert terminated  # the first demonstrated episode ends in success, as stored
    # the learner's first episode is the model's seed's, demonstrations or not
    model.learn(12)
    plain = FastSAC("MlpPolicy", training_env(), buffer_size=400, learning_starts=10, seed=3, device="cpu")
    plain.learn(12)
    np.testing.assert_array_equal(buffer.observations[buffer.size() - 12:buffer.size(), 0],
                                  plain.replay_buffer.observations[:12, 0])
    env.close()
    replay.close()


def test_gt_flat_config_names_bad_demonstrations_and_keeps_gt_flat_s_fingerprint():
    from ifig_bench.experiment.fingerprint import without_added_defaults
    from ifig_bench.methods.demonstrations import store_demonstrations
    from ifig_bench.methods.flat_sac import GTFlatConfig

    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match=f"demonstrations {bad!r} must be a whole number >= 0"):
            GTFlatConfig(demonstrations=bad)
    with pytest.raises(ValueError, match="episodes -2 must be a whole number >= 0"):
        store_demonstrations(None, None, None, -2, seed=0)
    for method in ("gt-flat", "gt-flat-goal", "gt-flat-relabel"):
        stored = without_added_defaults(method, GTFlatConfig().to_dict())
        assert "demonstrations" not in stored
        assert without_added_defaults(method, GTFlatConfig(demonstrations=5).to_dict())["demonstrations"] == 5


# -- the behaviour-cloning term on demonstrations (FastSAC demonstration_bc) ------------------------
def _demonstrated_model(bc: float, seed: int = 0, rows_room: int = 3000):
    from ifig_bench.methods.demonstrations import store_demonstrations
    from ifig_bench.methods.flat_sac import FlatOracle, StateInstructionObservation

    env = StateInstructionObservation(make_env("single", "mujoco", False))
    model = FastSAC("MlpPolicy", env, buffer_size=rows_room, learning_starts=50, seed=seed, device="cpu",
                    demonstration_bc=bc)
    model.demonstration_rows = store_demonstrations(model, env, FlatOracle("single"), 10, seed=1_000_000)["decisions"]
    return model, env


def _distance_to_demonstrations(model) -> float:
    rows = model.demonstration_rows
    obs = torch.as_tensor(model.replay_buffer.observations[:rows, 0])
    with torch.no_grad():
        actions = model.actor(obs, deterministic=True).numpy()
    return float(np.mean(np.sum((actions - model.replay_buffer.actions[:rows, 0]) ** 2, axis=1)))


def test_the_cloning_term_pulls_the_actor_toward_the_demonstrated_actions():
    """Same seed, same data, 300 updates (350 steps, 50 random): with the term the deterministic
    actor ends much nearer the oracle's actions on the demonstrated states than SAC alone, and the
    logger reports the term and the share the Q-filter kept."""
    distances = {}
    for bc in (0.0, 10.0):
        model, env = _demonstrated_model(bc)
        model.learn(350)
        distances[bc] = _distance_to_demonstrations(model)
        logged = dict(model.logger.name_to_value)
        env.close()
        if bc:
            assert 0.0 < logged["train/bc_kept"] <= 1.0 and np.isfinite(logged["train/bc_loss"])
        else:
            assert "train/bc_loss" not in logged
    assert distances[10.0] < 0.5 * distances[0.0], distances


def test_the_cloning_term_is_zero_where_the_actor_already_acts_as_demonstrated():
    model, env = _demonstrated_model(1.0)
    rows = model.demonstration_rows
    with torch.no_grad():
        obs = torch.as_tensor(model.replay_buffer.observations[:rows, 0])
        model.replay_buffer.actions[:rows, 0] = model.actor(obs, deterministic=True).numpy()
    loss, kept = model._demonstration_bc_loss(64)
    assert loss.item() == pytest.approx(0.0, abs=1e-10) and kept == 0.0  # equal Q: the filter keeps none
    env.close()


def test_the_cloning_term_keeps_its_settings_across_a_save_and_names_what_it_cannot_do(tmp_path):
    from ifig_bench.methods.flat_sac import GTFlatConfig

    model, env = _demonstrated_model(2.5)
    model.save(tmp_path / "m.zip")
    loaded = FastSAC.load(tmp_path / "m.zip", env=env, device="cpu")
    assert loaded.demonstration_bc == 2.5 and loaded.demonstration_rows == model.demonstration_rows > 0
    for bad in (-1.0, float("nan"), True, "1"):
        with pytest.raises(ValueError, match=f"demonstration_bc {bad!r} must be a finite number >= 0"):
            FastSAC("MlpPolicy", env, demonstration_bc=bad, device="cpu")
        with pytest.raises(ValueError, match=f"demonstration_bc {bad!r} must be a finite number >= 0"):
            GTFlatConfig(demonstrations=3, demonstration_bc=bad)
    with pytest.raises(ValueError, match="demonstration_bc 1.0 needs demonstrations"):
        GTFlatConfig(demonstration_bc=1.0)
    # a buffer that wrapped round has lost its demonstrations: a clear error, not cloning of other rows
    small, small_env = _demonstrated_model(1.0, rows_room=model.demonstration_rows + 20)
    with pytest.raises(RuntimeError, match="no longer holds its .* demonstrated rows"):
        small.learn(80)
    env.close()
    small_env.close()


@pytest.mark.parametrize("method, budget_of, model", [("gt-flat-demo-bc", "gt-flat", "gt_flat_demo_bc"),
                                                    ("pixel-flat-demo-bc", "pixel-flat", "pixel_flat_demo_bc")])
def test_demo_bc_smoke_run_learns_clones_and_keeps_its_demonstrations(tmp_path, method, budget_of, model):
    """The registered method through the runner on its baseline's test budget (GT Flat 600 steps, so
    24 demonstrated episodes, the cap; Pixel Flat 300 steps, rendered, 12): the demonstrations first
    in the buffer, which has room for exactly them besides its own capacity, and counted in the saved
    model; the cloning term in the loss curve; every check of a baseline run."""
    import csv
    import json

    from test_baselines import MODELS, TEST_PRESET, check_baseline_run, last_replay_buffer

    from ifig_bench.experiment.runner import RunConfig, run_one
    from ifig_bench.methods import get_method
    from ifig_bench.methods.demonstrations import DEMONSTRATIONS_FILE

    config_of_method = get_method(method).trainer().config
    assert config_of_method.demonstrations == 1500 and config_of_method.demonstration_bc == 100.0
    MODELS.setdefault(method, [("train", f"{model}.zip", model)])
    config = RunConfig("single", "mujoco", method, 0, TEST_PRESET, tmp_path)
    metrics = run_one(config, progress=False, echo=lambda *a: None)
    root = config.run_dir.root
    check_baseline_run(root, method, TEST_PRESET, metrics)
    budget = TEST_PRESET.budgets[budget_of]
    episodes = budget.steps // 25
    shown = json.loads((root / DEMONSTRATIONS_FILE).read_text())
    assert shown["episodes"] == episodes and shown["success"] == 100.0 and episodes < shown["decisions"] < episodes * 60
    buffer = last_replay_buffer(root, "train")
    assert buffer.size() == shown["decisions"] + budget.steps
    assert buffer.buffer_size == budget.replay_capacity + shown["decisions"]
    saved = FastSAC.load(next((root / "checkpoints").glob(f"train-*/{model}.zip")), device="cpu",
                         custom_objects={"buffer_size": 1})
    assert saved.demonstration_bc == 100.0 and saved.demonstration_rows == shown["decisions"]
    with (root / "curves" / f"{model}_losses.csv").open(newline="") as handle:
        losses = list(csv.DictReader(handle))
    assert losses and all(np.isfinite(float(r["bc_loss"])) and 0 <= float(r["bc_kept"]) <= 1 for r in losses)

# -- Pixel Flat's demonstrations (PixelFlatConfig.demonstrations: the oracle reads the state from info) --
def _pixel_training_env(task: str = "single"):
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION

    return IMAGE_INSTRUCTION.training_env(make_env(task, "mujoco", True), demonstrations=True)


def test_the_pixel_flat_oracle_reads_the_state_the_image_hides_and_acts_as_the_oracle():
    """Under Pixel Flat's observation (image and instruction only) the demonstrator reads the state
    from the step's info (StateInInfo): the oracle's own actions, step by step, to its success; the
    learner's observation still holds no state."""
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, FlatOracle
    from ifig_bench.methods.reference import OraclePolicy

    env, raw = _pixel_training_env(), make_env("single", "mujoco", True)
    obs, info = env.reset(seed=13)
    raw_obs, raw_info = raw.reset(seed=13)
    assert set(obs) == {"image", "instruction"} and set(env.observation_space.spaces) == {"image", "instruction"}
    np.testing.assert_array_equal(info["state"], raw_obs["state"])
    flat, oracle = FlatOracle("single", IMAGE_INSTRUCTION.state_from), OraclePolicy("single")
    flat.reset(obs, info)
    oracle.reset(raw_obs, raw_info)
    for _ in range(40):
        action = oracle.act(raw_obs, raw_info)
        np.testing.assert_array_equal(flat.act(obs, info), action)
        obs, _, terminated, truncated, info = env.step(action)
        raw_obs, _, _, _, raw_info = raw.step(action)
        np.testing.assert_array_equal(info["state"], raw_obs["state"])
        if terminated or truncated:
            break
    assert terminated
    # without demonstrations Pixel Flat's training env is the paper's, with no state in its info
    plain = IMAGE_INSTRUCTION.training_env(make_env("single", "mujoco", True), demonstrations=False)
    assert "state" not in plain.reset(seed=13)[1]
    for e in (env, raw, plain):
        e.close()


def test_pixel_demonstrations_go_in_the_dict_buffer_channel_first_as_sb3_stores_images():
    """Demonstrations collected on Pixel Flat's env and added to a MultiInputPolicy SAC: the buffer
    holds each image as SB3's VecTransposeImage gives it (channel-first), the instruction and the
    action as shown; the cloning term reads that dict buffer, is 0 where the actor already acts as
    shown and otherwise sends a gradient into the CNN."""
    from ifig_bench.methods.demonstrations import add_demonstrations, collect_demonstrations
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, FlatOracle, PixelFlatConfig

    env = _pixel_training_env()
    shown = collect_demonstrations(env, FlatOracle("single", IMAGE_INSTRUCTION.state_from), 2, seed=1_000_002)
    assert shown.success == 100.0 and 2 < shown.decisions < 2 * 60
    model = FastSAC("MultiInputPolicy", env, buffer_size=shown.decisions + 10, learning_starts=10, batch_size=16,
                    policy_kwargs=PixelFlatConfig().policy_kwargs(), seed=0, device="cpu", demonstration_bc=1.0)
    add_demonstrations(model, shown)
    model.demonstration_rows = shown.decisions
    buffer = model.replay_buffer
    assert buffer.size() == shown.decisions and buffer.observations["image"].shape[2:] == (3, 48, 48)
    for t in (0, shown.decisions - 1):
        obs, next_obs, action, reward, done, _ = shown.transitions[t]
        np.testing.assert_array_equal(buffer.observations["image"][t, 0], obs["image"].transpose(2, 0, 1))
        np.testing.assert_array_equal(buffer.next_observations["image"][t, 0], next_obs["image"].transpose(2, 0, 1))
        np.testing.assert_array_equal(buffer.observations["instruction"][t, 0], obs["instruction"])
        np.testing.assert_array_equal(buffer.actions[t, 0], action)
        assert bool(buffer.dones[t, 0]) == done
    assert bool(buffer.dones[shown.decisions - 1, 0])
    loss, kept = model._demonstration_bc_loss(16)
    assert np.isfinite(loss.item()) and 0.0 <= kept <= 1.0
    model.actor.zero_grad()
    (loss + 0.0 * sum(p.sum() for p in model.actor.parameters())).backward()
    if kept:
        cnn = model.actor.features_extractor.cnn
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in cnn.parameters())
    rows = shown.decisions
    with torch.no_grad():
        images = torch.as_tensor(buffer.observations["image"][:rows, 0])
        instructions = torch.as_tensor(buffer.observations["instruction"][:rows, 0])
        buffer.actions[:rows, 0] = model.actor({"image": images, "instruction": instructions},
                                               deterministic=True).numpy()
    loss, kept = model._demonstration_bc_loss(16)
    assert loss.item() == pytest.approx(0.0, abs=1e-10) and kept == 0.0
    env.close()


def test_pixel_flat_config_names_bad_demonstrations_and_keeps_pixel_flat_s_fingerprint():
    from ifig_bench.experiment.fingerprint import without_added_defaults
    from ifig_bench.methods.flat_sac import PixelFlatConfig

    assert "demonstrations" not in without_added_defaults("pixel-flat", PixelFlatConfig().to_dict())

    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match=f"demonstrations {bad!r} must be a whole number >= 0"):
            PixelFlatConfig(demonstrations=bad)
    with pytest.raises(ValueError, match="demonstration_bc 1.0 needs demonstrations"):
        PixelFlatConfig(demonstration_bc=1.0)
    with pytest.raises(ValueError, match="demonstration_bc -1.0 must be a finite number >= 0"):
        PixelFlatConfig(demonstrations=3, demonstration_bc=-1.0)
