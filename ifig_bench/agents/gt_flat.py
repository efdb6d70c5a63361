"""GT Flat (the paper's second baseline): SAC from the ground-truth [state; instruction]
straight to actions, task reward every step, 250-step episodes, no image rendered.

SB3 does the learning (SAC, MlpPolicy). Hand-written: :class:`StateInstructionObservation`,
a three-line observation wrapper giving the fixed vector [state; L(l)] (gymnasium's
FlattenObservation would order the keys alphabetically, [L(l); state]; the explicit order is the
one the paper writes and the one :func:`state_instruction` gives the evaluation policy).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC

from ifig_bench.agents.params import per_task, sac_counts, sac_policy
from ifig_bench.agents.sac_phase import FlatSACPolicy, train_sac_phase, utd_schedule
from ifig_bench.env import STATE_BOUND
from tasks import spec
from tasks.instructions import encoding_dim

PROBE_SEEDS = tuple(range(900, 908))


def state_instruction(observation) -> np.ndarray:
    """[state (6); L(l)] as float32."""
    return np.concatenate([observation["state"], observation["instruction"]]).astype(np.float32)


def state_instruction_space(task: str) -> spaces.Box:
    n = encoding_dim(task)
    low = np.concatenate([np.full(6, -STATE_BOUND), np.zeros(n)]).astype(np.float32)
    high = np.concatenate([np.full(6, STATE_BOUND), np.ones(n)]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class StateInstructionObservation(gym.ObservationWrapper):
    """The env's dict observation as the vector [state; L(l)]."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = state_instruction_space(env.unwrapped.task)

    def observation(self, observation):
        return state_instruction(observation)


@dataclass(frozen=True)
class GTFlatConfig:
    """GT Flat's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted."""

    #: TASK_SPEC: "MLP 256". Read as one hidden layer of 256 units: the spec writes deeper nets
    #: layer by layer ("400-300", "128-128", "FC 64-64").
    net_arch: tuple[int, ...] = (256,)
    #: TASK_SPEC: SAC lr 3e-3, batch 64.
    learning_rate: float = 3e-3
    batch_size: int = 64
    #: Not in the TASK_SPEC for the baselines; IFIG's values, also SB3's defaults.
    gamma: float = 0.99
    tau: float = 0.005

    def to_dict(self) -> dict:
        return asdict(self)


class GTFlatTrainer:
    name = "gt-flat"
    phases = ("train",)
    needs_images = False
    model_file = "gt_flat.zip"

    def __init__(self, config: GTFlatConfig = GTFlatConfig()):
        self.config = config

    def parameter_counts(self, task: str) -> dict:
        policy = sac_policy(state_instruction_space(task), spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), np.float32),
                            {"net_arch": list(self.config.net_arch)})
        return sac_counts(policy)

    def hyperparameters(self) -> dict:
        return {**self.config.to_dict(), "parameter_counts": per_task(self.parameter_counts)}

    def plan(self, preset) -> list[dict]:
        updates = (preset.gt_flat_steps - preset.gt_flat_learning_starts) * preset.gt_flat_utd
        return [{"phase": "train", "env_steps": preset.gt_flat_steps, "updates": {"sac_400_300": updates}}]

    def run_phase(self, phase: str, ctx) -> None:
        c, p = self.config, ctx.preset
        torch.manual_seed(ctx.seed)
        env = StateInstructionObservation(ctx.make_env(include_image=False))
        probe = [env.reset(seed=s)[0] for s in PROBE_SEEDS]
        train_freq, gradient_steps = utd_schedule(p.gt_flat_utd)

        def build() -> SAC:
            return SAC("MlpPolicy", env, learning_rate=c.learning_rate, buffer_size=p.gt_flat_buffer_size,
                       learning_starts=p.gt_flat_learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                       train_freq=train_freq, gradient_steps=gradient_steps,
                       policy_kwargs={"net_arch": list(c.net_arch)}, seed=ctx.seed, device="cpu", verbose=0)

        train_sac_phase(ctx, env=env, build=build, total_steps=p.gt_flat_steps,
                        checkpoint_every=p.gt_flat_checkpoint_every, model_file=self.model_file, curve="gt_flat",
                        desc="gt-flat (SAC on ground truth)", probe=probe)
        env.close()

    def load_model(self, ctx) -> SAC:
        return SAC.load(ctx.output("train") / self.model_file, device="cpu", custom_objects={"buffer_size": 1})

    def make_policy(self, ctx) -> FlatSACPolicy:
        return FlatSACPolicy(self.load_model(ctx), state_instruction)
