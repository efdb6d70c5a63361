"""The env side of exact resume (ifig_bench/methods/resume.py), without training: every training
env chain of the suite, stopped at an arbitrary step (mid-episode, mid-path), captured, pickled
and restored into a fresh chain of fresh envs, goes on exactly as the original: the same
observations, rewards and ends for the same actions, its generators in the same state.
(The whole runs, killed and resumed: tests/test_resume_identity.py.)"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from backends.registry import available_backends
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, STATE_INSTRUCTION, STATE_INSTRUCTION_GOAL
from ifig_bench.methods.goal_choosing import AbsoluteGoals, GoalChoosingEnv
from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer, StateGoalEnv
from ifig_bench.methods.ifig import IFIGConfig, meta_controller_env
from ifig_bench.methods.instruction_relabel import StartLayoutInfo
from ifig_bench.methods.resume import EpisodeLog, capture_chain, restore_chain, supports_exact_resume
from ifig_bench.methods.skewfit import GoalPool, LatentGoalEnv
from ifig_bench.methods.vae import BetaVAE


def _toward(code, goal):
    """A scripted controller for the goal-choosing level: the hand toward the goal's first two numbers."""
    return np.clip(10.0 * (np.asarray(goal[:2]) - np.asarray(code[:2])), -1, 1).astype(np.float32)


def _state_goal(image: bool):
    return StateGoalEnv(EpisodeLog(make_env("single", "mujoco", image)), seed=3)


def _goal_choosing(image: bool, context: str = "none", relabel: float = 0.0):
    trainer = GTHierTrainer(GTHierConfig(high_context=context, high_instruction_relabel_fraction=relabel))
    return trainer.goal_choosing_env(EpisodeLog(make_env("single", "mujoco", False)), _toward)


def _latent(image: bool):
    vae = BetaVAE()
    vae.eval()
    pool = GoalPool(2_000)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (16, 48, 48, 3), dtype=np.uint8)
    pool.add_many(frames, vae.encode(frames))
    return LatentGoalEnv(EpisodeLog(make_env("single", "mujoco", True)), vae, pool, seed=3)


def _meta(image: bool):
    """IFIG's meta-controller env: a VAE encoder and start-anchored latent goals (the start code is
    part of what a checkpoint stores). The same VAE weights in both chains, as a loaded checkpoint's."""
    torch.manual_seed(0)
    vae = BetaVAE()
    vae.eval()
    low, high = -np.ones(6, np.float32), np.ones(6, np.float32)
    return meta_controller_env(EpisodeLog(make_env("single", "mujoco", True)), vae,
                               lambda z, goal: np.clip(10 * (goal[:2] - z[:2]), -1, 1), low, high,
                               goal_map=IFIGConfig().goal_map(low, high))


def _flat(observation, backend: str = "mujoco"):
    return lambda image: observation.wrap(EpisodeLog(make_env("single", backend, observation.needs_images)))


#: name -> (chain factory, steps before the capture, steps after).
CHAINS = {
    "gt-flat": (_flat(STATE_INSTRUCTION), 255, 250),
    "gt-flat-goal": (_flat(STATE_INSTRUCTION_GOAL), 40, 30),
    "gt-flat-relabel": (lambda image: StartLayoutInfo(_flat(STATE_INSTRUCTION)(image)), 255, 250),
    "pixel-flat": (_flat(IMAGE_INSTRUCTION), 30, 20),
    "gt-hier controller (StateGoalEnv)": (_state_goal, 37, 230),
    "goal choosing (GoalChoosingEnv)": (_goal_choosing, 4, 8),
    "goal choosing, start context": (lambda image: _goal_choosing(image, "start"), 4, 8),
    "goal choosing, goal context": (lambda image: _goal_choosing(image, "goal"), 4, 8),
    "goal choosing, paths recorded (GT Hier + relabel)": (lambda image: _goal_choosing(image, relabel=0.8), 4, 8),
    "IFIG meta-controller, start-anchored latent goals": (_meta, 4, 8),
}


def _roll(env, rng, steps: int) -> list:
    out = []
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        observation, reward, terminated, truncated, _ = env.step(action)
        out.append((observation, reward, terminated, truncated))
        if terminated or truncated:
            out.append((env.reset()[0], None, None, None))
    return out


