"""Unit tests of IFIG's hand-written parts on the real engine: the beta-VAE, Skew-Fit's skewed
sampling, the latent-goal and meta-controller wrappers, the replay-buffer re-encoding, and the
run directory's atomic bookkeeping."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.run_dir import CurveLog, RunDir
from ifig_bench.files import atomic_write_json, read_json
from ifig_bench.methods.ifig import meta_controller_env
from ifig_bench.methods.skewfit import (
    GoalPool,
    LatentGoalEnv,
    kde_log_density,
    latent_reward,
    reencode_replay_buffer,
    skew_weights,
)
from ifig_bench.methods.vae import (
    BetaVAE,
    NonFiniteLoss,
    SpatialSoftmax,
    VAEConfig,
    latent_bounds,
    reconstruction_error,
    train_vae,
)
from tasks.instructions import encoding_dim


@pytest.fixture(scope="module")
def frames():
    """128 real 48x48 frames from random actions on the MuJoCo env."""
    env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    out = []
    for k in range(128):
        out.append(obs["image"])
        obs, _, te, tr, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if k % 40 == 39 or te or tr:
            obs, _ = env.reset(seed=k)
    env.close()
    return np.stack(out)


def test_vae_shapes_and_loss(frames):
    torch.manual_seed(0)
    vae = BetaVAE(VAEConfig())
    z = vae.encode(frames[:5])
    assert z.shape == (5, 6) and z.dtype == np.float32
    assert vae.encode(frames[0]).shape == (6,)
    images = vae.decode(z)
    assert images.shape == (5, 48, 48, 3) and images.dtype == np.uint8
    losses = vae.loss(vae.to_tensor(frames[:8]))
    assert set(losses) == {"loss", "reconstruction", "kl"}
    assert torch.isclose(losses["loss"], losses["reconstruction"] + vae.config.beta * losses["kl"])
    assert losses["kl"].item() >= 0
    with pytest.raises(ValueError, match="48, 48, 3"):
        vae.encode(np.zeros((2, 32, 32, 3), np.uint8))


def test_vae_training_reduces_reconstruction(frames, tmp_path):
    torch.manual_seed(0)
    vae = BetaVAE()
    before = reconstruction_error(vae, frames)
    train_vae(vae, frames, 80, np.random.default_rng(0))
    after = reconstruction_error(vae, frames)
    assert after < 0.6 * before, (before, after)
    vae.save(tmp_path / "vae.pt", {"low": [0.0]})
    loaded, extra = BetaVAE.load(tmp_path / "vae.pt")
    assert extra == {"low": [0.0]}
    np.testing.assert_allclose(loaded.encode(frames[:4]), vae.encode(frames[:4]), atol=1e-6)


def test_spatial_softmax_finds_a_bright_spot():
    layer = SpatialSoftmax(2, 15, 15)
    with torch.no_grad():
        layer.log_temperature.fill_(3.0)  # a sharp softmax
    maps = torch.zeros(1, 2, 15, 15)
    maps[0, 0, 2, 12] = 5.0  # row 2 (y), column 12 (x)
    maps[0, 1, 7, 7] = 5.0  # the centre
    points = layer(maps).reshape(2, 2)
    grid = torch.linspace(-1, 1, 15)
    assert torch.allclose(points[0], torch.tensor([grid[12], grid[2]]), atol=1e-3)
    assert torch.allclose(points[1], torch.zeros(2), atol=1e-3)


def test_keypoint_readout_trains_saves_and_loads(frames, tmp_path):
    with pytest.raises(ValueError, match="'pixels'.*allowed: paper, keypoints"):
        VAEConfig(encoder_readout="pixels")
    torch.manual_seed(0)
    vae = BetaVAE(VAEConfig(latent_dim=16, encoder_readout="keypoints"))
    assert vae.encode(frames[:3]).shape == (3, 16) and vae.decode(vae.encode(frames[:3])).shape == (3, 48, 48, 3)
    before = reconstruction_error(vae, frames)
    temperatures = vae.keypoints.log_temperature.detach().clone()
    train_vae(vae, frames, 80, np.random.default_rng(0))
    assert reconstruction_error(vae, frames) < 0.6 * before
    assert not torch.equal(temperatures, vae.keypoints.log_temperature)  # the readout is trained
    vae.save(tmp_path / "vae.pt")
    loaded, _ = BetaVAE.load(tmp_path / "vae.pt")
    assert loaded.config.encoder_readout == "keypoints"
    np.testing.assert_allclose(loaded.encode(frames[:4]), vae.encode(frames[:4]), atol=1e-6)
    # a VAE saved before the field existed loads with the paper's readout
    payload = torch.load(tmp_path / "vae.pt", weights_only=False)
    old = BetaVAE(VAEConfig())
    torch.save({"config": {k: v for k, v in payload["config"].items() if k != "encoder_readout"} | {"latent_dim": 6},
                "state_dict": old.state_dict(), "extra": {}}, tmp_path / "old.pt")
    assert BetaVAE.load(tmp_path / "old.pt")[0].config.encoder_readout == "paper"


def test_vae_nonfinite_loss_stops_with_clear_error(frames):
    vae = BetaVAE()
    with torch.no_grad():
        vae.fc_mean.weight.fill_(float("nan"))
    with pytest.raises(NonFiniteLoss, match="VAE loss became nan at update 0"):
        train_vae(vae, frames, 5, np.random.default_rng(0))


def test_latent_bounds_cover_the_data():
    z = np.random.default_rng(0).normal(size=(500, 6))
    low, high = latent_bounds(z)
    assert np.all(low < np.quantile(z, 0.02, axis=0)) and np.all(high > np.quantile(z, 0.98, axis=0))


def test_skew_weights_favour_rare_latents():
    rng = np.random.default_rng(0)
    crowd = rng.normal(0.0, 0.1, size=(200, 6))
    rare = np.full((1, 6), 3.0)
    z = np.concatenate([crowd, rare])
    log_p = kde_log_density(z, z)
    assert log_p[-1] < log_p[:-1].min()  # the outlier is the least likely
    w = skew_weights(log_p, alpha=-1.0, clip_quantile=0.0)
    assert np.isclose(w.sum(), 1.0)
    assert w[-1] > 10 * np.median(w[:-1])  # p^-1: rare states are goals far more often
    uniform = skew_weights(log_p, alpha=0.0)
    np.testing.assert_allclose(uniform, 1.0 / len(z))
    # monotone: lower density, higher weight
    order = np.argsort(log_p)
    assert np.all(np.diff(w[order]) <= 1e-12)


def test_goal_pool_samples_rare_frames_more_often():
    pool = GoalPool(capacity=300)
    rng = np.random.default_rng(1)
    latents = np.concatenate([rng.normal(0, 0.1, size=(250, 6)), rng.normal(2.0, 0.1, size=(10, 6))]).astype(np.float32)
    pool.add_many(np.zeros((260, 48, 48, 3), np.uint8), latents)
    pool.update_weights(rng)
    drawn = pool.sample_indices(rng, 5000)
    share_rare = np.mean(drawn >= 250)
    assert share_rare > 0.2, share_rare  # 10 of 260 frames (4 %) get far more than 4 % of the goals


def _latent_goal_env(frames, **kwargs) -> LatentGoalEnv:
    """A LatentGoalEnv on MuJoCo with a fresh VAE and ``frames`` in its pool."""
    torch.manual_seed(0)
    vae = BetaVAE()
    pool = GoalPool(capacity=2000)
    pool.add_many(frames, vae.encode(frames))
    base = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    return LatentGoalEnv(base, vae, pool, seed=0, **kwargs)


@pytest.fixture()
def latent_env(frames):
    env = _latent_goal_env(frames)
    yield env
    env.close()


def test_latent_goal_env_spaces_rewards_and_paths(latent_env):
    env = latent_env
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert all(s.shape == (6,) for s in env.observation_space.spaces.values())
    obs, _ = env.reset()
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["observation"], obs["achieved_goal"])
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        expected = -np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
        assert np.isclose(reward, expected, atol=1e-5)
        assert np.isclose(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}), expected, atol=1e-5)
        assert not terminated  # the controller's MDP has no terminal state
        if truncated:
            break
    assert steps == 25
    batch = env.compute_reward(np.zeros((4, 6)), np.ones((4, 6)), [{}] * 4)
    np.testing.assert_allclose(batch, -np.sqrt(6.0), rtol=1e-6)
    log = env.transition_log()
    assert log.shape == (25, 3) and np.all(log[1:, 0] == log[:-1, 1])  # next frame of t is the frame of t+1
    assert len(env.path_distances) == 1


def test_replay_buffer_reencoding_matches_sb3_storage(latent_env):
    from stable_baselines3 import SAC, HerReplayBuffer

    env = latent_env
    model = SAC("MultiInputPolicy", env, buffer_size=500, learning_starts=10_000, replay_buffer_class=HerReplayBuffer,
                policy_kwargs={"net_arch": [16]}, device="cpu", seed=0)
    model.learn(75)
    pool = env.pool
    old = pool.latents[: pool.size].copy()
    new = old + 1.0
    with pytest.raises(RuntimeError, match="do not match"):
        reencode_replay_buffer(model.replay_buffer, env.transition_log(), new, new)
    assert reencode_replay_buffer(model.replay_buffer, env.transition_log(), old, new) == 75
    buf = model.replay_buffer
    log = env.transition_log()
    np.testing.assert_allclose(buf.observations["observation"][:75, 0], new[log[:, 0]])
    np.testing.assert_allclose(buf.next_observations["achieved_goal"][:75, 0], new[log[:, 1]])
    np.testing.assert_allclose(buf.observations["desired_goal"][:75, 0], new[log[:, 2]])
    np.testing.assert_allclose(buf.rewards[:75, 0], latent_reward(new[log[:, 1]], new[log[:, 2]]), rtol=1e-5)


def test_meta_controller_env_spaces_and_steps(frames):
    vae = BetaVAE()
    low, high = -np.ones(6, np.float32), np.ones(6, np.float32)
    calls = []

    def controller(z, goal):
        calls.append(goal.copy())
        return np.zeros(2, np.float32)

    base = gym.make(ENV_ID, task="multi", backend="mujoco", include_image=True)
    env = meta_controller_env(base, vae, controller, low, high)
    try:
        assert env.observation_space.shape == (6 + encoding_dim("multi"),)
        np.testing.assert_array_equal(env.action_space.low, low)
        obs, info = env.reset(seed=3)
        assert obs.shape == env.observation_space.shape
        np.testing.assert_array_equal(obs[6:], base.unwrapped._encoding)
        steps_before = base.unwrapped.timing["steps"]
        obs, reward, terminated, truncated, info = env.step(np.full(6, 5.0, np.float32))  # out of bounds: clipped
        assert base.unwrapped.timing["steps"] - steps_before == 25
        assert len(calls) == 25 and np.all(calls[0] == 1.0)
        # zero action: nothing moves, so the return is 25 times the task reward of the start
        assert np.isclose(reward, 25 * -sum(info["distances"].values()), rtol=1e-3)
        for k in range(9):
            obs, reward, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        assert truncated and not terminated and base.unwrapped.timing["steps"] - steps_before == 250
    finally:
        env.close()


def test_curve_log_truncates_on_resume(tmp_path):
    log = CurveLog(tmp_path / "c.csv", "step")
    for step in range(1, 11):
        log.append({"step": step, "value": step * 0.5})
    log.flush()
    again = CurveLog(tmp_path / "c.csv", "step")
    again.truncate(6)
    assert [int(r["step"]) for r in CurveLog(tmp_path / "c.csv", "step").rows] == list(range(1, 7))


def test_checkpoint_pointer_is_the_commit(tmp_path):
    rd = RunDir(tmp_path, "single", "mujoco", "ifig", 0)
    rd.save_checkpoint("meta", 10, lambda f: (f / "a.txt").write_text("10"))
    rd.save_checkpoint("meta", 20, lambda f: (f / "a.txt").write_text("20"))
    step, folder, _ = rd.load_checkpoint("meta")
    assert step == 20 and (folder / "a.txt").read_text() == "20"
    assert len(list(rd.checkpoints.glob("meta-*"))) == 1
    # a kill while writing the next checkpoint leaves a staging folder and the old pointer
    (rd.checkpoints / ".meta-000000030.abc").mkdir()
    assert rd.load_checkpoint("meta")[0] == 20
    rd.clean_staging()
    assert not list(rd.checkpoints.glob(".meta-*"))
    atomic_write_json(rd.root / "x.json", {"v": float("nan")})
    assert read_json(rd.root / "x.json") == {"v": None}
    assert json.loads((rd.root / "x.json").read_text()) == {"v": None}


def test_layout_goal_pictures_show_the_current_scene_with_one_object_moved():
    """Each picture is a valid layout of the scene now (landmark where it is) with hand or puck
    moved by at most the goal distance; the training env is not touched."""
    from ifig_bench.methods.ifig import LayoutGoalPictures

    train_env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    picture_env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    pictures = LayoutGoalPictures(picture_env, max_distance=0.15)
    obs, _ = train_env.reset(seed=4)
    state = np.array(obs["state"], np.float64)
    before = train_env.unwrapped.layout.state_vector()
    rng = np.random.default_rng(0)
    moved_kinds = set()
    for _ in range(12):
        image = pictures(state, rng)
        assert image is not None and image.shape == (48, 48, 3) and image.dtype == np.uint8
        shown = np.array(picture_env.unwrapped.layout.state_vector())
        np.testing.assert_allclose(shown[4:6], state[4:6], atol=1e-9)  # the landmark stays
        hand_moved, puck_moved = (np.linalg.norm(shown[k:k + 2] - state[k:k + 2]) for k in (0, 2))
        assert puck_moved <= 0.15 + 1e-6
        moved_kinds.add("puck" if puck_moved > 1e-9 else "hand")
        if puck_moved <= 1e-9:
            assert 0 < hand_moved <= 0.15 + 1e-6
    assert moved_kinds == {"hand", "puck"}
    np.testing.assert_array_equal(train_env.unwrapped.layout.state_vector(), before)
    with pytest.raises(ValueError, match="true state"):
        pictures(None, rng)
    train_env.close()
    picture_env.close()


def test_latent_goal_env_with_goal_pictures_adds_each_goal_to_the_pool(frames):
    from ifig_bench.methods.ifig import LayoutGoalPictures

    picture_env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
    env = _latent_goal_env(frames, goal_pictures=LayoutGoalPictures(picture_env, 0.15))
    vae, pool = env.vae, env.pool
    assert {"_state", "picture_goals", "fallback_goals"} <= set(env.resume_fields)
    for _ in range(3):
        obs, _ = env.reset()
        goal_index = env._goal
        assert goal_index >= len(frames)  # a new picture, not an exploration frame
        np.testing.assert_allclose(obs["desired_goal"], pool.latents[goal_index], atol=1e-6)
        np.testing.assert_allclose(obs["desired_goal"], vae.encode(pool.images[goal_index]), atol=1e-5)
        truncated = False
        while not truncated:
            obs, _, _, truncated, _ = env.step(env.action_space.sample())
    assert env.picture_goals + env.fallback_goals == 3 and env.picture_goals >= 2
    log = env.transition_log()
    assert np.all(log[:, 2] >= len(frames))  # every transition's goal is one of the pictures
    env.close()
    picture_env.close()
