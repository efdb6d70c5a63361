"""GT Hierarchical (the paper's third baseline): IFIG's two-level structure on ground truth.

Phases, each resumable (ifig_bench/methods/sac.py):

1. ``controller``: a task-agnostic goal-reaching controller in state space. SB3 SAC (MLP 128)
   with HerReplayBuffer ("future" relabelling) on :class:`StateGoalEnv`: observation
   ``{observation: s, achieved_goal: s, desired_goal: s_g}`` with 6-d goal states, reward
   ``-|s' - s_g|``, 25-step paths, the task env reset every 10 paths (250 steps). It never sees the
   instruction or the task reward.
2. ``high``: the high level, SB3 SAC (MLP 256) on IFIG's goal-choosing MDP
   (:class:`~ifig_bench.methods.goal_choosing.GoalChoosingEnv`) with the ground-truth state as its
   encoder: observation [state; L(l)], action a 6-d goal state, one step = 25 frozen-controller
   steps toward it with the summed task reward, 10 goals per episode.

Hand-written: :class:`StateGoalEnv`, the ground-truth twin of IFIG's ``LatentGoalEnv``
(ifig_bench/methods/skewfit.py), which reads images through the VAE and keeps a Skew-Fit frame
pool.

Training goals of the controller: uniform in the box the states occupy (hand workspace x the task's
sampling region of object A x that of object B), the same box the high level's goals live in.
Coordinates the hand cannot change (the landmark) make part of such a goal unreachable; HER's
relabelled goals (4 of every 5 samples) come from states actually reached and carry the real
landmark position, and the high level learns to ask for it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.buffers import DictReplayBuffer

from ifig_bench.methods.budgets import GTHierBudget
from ifig_bench.methods.flat_sac import state_instruction_space
from ifig_bench.methods.goal_choosing import (
    CONTROLLER_PATH_LENGTH, GOALS_PER_EPISODE, GoalChoosingEnv, GoalReachingController, HierarchicalPolicy,
)
from ifig_bench.methods.sac import per_task, sac_counts, sac_policy, train_sac_phase, utd_schedule
from tasks import spec

PROBE_SEEDS = tuple(range(900, 908))
STATE_DIM = 6


def state_goal_box(task: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of 6-d states [hand; A; B]: the hand workspace and the objects' sampling regions."""
    boxes = [spec.HAND_WORKSPACE] + [spec.get_task(task).sampling_regions[o] for o in spec.get_task(task).objects]
    low = np.array([[b.x_min, b.y_min] for b in boxes], np.float32).reshape(-1)
    high = np.array([[b.x_max, b.y_max] for b in boxes], np.float32).reshape(-1)
    return low, high


def state_reward(achieved, desired) -> np.ndarray:
    """-|s - s_g| (Euclidean over the 6-d state), batched over leading axes."""
    return -np.linalg.norm(np.asarray(achieved, np.float32) - np.asarray(desired, np.float32), axis=-1).astype(np.float32)


class StateGoalEnv(gym.Wrapper):
    """The controller's MDP on the ground-truth state (SB3's goal-env convention, for HER)."""

    def __init__(self, env: gym.Env, *, seed: int = 0, path_length: int = CONTROLLER_PATH_LENGTH,
                 paths_per_reset: int = GOALS_PER_EPISODE):
        super().__init__(env)
        self.low, self.high = state_goal_box(env.unwrapped.task)
        box = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        self.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = env.action_space
        self.path_length, self.paths_per_reset = path_length, paths_per_reset
        self.rng = np.random.default_rng(seed)
        self._needs_reset, self._paths, self._t = True, 0, 0
        self._s = self._goal = None

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self._s.copy(), "achieved_goal": self._s.copy(), "desired_goal": self._goal.copy()}

    def reset(self, *, seed=None, options=None):
        if self._needs_reset or self._paths >= self.paths_per_reset:
            obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)) if seed is None else seed)
            self._s = np.asarray(obs["state"], np.float32)
            self._needs_reset, self._paths = False, 0
        self._goal = self.rng.uniform(self.low, self.high).astype(np.float32)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)  # task reward and success ignored
        self._s = np.asarray(obs["state"], np.float32)
        self._t += 1
        distance = float(np.linalg.norm(self._s - self._goal))
        done = self._t >= self.path_length or terminated or truncated
        if terminated or truncated:
            self._needs_reset = True
        if done:
            self._paths += 1
        # no terminal state in the goal-reaching MDP: every end is a time limit
        return self._obs(), -distance, False, bool(done), {"distance": distance,
                                                           "physics_fault": bool(info.get("physics_fault", False))}

    def compute_reward(self, achieved_goal, desired_goal, info):
        return state_reward(achieved_goal, desired_goal)


def ground_truth(observation) -> np.ndarray:
    """The goal-choosing level's view of an observation: the 6-d state."""
    return observation["state"]


@dataclass(frozen=True)
class GTHierConfig:
    """GT Hierarchical's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted."""

    #: TASK_SPEC: low level MLP 128 (one hidden layer: the spec writes deeper nets layer by
    #: layer, "400-300").
    controller_net: tuple[int, ...] = (128,)
    #: TASK_SPEC: high level MLP 256 (one hidden layer).
    high_net: tuple[int, ...] = (256,)
    #: TASK_SPEC: SAC lr 5e-3 (both levels).
    learning_rate: float = 5e-3
    #: TASK_SPEC: batch 64 (both levels).
    batch_size: int = 64
    #: Discount. Not in the TASK_SPEC for the baselines; IFIG's value.
    gamma: float = 0.99
    #: Target network update rate. Not in the TASK_SPEC for the baselines; IFIG's value.
    tau: float = 0.005
    #: HER: relabelled goals per real transition, from the trajectory's future (as IFIG).
    her_goals_per_transition: int = 4
    #: TASK_SPEC: 25 controller steps per goal.
    path_length: int = CONTROLLER_PATH_LENGTH
    #: TASK_SPEC: 10 goals per episode.
    goals_per_episode: int = GOALS_PER_EPISODE

    def to_dict(self) -> dict:
        return asdict(self)


