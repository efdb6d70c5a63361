"""FastSAC and FastHerReplayBuffer against SB3's own SAC and HerReplayBuffer: the same seed gives
bit-identical parameters, optimiser states, replay buffers and losses, and the same HER batches
(indices, relabelled goals, rewards), on small toy envs (no engine) so the tests take seconds."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from ifig_bench.methods.fast_sac import FastHerReplayBuffer, FastSAC, bf16_mode_rounds


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as the runner trains (two threads on the shared cores are many times slower)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


class PointEnv(gym.Env):
    """A 2-d point pushed by its action, reward minus the distance to a fixed target; 12-step episodes."""

    observation_space = spaces.Box(-5.0, 5.0, (4,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, self.np_random.uniform(-1, 1, 2)
        return self._obs(), {}

    def _obs(self):
        return np.concatenate([self.x, [0.5, -0.5]]).astype(np.float32)

    def step(self, action):
        self.t += 1
        self.x = np.clip(self.x + 0.1 * np.asarray(action), -4, 4)
        return self._obs(), -float(np.linalg.norm(self.x - [0.5, -0.5])), False, self.t >= 12, {}


class PointGoalEnv(gym.Env):
    """A goal-conditioned point (dict observation, compute_reward), 10-step episodes."""

    observation_space = spaces.Dict({k: spaces.Box(-5.0, 5.0, (2,), np.float32)
                                     for k in ("observation", "achieved_goal", "desired_goal")})
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x, self.g = 0, self.np_random.uniform(-1, 1, 2), self.np_random.uniform(-1, 1, 2)
        return self._obs(), {}

    def _obs(self):
        return {"observation": self.x.astype(np.float32), "achieved_goal": self.x.astype(np.float32),
                "desired_goal": self.g.astype(np.float32)}

    def step(self, action):
        self.t += 1
        self.x = np.clip(self.x + 0.2 * np.asarray(action), -4, 4)
        reward = float(self.compute_reward(self.x, self.g, {}))
        return self._obs(), reward, False, self.t >= 10, {}

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)


def _assert_same_model(a: SAC, b: SAC) -> None:
    for (name, p), q in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert torch.equal(p, q), name
    for opt_a, opt_b in ((a.actor.optimizer, b.actor.optimizer), (a.critic.optimizer, b.critic.optimizer),
                         (a.ent_coef_optimizer, b.ent_coef_optimizer)):
        if opt_a is None:
            assert opt_b is None
            continue
        for sa, sb in zip(opt_a.state.values(), opt_b.state.values()):
            for key in sa:
                assert torch.equal(sa[key], sb[key]), key
    if a.log_ent_coef is not None:
        assert torch.equal(a.log_ent_coef, b.log_ent_coef)
    assert a.logger.name_to_value == b.logger.name_to_value
    assert a.num_timesteps == b.num_timesteps and a._n_updates == b._n_updates


def _buffers_equal(a, b) -> None:
    for name in ("actions", "rewards", "dones"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    obs_a, obs_b = a.observations, b.observations
    if isinstance(obs_a, dict):
        for key in obs_a:
            assert np.array_equal(obs_a[key], obs_b[key]), key
    else:
        assert np.array_equal(obs_a, obs_b)


def _train_pair(cls_env, steps, **kwargs):
    kwargs.setdefault("buffer_size", 1000)
    models = []
    for cls, buffer in ((SAC, HerReplayBuffer), (FastSAC, FastHerReplayBuffer)):
        torch.manual_seed(0)
        extra = {}
        if cls_env is PointGoalEnv:
            extra = {"replay_buffer_class": buffer,
                     "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"}}
        policy = "MultiInputPolicy" if cls_env is PointGoalEnv else "MlpPolicy"
        model = cls(policy, cls_env(), learning_starts=30, batch_size=16, policy_kwargs={"net_arch": [32, 32]},
                    seed=3, device="cpu", **extra, **kwargs)
        model.learn(steps)
        models.append(model)
    return models


@pytest.mark.parametrize("kwargs", [{}, {"train_freq": 2, "gradient_steps": 3}, {"ent_coef": 0.1},
                                    {"train_freq": 4, "gradient_steps": 1, "target_update_interval": 2}])
def test_fast_sac_is_bit_identical_to_sb3(kwargs):
    stock, fast = _train_pair(PointEnv, 150, **kwargs)
    _assert_same_model(stock, fast)
    _buffers_equal(stock.replay_buffer, fast.replay_buffer)


def test_fast_sac_with_her_is_bit_identical_to_sb3():
    # 130 steps in a 64-slot buffer: episodes are overwritten, the valid-index cache must follow
    stock, fast = _train_pair(PointGoalEnv, 130, buffer_size=64)
    _assert_same_model(stock, fast)
    _buffers_equal(stock.replay_buffer, fast.replay_buffer)
    assert np.array_equal(stock.replay_buffer.ep_length, fast.replay_buffer.ep_length)


def test_fast_sac_saves_and_loads_as_sb3(tmp_path):
    _, fast = _train_pair(PointGoalEnv, 60)
    fast.save(tmp_path / "fast.zip")
    fast.save_replay_buffer(tmp_path / "buffer.pkl")
    for cls in (SAC, FastSAC):
        loaded = cls.load(tmp_path / "fast.zip", env=PointGoalEnv(), device="cpu")
        loaded.load_replay_buffer(tmp_path / "buffer.pkl")
        for p, q in zip(fast.policy.parameters(), loaded.policy.parameters()):
            assert torch.equal(p, q)
        loaded.learn(20, reset_num_timesteps=False)  # trains on after loading
    restored = pickle.loads(pickle.dumps(fast.policy))  # the policy pickles as it is
    assert all(torch.equal(p, q) for p, q in zip(fast.policy.parameters(), restored.parameters()))
    stock = SAC("MlpPolicy", PointEnv(), buffer_size=100, learning_starts=10, policy_kwargs={"net_arch": [8]}, seed=0,
                device="cpu")
    stock.save(tmp_path / "stock.zip")
    assert isinstance(FastSAC.load(tmp_path / "stock.zip", device="cpu"), FastSAC)


def _her_buffer(cls, size: int, n_goals: int = 4, strategy: str = "future"):
    env = DummyVecEnv([PointGoalEnv])
    return cls(size, env.observation_space, env.action_space, env=env, n_sampled_goal=n_goals,
               goal_selection_strategy=strategy, device="cpu")


def _fill(buffers, steps: int, seed: int = 0) -> None:
    """The same random transitions, 10-step episodes, into every buffer."""
    rng = np.random.default_rng(seed)
    for t in range(steps):
        obs = {k: rng.normal(size=(1, 2)).astype(np.float32) for k in ("observation", "achieved_goal", "desired_goal")}
        nxt = {k: rng.normal(size=(1, 2)).astype(np.float32) for k in ("observation", "achieved_goal", "desired_goal")}
        action, reward = rng.uniform(-1, 1, (1, 2)).astype(np.float32), rng.normal(size=1).astype(np.float32)
        done = np.array([(t + 1) % 10 == 0])
        for buffer in buffers:
            buffer.add(obs, nxt, action, reward, done, [{}])


def _assert_same_sample(a, b) -> None:
    for key in a.observations:
        assert torch.equal(a.observations[key], b.observations[key]), key
        assert torch.equal(a.next_observations[key], b.next_observations[key]), key
    for name in ("actions", "rewards", "dones"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
        assert getattr(a, name).dtype == getattr(b, name).dtype


@pytest.mark.parametrize("strategy, n_goals", [("future", 4), ("final", 2), ("episode", 1), ("future", 0)])
def test_her_buffer_samples_what_sb3_samples(strategy, n_goals):
    stock = _her_buffer(HerReplayBuffer, 57, n_goals, strategy)
    fast = _her_buffer(FastHerReplayBuffer, 57, n_goals, strategy)
    for steps in (23, 40, 75):  # not full; wrapped around (episodes overwritten, one cut mid-way)
        _fill((stock, fast), steps, seed=steps)
        assert np.array_equal(fast.valid_indices(), np.flatnonzero(stock.ep_length > 0))
        for seed in range(3):
            np.random.seed(seed)
            a = stock.sample(32)
            np.random.seed(seed)
            b = fast.sample(32)
            _assert_same_sample(a, b)
    # virtual rewards are recomputed from the relabelled goals
    if n_goals:
        np.random.seed(9)
        b = fast.sample(32)
        goals, achieved = b.next_observations["desired_goal"].numpy(), b.next_observations["achieved_goal"].numpy()
        n_virtual = int(fast.her_ratio * 32)
        expected = -np.linalg.norm(achieved - goals, axis=-1)[32 - n_virtual:]
        assert np.allclose(b.rewards.numpy()[32 - n_virtual:, 0], expected, atol=1e-6)


def test_her_buffer_cache_survives_pickling_and_truncation():
    stock, fast = _her_buffer(HerReplayBuffer, 100), _her_buffer(FastHerReplayBuffer, 100)
    _fill((stock, fast), 35)  # half an episode unfinished
    fast.valid_indices()
    fast = pickle.loads(pickle.dumps(fast))
    stock = pickle.loads(pickle.dumps(stock))
    env = DummyVecEnv([PointGoalEnv])
    for buffer in (stock, fast):
        buffer.set_env(env)
        with pytest.warns(UserWarning):
            buffer.truncate_last_trajectory()
    assert np.array_equal(fast.valid_indices(), np.flatnonzero(stock.ep_length > 0))
    assert fast.valid_indices().size == 35
    np.random.seed(1)
    a = stock.sample(16)
    np.random.seed(1)
    _assert_same_sample(a, fast.sample(16))


def test_foreach_adam_is_bit_identical_on_cpu():
    """FastSAC relies on it (fast_sac.py); if a torch upgrade breaks it, this says so."""
    results = []
    for foreach in (False, True):
        torch.manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.ReLU(), torch.nn.Linear(64, 1))
        opt = torch.optim.Adam(net.parameters(), lr=1e-3, foreach=foreach)
        gen = torch.Generator().manual_seed(1)
        for _ in range(50):
            loss = net(torch.randn(16, 6, generator=gen)).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        results.append([p.detach().clone() for p in net.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*results))



def test_matmul_precision_rejects_an_unknown_value():
    with pytest.raises(ValueError, match="'fp8'.*allowed: ieee, bf16"):
        FastSAC("MlpPolicy", PointEnv(), matmul_precision="fp8", device="cpu")


def _train_with(precision: str) -> FastSAC:
    torch.manual_seed(0)
    model = FastSAC("MlpPolicy", PointEnv(), learning_starts=30, batch_size=128, buffer_size=1000, seed=3,
                    policy_kwargs={"net_arch": [400, 300]}, device="cpu", matmul_precision=precision)
    model.learn(90)
    return model


def test_bf16_matmul_precision_trains_as_float32_and_saves_as_sb3(tmp_path):
    before = torch.backends.mkldnn.matmul.fp32_precision
    exact, fast = _train_with("ieee"), _train_with("bf16")
    assert torch.backends.mkldnn.matmul.fp32_precision == before  # the process-wide setting is restored
    tolerance = 0.05 if bf16_mode_rounds() else 1e-4  # float32-grade sums where inputs are not rounded
    assert np.allclose(exact.replay_buffer.actions, fast.replay_buffer.actions, atol=tolerance)
    pairs = list(zip(exact.policy.parameters(), fast.policy.parameters()))
    for p, q in pairs:
        assert torch.isfinite(q).all() and torch.allclose(p, q, atol=tolerance)
    if torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported():
        assert any(not torch.equal(p, q) for p, q in pairs), "the oneDNN route was not taken"
    fast.save(tmp_path / "fast.zip")
    assert FastSAC.load(tmp_path / "fast.zip", device="cpu").matmul_precision == "bf16"
    assert SAC.load(tmp_path / "fast.zip", device="cpu").policy is not None  # still SB3's checkpoint
    assert FastSAC.load(tmp_path / "fast.zip", device="cpu", custom_objects={"matmul_precision": "ieee"}
                        ).matmul_precision == "ieee"


def test_fast_float32_matmul_is_exact_grade_wherever_it_is_chosen():
    from ifig_bench.methods.fast_sac import fast_float32_matmul

    choice = fast_float32_matmul()
    assert choice in ("ieee", "bf16")
    assert (choice == "bf16") == (torch.ops.mkldnn._is_mkldnn_bf16_supported() and not bf16_mode_rounds())
