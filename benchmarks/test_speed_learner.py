"""Learner-side speed: a VAE encode of a batch, and one SAC gradient update (batch 64) of every
network the agents train, built exactly as the trainers build them (their configs and
policy_kwargs, on the real wrapped envs of MuJoCo).

The replay buffers are filled with real transitions where that is cheap (the goal-reaching
controllers, which sample through HER, and the flat agents), and for the two goal-choosing
levels (one transition = 25 env steps) with observations drawn from their spaces: an update's
cost does not depend on what the batch holds.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.wrappers import FilterObservation
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.logger import configure

from ifig_bench.vector import make_env

TASK = "multi"
BATCH = 64
ROUNDS = 40


def _learner_info(network: str, parameters: int) -> dict:
    return {"subject": "learner", "operation": "sac_update", "network": network, "parameters": parameters,
            "batch_size": BATCH, "torch_threads": torch.get_num_threads(), "engine": None,
            "sim_seconds_per_call": 0.0, "env_steps_per_call": 0, "frames_per_call": 0}


def _fill_with_samples(model: SAC, count: int) -> None:
    model.set_logger(configure(None, []))  # train() logs; learn() would have set this up
    space, rng = model.observation_space, np.random.default_rng(0)
    space.seed(0)
    model.action_space.seed(0)
    for _ in range(count):
        obs, next_obs = space.sample(), space.sample()
        model.replay_buffer.add(np.array([obs]), np.array([next_obs]), np.array([model.action_space.sample()]),
                                np.array([float(rng.normal())]), np.array([False]), [{}])


def _collect(model: SAC, steps: int) -> None:
    """Real transitions, no update: learning_starts lies beyond them."""
    model.learning_starts = steps + 1
    model.learn(steps)


def _benchmark_update(benchmark, model: SAC, network: str) -> None:
    parameters = int(sum(p.numel() for p in model.policy.parameters()))
    benchmark.extra_info.update(_learner_info(network, parameters))
    before = [p.detach().clone() for p in model.policy.critic.parameters()]
    benchmark.pedantic(lambda: model.train(gradient_steps=1, batch_size=BATCH), rounds=ROUNDS, warmup_rounds=2)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.critic.parameters()))


@pytest.fixture(scope="module")
def image_env():
    env = make_env(TASK, "mujoco", include_image=True)
    yield env
    env.close()


@pytest.fixture(scope="module")
def state_env():
    env = make_env(TASK, "mujoco", include_image=False)
    yield env
    env.close()


@pytest.fixture(scope="module")
def vae_and_frames(image_env):
    from ifig_bench.methods.ifig import IFIGConfig
    from ifig_bench.methods.vae import BetaVAE

    torch.manual_seed(0)
    frames = [image_env.reset(seed=s)[0]["image"] for s in range(8)]
    return BetaVAE(IFIGConfig().vae), np.stack(frames * 32)  # IFIG's VAE; a batch of 256 frames


@pytest.mark.benchmark(group="learner: VAE encode, 256 frames")
def test_vae_encode_batch(benchmark, vae_and_frames):
    vae, frames = vae_and_frames
    parameters = sum(p.numel() for p in vae.parameters())
    benchmark.extra_info.update({**_learner_info(f"beta-VAE encoder (16/32/64, latent {vae.config.latent_dim})",
                                                 parameters),
                                 "operation": "vae_encode", "frames_per_call": len(frames)})
    z = benchmark.pedantic(lambda: vae.encode(frames), rounds=ROUNDS, warmup_rounds=2)
    assert z.shape == (len(frames), vae.config.latent_dim) and np.isfinite(z).all()


@pytest.mark.benchmark(group="learner: one SAC update, batch 64")
def test_sac_update_ifig_controller(benchmark, image_env, vae_and_frames):
    from ifig_bench.methods.ifig import IFIGConfig
    from ifig_bench.methods.skewfit import GoalPool, LatentGoalEnv

    c, (vae, frames) = IFIGConfig(), vae_and_frames
    pool = GoalPool(capacity=1000, latent_dim=c.vae.latent_dim)
    pool.add_many(frames[:8], vae.encode(frames[:8]))
    env = LatentGoalEnv(image_env, vae, pool, seed=0)
    model = SAC("MultiInputPolicy", env, learning_rate=c.learning_rate, batch_size=c.batch_size, tau=c.tau,
                gamma=c.gamma, buffer_size=1000, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition,
                                      "goal_selection_strategy": "future"},
                policy_kwargs={"net_arch": list(c.controller_net)}, seed=0, device="cpu")
    _collect(model, 150)
    _benchmark_update(benchmark, model, "IFIG controller 400-300 (HER)")


@pytest.mark.benchmark(group="learner: one SAC update, batch 64")
def test_sac_update_ifig_meta_controller(benchmark, image_env, vae_and_frames):
    from ifig_bench.methods.ifig import IFIGConfig, meta_controller_env

    c, (vae, _) = IFIGConfig(), vae_and_frames
    d = c.vae.latent_dim
    env = meta_controller_env(image_env, vae, lambda z, goal: np.zeros(2, np.float32), -np.ones(d, np.float32),
                              np.ones(d, np.float32), goal_steps=c.path_length, goals_per_episode=c.goals_per_episode)
    model = SAC("MlpPolicy", env, learning_rate=c.learning_rate, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                buffer_size=1000, policy_kwargs={"net_arch": list(c.meta_net)}, seed=0, device="cpu")
    _fill_with_samples(model, 2 * BATCH)
    _benchmark_update(benchmark, model, "IFIG meta-controller 128-128")


@pytest.mark.benchmark(group="learner: one SAC update, batch 64")
def test_sac_update_gt_flat(benchmark, state_env):
    from ifig_bench.methods.flat_sac import GTFlatConfig, StateInstructionObservation

    c = GTFlatConfig()
    model = SAC("MlpPolicy", StateInstructionObservation(state_env), learning_rate=c.learning_rate,
                batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, buffer_size=1000,
                policy_kwargs={"net_arch": list(c.net_arch)}, seed=0, device="cpu")
    _collect(model, 150)
    _benchmark_update(benchmark, model, "GT Flat 256-256")


@pytest.mark.benchmark(group="learner: one SAC update, batch 64")
def test_sac_update_gt_hier_levels(benchmark, state_env):
    from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer, StateGoalEnv

    c = GTHierConfig()
    low = SAC("MultiInputPolicy", StateGoalEnv(state_env, seed=0), learning_rate=c.learning_rate,
              batch_size=c.batch_size, tau=c.tau, gamma=c.controller_gamma, buffer_size=1000,
              replay_buffer_class=HerReplayBuffer,
              replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition, "goal_selection_strategy": "future"},
              policy_kwargs={"net_arch": list(c.controller_net)}, seed=0, device="cpu")
    _collect(low, 150)
    high = SAC("MlpPolicy", GTHierTrainer(c).goal_choosing_env(state_env, lambda s, g: np.zeros(2, np.float32)),
               learning_rate=c.learning_rate, batch_size=c.batch_size, tau=c.tau, gamma=c.high_gamma, buffer_size=1000,
               policy_kwargs={"net_arch": list(c.high_net)}, seed=0, device="cpu")
    _fill_with_samples(high, 2 * BATCH)

    def both():
        low.train(gradient_steps=1, batch_size=BATCH)
        high.train(gradient_steps=1, batch_size=BATCH)

    parameters = sum(p.numel() for m in (low, high) for p in m.policy.parameters())
    label = "GT Hier. low 256-256 (HER) + high 128-128, one update each"
    benchmark.extra_info.update(_learner_info(label, int(parameters)))
    benchmark.pedantic(both, rounds=ROUNDS, warmup_rounds=2)


@pytest.mark.benchmark(group="learner: one SAC update, batch 64")
def test_sac_update_pixel_flat(benchmark, image_env):
    from ifig_bench.methods.flat_sac import KEYS, PixelFlatConfig

    c = PixelFlatConfig()
    model = SAC("MultiInputPolicy", FilterObservation(image_env, list(KEYS)), learning_rate=c.learning_rate,
                batch_size=c.batch_size, tau=c.tau, gamma=c.gamma, buffer_size=1000,
                policy_kwargs=c.policy_kwargs(), seed=0, device="cpu")
    _collect(model, 100)
    _benchmark_update(benchmark, model, "Pixel Flat CNN 32/64/64 + FC 64-64 (separate extractors)")