class GTHierTrainer:
    name = "gt-hier"
    phases = ("controller", "high")
    needs_images = False
    controller_file, high_file = "controller.zip", "high_level.zip"

    def __init__(self, config: GTHierConfig = GTHierConfig()):
        self.config = config

    def parameter_counts(self, task: str) -> dict:
        box = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        controller = sac_policy(spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box}),
                                spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), np.float32),
                                {"net_arch": list(self.config.controller_net)}, multi_input=True)
        low, high = state_goal_box(task)
        high_level = sac_policy(state_instruction_space(task), spaces.Box(low, high, dtype=np.float32),
                                {"net_arch": list(self.config.high_net)})
        out = {"controller": sac_counts(controller), "high_level": sac_counts(high_level)}
        out["trained_total"] = out["controller"]["trained_total"] + out["high_level"]["trained_total"]
        return out

    def hyperparameters(self) -> dict:
        return {**self.config.to_dict(), "parameter_counts": per_task(self.parameter_counts)}

    def plan(self, budget: GTHierBudget) -> list[dict]:
        c = self.config
        return [
            {"phase": "controller", "env_steps": budget.controller.steps, "updates": {"sac_128_128": budget.controller.updates()}},
            {"phase": "high", "env_steps": budget.high.steps * c.path_length, "updates": {"sac_128_128": budget.high.updates()}},
        ]

    def run_phase(self, phase: str, ctx) -> None:
        getattr(self, f"_phase_{phase}")(ctx)

    def _phase_controller(self, ctx) -> None:
        c, p = self.config, ctx.budget.controller
        torch.manual_seed(ctx.seed)
        base = ctx.make_env(include_image=False)
        low, high = state_goal_box(ctx.task)
        rng = np.random.default_rng([ctx.seed, 11])
        probe = []
        for s in PROBE_SEEDS:
            state = np.asarray(base.reset(seed=s)[0]["state"], np.float32)
            probe.append({"observation": state, "achieved_goal": state,
                          "desired_goal": rng.uniform(low, high).astype(np.float32)})
        resume = ctx.resume_point()
        env = StateGoalEnv(base, seed=int(np.random.default_rng([ctx.seed, 12, 0 if resume is None else resume[0]]).integers(2**31)),
                           path_length=c.path_length, paths_per_reset=c.goals_per_episode)
        train_freq, gradient_steps = utd_schedule(p.utd)

        def build() -> SAC:
            return SAC("MultiInputPolicy", env, learning_rate=c.learning_rate, buffer_size=p.replay_capacity,
                       learning_starts=p.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                       train_freq=train_freq, gradient_steps=gradient_steps, replay_buffer_class=HerReplayBuffer,
                       replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition, "goal_selection_strategy": "future"},
                       policy_kwargs={"net_arch": list(c.controller_net)}, seed=ctx.seed, device="cpu", verbose=0)

        train_sac_phase(ctx, env=env, build=build, total_steps=p.steps,
                        checkpoint_every=p.checkpoint_every, model_file=self.controller_file,
                        curve="controller", desc="gt-hier controller (goal reaching, HER)",
                        episode_fields=lambda info: {"final_distance": info.get("distance")}, probe=probe)
        env.close()

    def load_controller(self, ctx) -> GoalReachingController:
        # for acting only: no HER buffer (which needs an env), a one-slot plain buffer instead
        model = SAC.load(ctx.output("controller") / self.controller_file, device="cpu", custom_objects={
            "replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}, "buffer_size": 1})
        return GoalReachingController(model)

    def goal_choosing_env(self, env: gym.Env, controller) -> GoalChoosingEnv:
        """The high level's MDP: observation [state; L(l)], action a goal state in the state box."""
        task = env.unwrapped.task
        low, high = state_goal_box(task)
        return GoalChoosingEnv(env, ground_truth, controller, low, high, state_instruction_space(task),
                               goal_steps=self.config.path_length, goals_per_episode=self.config.goals_per_episode)

    def _phase_high(self, ctx) -> None:
        c, p = self.config, ctx.budget.high
        torch.manual_seed(ctx.seed)
        env = self.goal_choosing_env(ctx.make_env(include_image=False), self.load_controller(ctx))
        probe = [env.reset(seed=s)[0] for s in PROBE_SEEDS]
        train_freq, gradient_steps = utd_schedule(p.utd)

        def build() -> SAC:
            return SAC("MlpPolicy", env, learning_rate=c.learning_rate, buffer_size=p.replay_capacity,
                       learning_starts=p.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                       train_freq=train_freq, gradient_steps=gradient_steps,
                       policy_kwargs={"net_arch": list(c.high_net)}, seed=ctx.seed, device="cpu", verbose=0)

        train_sac_phase(ctx, env=env, build=build, total_steps=p.steps,
                        checkpoint_every=p.checkpoint_every, model_file=self.high_file,
                        curve="high_level", desc="gt-hier high level (25 env steps per goal)", loss_every=1, step_key="decision",
                        unit="goal", probe=probe)
        env.close()

    def make_policy(self, ctx) -> HierarchicalPolicy:
        high = SAC.load(ctx.output("high") / self.high_file, device="cpu", custom_objects={"buffer_size": 1})
        low, high_bound = state_goal_box(ctx.task)
        return HierarchicalPolicy(ground_truth, self.load_controller(ctx), high, low, high_bound, self.config.path_length)
