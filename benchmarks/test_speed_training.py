"""Training throughput (issue 14): for each method's main SAC phase, a fixed number of env steps
of our training loop ("ours": FastSAC, FastHerReplayBuffer where the method relabels (IFIG: its
Skew-Fit relabelling, SkewFitReplayBuffer), and the
phase's own per-step logging hook) and of stock SB3 (``SAC.learn()``, HerReplayBuffer where the
method relabels, no callback), on the same env, networks, batch size and update-to-data ratio
(the ``quick`` preset's), SB3's defaults otherwise. Both start from the same seed and a replay
buffer warmed past ``learning_starts``, outside the timing.

Step counts: ``IFIG_BENCH_TRAINING_STEPS`` env steps per call (default 8, so the suite runs in CI
with ``--benchmark-disable``) and ``IFIG_BENCH_TRAINING_ROUNDS`` calls (default 1); the figures in
docs/results/speed.md used 400 and 3. ``python -m ifig_bench speed --json FILE`` prints env
steps/s per method and the ratio ours / stock.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from gymnasium.wrappers import FilterObservation, TransformReward
from stable_baselines3 import SAC, HerReplayBuffer

from ifig_bench.experiment.presets import PRESETS
from ifig_bench.experiment.run_dir import CurveLog
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.fast_sac import FastHerReplayBuffer, FastSAC, fast_float32_matmul
from ifig_bench.methods.sac import NonFiniteGuard, step_logger, utd_schedule

TASK = "single"
STEPS = int(os.environ.get("IFIG_BENCH_TRAINING_STEPS", "8"))
ROUNDS = int(os.environ.get("IFIG_BENCH_TRAINING_ROUNDS", "1"))
#: Env steps before the timed calls: LEARNING_STARTS random ones (past the first 25-step goal
#: path, so HER can sample), then updates.
WARM_UP, LEARNING_STARTS = 40, 30
QUICK = PRESETS["quick"]


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix(self, **kwargs):
        pass


def _sac(impl: str, policy: str, env, *, utd: float, her: bool, config, gamma: float, net, buffer_size: int,
         policy_kwargs=None, learning_rate=None, batch_size=None, our_buffer=None, matmul_precision="ieee"):
    """``our_buffer``: (class, extra kwargs) of the method's own relabelling buffer for "ours"
    (IFIG: Skew-Fit's); stock SB3 gets HerReplayBuffer's "future" relabelling, its only kind.
    ``matmul_precision``: the phase's own (FastSAC's; IFIG's controller: fast_float32_matmul())."""
    cls = FastSAC if impl == "ours" else SAC
    train_freq, gradient_steps = utd_schedule(utd)
    extra = {"matmul_precision": matmul_precision} if impl == "ours" else {}
    if her:
        her_kwargs = {"n_sampled_goal": config.her_goals_per_transition, "goal_selection_strategy": "future"}
        buffer, own = our_buffer or (FastHerReplayBuffer, {})
        extra |= {"replay_buffer_class": buffer if impl == "ours" else HerReplayBuffer,
                  "replay_buffer_kwargs": {**her_kwargs, **own} if impl == "ours" else her_kwargs}
    return cls(policy, env, learning_rate=learning_rate or config.learning_rate, buffer_size=buffer_size,
               learning_starts=LEARNING_STARTS, batch_size=batch_size or config.batch_size, tau=config.tau,
               gamma=gamma,
               train_freq=train_freq, gradient_steps=gradient_steps,
               policy_kwargs=policy_kwargs or {"net_arch": list(net)}, seed=0, device="cpu", verbose=0, **extra)


def _gt_flat(impl, tmp_path):
    from ifig_bench.methods.flat_sac import GTFlatConfig, StateInstructionObservation

    c = GTFlatConfig()
    env = TransformReward(StateInstructionObservation(make_env(TASK, "mujoco", False)), lambda r: c.reward_scale * r)
    b = QUICK.budget("gt-flat")
    model = _sac(impl, "MlpPolicy", env, utd=b.utd, her=False, config=c, gamma=c.gamma, net=c.net_arch,
                 buffer_size=b.replay_capacity)
    return model, env, _episode_hook(tmp_path, c.reward_scale)


def _gt_hier_controller(impl, tmp_path):
    from ifig_bench.methods.gt_hier import GTHierConfig, StateGoalEnv

    c = GTHierConfig()
    env = StateGoalEnv(make_env(TASK, "mujoco", False), seed=0, path_length=c.path_length,
                       paths_per_reset=c.goals_per_episode, max_goal_distance=c.controller_goal_distance)
    b = QUICK.budget("gt-hier").controller
    model = _sac(impl, "MultiInputPolicy", env, utd=b.utd, her=True, config=c, gamma=c.controller_gamma,
                 net=c.controller_net, buffer_size=b.replay_capacity)
    return model, env, _episode_hook(tmp_path, 1.0, lambda info: {"final_distance": info.get("distance")})


def _ifig_skewfit(impl, tmp_path):
    from ifig_bench.methods.ifig import IFIGConfig, LayoutGoalPictures, path_logger
    from ifig_bench.methods.skewfit import GoalPool, LatentGoalEnv, SkewFitReplayBuffer
    from ifig_bench.methods.vae import BetaVAE

    c = IFIGConfig()
    base = make_env(TASK, "mujoco", True)
    torch.manual_seed(0)
    vae = BetaVAE(c.vae)
    frames = np.stack([base.reset(seed=s)[0]["image"] for s in range(16)])
    pool = GoalPool(capacity=10_000, latent_dim=c.vae.latent_dim, alpha=c.skew_alpha)
    pool.add_many(frames, vae.encode(frames))
    pool.update_weights(np.random.default_rng(0))
    # the phase's own goal source (both impls share the env: what is compared is the learner)
    pictures = (LayoutGoalPictures(make_env(TASK, "mujoco", True), c.controller_goal_distance)
                if c.controller_goals == "layout" else None)
    env = LatentGoalEnv(base, vae, pool, seed=0, path_length=c.path_length, paths_per_reset=c.goals_per_episode,
                        goal_pictures=pictures)
    b = QUICK.budget("ifig").controller  # the Skew-Fit phase's buffer holds the whole phase
    model = _sac(impl, "MultiInputPolicy", env, utd=b.utd, her=True, config=c, gamma=c.gamma,
                 net=c.controller_net, buffer_size=b.steps + 1, learning_rate=c.controller_learning_rate,
                 batch_size=c.controller_batch_size,
                 our_buffer=(SkewFitReplayBuffer, {"rollout_fraction": c.relabel_rollout_fraction,
                                                   "prior_fraction": c.relabel_prior_fraction}),
                 matmul_precision=fast_float32_matmul())
    return model, env, NonFiniteGuard(path_logger(env, CurveLog(tmp_path / "controller.csv", "env_step"), _NoBar()))


def _pixel_flat(impl, tmp_path):
    from ifig_bench.methods.flat_sac import KEYS, PixelFlatConfig

    c = PixelFlatConfig()
    env = FilterObservation(make_env(TASK, "mujoco", True), list(KEYS))
    # a buffer just big enough (its size does not change a plain buffer's sampling cost; 50k images would be 0.7 GB)
    model = _sac(impl, "MultiInputPolicy", env, utd=QUICK.budget("pixel-flat").utd, her=False, config=c,
                 gamma=c.gamma, net=c.net_arch, buffer_size=WARM_UP + STEPS * (ROUNDS + 1) + 1,
                 policy_kwargs=c.policy_kwargs())
    return model, env, _episode_hook(tmp_path, 1.0)


def _episode_hook(tmp_path, return_scale, episode_fields=None):
    kwargs = {"episode_fields": episode_fields} if episode_fields else {}
    log, _ = step_logger(CurveLog(tmp_path / "curve.csv", "env_step"), CurveLog(tmp_path / "losses.csv", "env_step"),
                         _NoBar(), return_scale=return_scale, **kwargs)
    return NonFiniteGuard(log)


#: method -> (phase, builder, update-to-data ratio at quick)
CASES = {
    "gt-flat": ("train", _gt_flat, QUICK.budget("gt-flat").utd),
    "gt-hier": ("controller", _gt_hier_controller, QUICK.budget("gt-hier").controller.utd),
    "ifig": ("skewfit", _ifig_skewfit, QUICK.budget("ifig").controller.utd),
    "pixel-flat": ("train", _pixel_flat, QUICK.budget("pixel-flat").utd),
}


@pytest.mark.benchmark(group="training: env steps of a training loop")
@pytest.mark.parametrize("impl", ["ours", "stock-sb3"])
@pytest.mark.parametrize("method", list(CASES))
def test_training_loop(benchmark, method, impl, tmp_path):
    phase, build, utd = CASES[method]
    model, env, callback = build(impl, tmp_path)
    assert isinstance(model, FastSAC) == (impl == "ours")
    try:
        model.learn(WARM_UP, callback=callback if impl == "ours" else None)
        updates_before = model._n_updates
        benchmark.extra_info.update({
            "subject": "training", "operation": "train_loop", "method": method, "phase": phase, "impl": impl,
            "env_steps_per_call": STEPS, "updates_per_call": STEPS * utd, "batch_size": model.batch_size,
            "torch_threads": torch.get_num_threads(), "engine": "mujoco",
            "matmul_precision": getattr(model, "matmul_precision", "ieee")})
        benchmark.pedantic(lambda: model.learn(STEPS, reset_num_timesteps=False,
                                               callback=callback if impl == "ours" else None),
                           rounds=ROUNDS, warmup_rounds=0)
        assert model.num_timesteps >= WARM_UP + STEPS
        assert model._n_updates > updates_before or STEPS * utd < 1
    finally:
        env.close()