def _same(a, b) -> bool:
    """Equal values, nested (dicts, sequences, arrays, numbers, strings)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


def _check(make, before: int, after: int) -> None:
    original = make(False)
    original.reset(seed=1)
    rng = np.random.default_rng(7)
    _roll(original, rng, before)
    saved = pickle.loads(pickle.dumps(capture_chain(original)))
    actions_state, counted = rng.bit_generator.state, original.unwrapped.timing["steps"]
    expected = _roll(original, rng, after)
    counted = original.unwrapped.timing["steps"] - counted

    fresh = make(False)
    restore_chain(fresh, saved)
    fresh.reset(seed=12345)  # the seed SB3's VecEnv passes after a load: ignored by a restoring chain
    rng.bit_generator.state = actions_state
    got = _roll(fresh, rng, after)
    assert len(got) == len(expected)
    for k, (e, g) in enumerate(zip(expected, got)):
        assert _same(e[0], g[0]) and e[1:] == g[1:], f"step {k} after the restore differs"
    assert fresh.unwrapped.np_random.bit_generator.state == original.unwrapped.np_random.bit_generator.state
    assert fresh.unwrapped.timing["steps"] == counted  # the replay is not counted as the run's env steps
    for (_, _, a), (_, _, b) in zip(capture_chain(original), capture_chain(fresh)):
        assert _same(a, b)
    original.close()
    fresh.close()


@pytest.mark.parametrize("name", list(CHAINS))
def test_a_restored_env_chain_goes_on_as_the_original(name):
    make, before, after = CHAINS[name]
    _check(make, before, after)


@pytest.mark.parametrize("backend", [b for b in available_backends() if b != "mujoco"])
def test_the_replay_repeats_the_episode_on_every_engine(backend):
    """The other engines repeat an episode as exactly as MuJoCo (the replay relies on it)."""
    _check(_flat(STATE_INSTRUCTION, backend), 30, 20)


def test_a_replay_that_does_not_end_in_the_stored_state_warns():
    original = _flat(STATE_INSTRUCTION)(False)
    original.reset(seed=1)
    _roll(original, np.random.default_rng(7), 5)
    saved = capture_chain(original)
    saved[-1][2]["state"] = saved[-1][2]["state"] + 0.01  # as if the engine had not repeated itself
    fresh = _flat(STATE_INSTRUCTION)(False)
    restore_chain(fresh, saved)
    with pytest.warns(RuntimeWarning, match="did not end in the state it stored"):
        fresh.reset()


def test_latent_goal_env_restores_without_adding_frames():
    original = _latent(True)
    original.reset(seed=1)
    rng = np.random.default_rng(7)
    _roll(original, rng, 27)  # mid-path (25 steps a path)
    saved = pickle.loads(pickle.dumps(capture_chain(original)))
    size, weights, state = original.pool.size, original.pool.weights.copy(), rng.bit_generator.state
    expected = _roll(original, rng, 12)

    fresh = LatentGoalEnv(EpisodeLog(make_env("single", "mujoco", True)), original.vae, GoalPool(2_000), seed=99)
    fresh.pool.load_state({"images": original.pool.images[:size], "latents": original.pool.latents[:size]})
    fresh.pool._weights = weights  # as IFIG's checkpoint stores them
    restore_chain(fresh, saved)
    fresh.reset()
    assert fresh.pool.size == size  # the replayed frames are in the pool already
    rng.bit_generator.state = state
    got = _roll(fresh, rng, 12)
    assert all(_same(e[0], g[0]) and e[1:] == g[1:] for e, g in zip(expected, got))
    assert fresh.pool.size == original.pool.size


def test_a_chain_without_episode_log_or_of_other_wrappers_is_refused():
    bare = StateGoalEnv(make_env("single", "mujoco", False))
    bare.reset(seed=0)
    assert not supports_exact_resume(bare)
    with pytest.raises(RuntimeError, match="EpisodeLog"):
        capture_chain(bare)
    flat = _flat(STATE_INSTRUCTION)(False)
    flat.reset(seed=0)
    with pytest.raises(RuntimeError, match="wrappers"):
        restore_chain(_state_goal(False), capture_chain(flat))


def test_goal_choosing_env_is_resumable_with_absolute_goals_too():
    def make(image):
        return GoalChoosingEnv(EpisodeLog(make_env("single", "mujoco", False)), lambda o: np.asarray(o["state"]),
                               _toward, AbsoluteGoals(-np.ones(6), np.ones(6)),
                               STATE_INSTRUCTION.policy_space("single"))
    _check(make, 4, 9)
