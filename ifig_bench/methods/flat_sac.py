"""The paper's flat baselines: SAC straight from an observation to actions, trained on the task
reward every step, 250-step episodes. One trainer, two observation maps:

* GT Flat (:data:`STATE_INSTRUCTION`): the ground-truth vector [state; L(l)], an MLP, no image
  rendered. :class:`StateInstructionObservation` is a three-line observation wrapper giving the
  fixed order [state; L(l)] (gymnasium's FlattenObservation would order the keys alphabetically,
  [L(l); state]; the explicit order is the one the paper writes).
* Pixel Flat (:data:`IMAGE_INSTRUCTION`): ``image`` and ``instruction`` (gymnasium's
  FilterObservation drops the ground-truth state). SB3 does the dict replay buffer with uint8
  images, the channel-last -> channel-first transpose and the /255 scaling; hand-written is only
  :class:`PixelInstructionExtractor`, because the spec's CNN (filters 32/64/64, kernels 5/3/3,
  strides 3/1/1) with the instruction concatenated to the flattened features is none of SB3's
  built-in extractors (NatureCNN has other layers and a linear layer of its own).

SB3 does the learning; the checkpointed loop is :func:`~ifig_bench.methods.sac.train_sac_phase`.
Budget: one :class:`~ifig_bench.methods.budgets.SACBudget`. A variant (another net, another
learning rate) is one config instance and one registry record.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.wrappers import FilterObservation, TransformReward
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from ifig_bench.env import STATE_BOUND
from ifig_bench.files import atomic_write_json
from ifig_bench.methods.budgets import SACBudget
from ifig_bench.methods.demonstrations import (
    DEMONSTRATION_SEED_OFFSET,
    DEMONSTRATIONS_FILE,
    STEPS_PER_FLAT_DEMONSTRATION,
    add_demonstrations,
    collect_demonstrations,
)
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.image_augmentation import check_shift
from ifig_bench.methods.instruction_relabel import InstructionRelabelBuffer, StartLayoutInfo
from ifig_bench.methods.reference import OraclePolicy
from ifig_bench.methods.resume import EpisodeLog
from ifig_bench.methods.sac import act_deterministic, per_task, sac_counts, sac_policy, train_sac_phase, utd_schedule
from ifig_bench.methods.state_coordinates import SCALE, STATE_DIM, denormalise, goal_offsets, normalise
from tasks import spec
from tasks.instructions import encoding_dim

#: Fixed observations (from fixed reset seeds) on which the policy's change is recorded.
PROBE_SEEDS = tuple(range(900, 908))
#: The observation keys Pixel Flat sees.
KEYS = ("image", "instruction")


# -- GT Flat's observation ---------------------------------------------------------------------
def state_instruction(observation, info=None) -> np.ndarray:
    """[normalised state (6); L(l)] as float32 (positions in state_coordinates' units)."""
    return np.concatenate([normalise(observation["state"]), observation["instruction"]]).astype(np.float32)


#: Bound of a normalised state coordinate: the env's STATE_BOUND (m) in normalised units, with room.
_NORMALISED_BOUND = (STATE_BOUND + 1.0) / SCALE


def state_instruction_space(task: str) -> spaces.Box:
    n = encoding_dim(task)
    low = np.concatenate([np.full(6, -_NORMALISED_BOUND), np.zeros(n)]).astype(np.float32)
    high = np.concatenate([np.full(6, _NORMALISED_BOUND), np.ones(n)]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def state_of(vector) -> np.ndarray:
    """The task state (metres) back from a ground-truth observation (:func:`state_instruction`,
    :func:`state_instruction_goal`): its first :data:`STATE_DIM` entries, denormalised."""
    return denormalise(np.asarray(vector)[:STATE_DIM])


class FlatOracle:
    """The scripted :class:`~ifig_bench.methods.reference.OraclePolicy` acting on a flat learner's
    observation: a demonstrator in the learner's own action space. ``state_from(observation,
    info)`` gives it the task state (GT Flat's: back from the observation, :func:`state_of`;
    Pixel Flat's: from the step's info, :class:`StateInInfo`); the goals come from the step's info,
    as the oracle always reads them."""

    def __init__(self, task: str, state_from: Callable[[object, dict], np.ndarray] | None = None):
        self.oracle = OraclePolicy(task)
        self.state_from = state_from or state_from_observation

    def reset(self, observation, info) -> None:
        self.oracle.reset({"state": self.state_from(observation, info)}, info)

    def act(self, observation, info) -> np.ndarray:
        return self.oracle.act({"state": self.state_from(observation, info)}, info)


class StateInInfo(gym.Wrapper):
    """Copies the raw observation's ground-truth ``state`` into the step's info (``info["state"]``),
    for a demonstrator under an observation that hides it (Pixel Flat's); the learner's policy never
    reads info."""

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        return observation, {**info, "state": np.array(observation["state"])}

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, {**info, "state": np.array(observation["state"])}


def state_from_observation(observation, info=None) -> np.ndarray:
    """The task state back from a ground-truth flat observation (:func:`state_of`)."""
    return state_of(observation)


def state_in_info(observation, info) -> np.ndarray:
    """The task state a :class:`StateInInfo` wrapper put in the step's info."""
    return info["state"]


class StateInstructionObservation(gym.ObservationWrapper):
    """The env's dict observation as the vector [normalised state; L(l)]."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = state_instruction_space(env.unwrapped.task)

    def observation(self, observation):
        return state_instruction(observation)


# -- GT Flat + goal's observation (a variant, not the paper's baseline) ------------------------
def state_instruction_goal(observation, info) -> np.ndarray:
    """[normalised state (6); L(l); goal - position of hand, A, B (6, normalised; zero for an object
    that is not scored: the hand under a puck instruction, the landmark)]. The goals are the
    instruction's meaning (info["goals"], tasks.goals): what the paper's flat agent must infer
    (state_coordinates.goal_offsets)."""
    return np.concatenate([state_instruction(observation),
                           goal_offsets(observation["state"], info["goals"])]).astype(np.float32)


def state_instruction_goal_space(task: str) -> spaces.Box:
    base = state_instruction_space(task)
    return spaces.Box(np.concatenate([base.low, np.full(6, -_NORMALISED_BOUND)]).astype(np.float32),
                      np.concatenate([base.high, np.full(6, _NORMALISED_BOUND)]).astype(np.float32), dtype=np.float32)


class StateInstructionGoalObservation(gym.Wrapper):
    """The env's observation as :func:`state_instruction_goal` (it needs the step's info)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = state_instruction_goal_space(env.unwrapped.task)

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        return state_instruction_goal(observation, info), info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        return state_instruction_goal(observation, info), reward, terminated, truncated, info


# -- Pixel Flat's observation ------------------------------------------------------------------
class PixelInstructionExtractor(BaseFeaturesExtractor):
    """features = [flatten(CNN(image / 255)); instruction] (SB3 scales and transposes the image)."""

    def __init__(self, observation_space: spaces.Dict, filters=(32, 64, 64), kernels=(5, 3, 3), strides=(3, 1, 1)):
        image = observation_space["image"]  # channel-first: SB3's VecTransposeImage has run
        layers, channels = [], image.shape[0]
        for f, k, s in zip(filters, kernels, strides):
            layers += [nn.Conv2d(channels, f, kernel_size=k, stride=s), nn.ReLU()]
            channels = f
        cnn = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            flat = int(cnn(torch.zeros(1, *image.shape)).shape[1])
        super().__init__(observation_space, features_dim=flat + observation_space["instruction"].shape[0])
        self.cnn = cnn
        self.flat_dim = flat

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.cnn(observations["image"]), observations["instruction"]], dim=1)


def policy_observation_space(task: str) -> spaces.Dict:
    """The observation space as SB3's policy sees it (image channel-first)."""
    cam = spec.CAMERA
    return spaces.Dict({"image": spaces.Box(0, 255, (3, cam.height, cam.width), np.uint8),
                        "instruction": spaces.Box(0.0, 1.0, (encoding_dim(task),), np.float32)})


def image_and_instruction(observation, info=None) -> dict:
    """What Pixel Flat sees of the raw observation."""
    return {k: observation[k] for k in KEYS}


@dataclass(frozen=True)
class ObservationMap:
    """What a flat SAC sees of the env, in training (``wrap``) and in evaluation (``select``)."""

    #: Whether the env renders the image.
    needs_images: bool
    #: The training env: the raw env wrapped to give this observation.
    wrap: Callable[[gym.Env], gym.Env]
    #: The same observation picked from the raw env's (observation, info), for the evaluation policy.
    select: Callable[[dict, dict], object]
    #: The observation space SB3's policy is built on (parameter counts).
    policy_space: Callable[[str], spaces.Space]
    #: SB3's policy class name.
    sb3_policy: str
    #: How the progress bar describes the phase.
    describe: str
    #: The runner's update-rate class of one gradient update (estimates, ifig_bench/experiment/runner.py).
    update_kind: str
    #: Where a demonstrator (:class:`FlatOracle`) reads the task state: (observation, info) -> state.
    state_from: Callable[[object, dict], np.ndarray] = state_from_observation
    #: The training env for a run with demonstrations (None: ``wrap``), so that ``state_from`` can read it.
    wrap_demonstrable: Callable[[gym.Env], gym.Env] | None = None

    def training_env(self, env: gym.Env, demonstrations: bool) -> gym.Env:
        """The raw env wrapped for training; with demonstrations, so that the state is readable."""
        return (self.wrap_demonstrable or self.wrap)(env) if demonstrations else self.wrap(env)


STATE_INSTRUCTION = ObservationMap(
    needs_images=False, wrap=StateInstructionObservation, select=state_instruction,
    policy_space=state_instruction_space, sb3_policy="MlpPolicy", describe="SAC on ground truth",
    update_kind="sac_400_300")
STATE_INSTRUCTION_GOAL = ObservationMap(
    needs_images=False, wrap=StateInstructionGoalObservation, select=state_instruction_goal,
    policy_space=state_instruction_goal_space, sb3_policy="MlpPolicy", describe="SAC on ground truth and its goals",
    update_kind="sac_400_300")
IMAGE_INSTRUCTION = ObservationMap(
    needs_images=True, wrap=lambda env: FilterObservation(env, list(KEYS)), select=image_and_instruction,
    policy_space=policy_observation_space, sb3_policy="MultiInputPolicy", describe="SAC from pixels",
    update_kind="sac_cnn", state_from=state_in_info,
    wrap_demonstrable=lambda env: FilterObservation(StateInInfo(env), list(KEYS)))


# -- hyperparameters ---------------------------------------------------------------------------
def check_demonstrations(demonstrations, demonstration_bc) -> None:
    """A flat config's demonstration settings, or a ValueError naming the bad value."""
    if isinstance(demonstrations, bool) or not isinstance(demonstrations, int) or demonstrations < 0:
        raise ValueError(f"demonstrations {demonstrations!r} must be a whole number >= 0")
    if not (isinstance(demonstration_bc, (int, float)) and not isinstance(demonstration_bc, bool)
            and np.isfinite(demonstration_bc) and demonstration_bc >= 0):
        raise ValueError(f"demonstration_bc {demonstration_bc!r} must be a finite number >= 0")
    if demonstration_bc and not demonstrations:
        raise ValueError(f"demonstration_bc {demonstration_bc!r} needs demonstrations (got 0)")


@dataclass(frozen=True)
class GTFlatConfig:
    """GT Flat's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted; every
    departure is in docs/methods.md with the run that shows it. Inputs are always normalised
    (state_coordinates.py)."""

    #: TASK_SPEC: "2-layer MLP with 256 hidden units": two hidden layers of 256.
    net_arch: tuple[int, ...] = (256, 256)
    #: SAC learning rate (policy, critics and entropy coefficient). TASK_SPEC: 3e-3; 1e-3 here
    #: (rlkit's; docs/methods.md).
    learning_rate: float = 1e-3
    #: TASK_SPEC: batch 64.
    batch_size: int = 64
    #: Discount. Not in the TASK_SPEC for the baselines; IFIG's value, also SB3's default.
    gamma: float = 0.99
    #: Target network update rate. Not in the TASK_SPEC for the baselines; IFIG's value, also SB3's default.
    tau: float = 0.005
    #: The task reward (-0.1 to -0.3 per step, metres) times this is what SAC learns from; curves
    #: log the task's own return. Not in the paper (docs/methods.md).
    reward_scale: float = 10.0
    #: Share of sampled transitions given another instruction feasible for their episode's layout,
    #: with the reward and termination it gives (instruction_relabel.py; hindsight instruction
    #: relabelling). Not in the paper: 0 is the paper's GT Flat; GT Flat + relabel sets it.
    instruction_relabel_fraction: float = 0.0
    #: Episodes of the scripted oracle (:class:`FlatOracle`) put in the replay before learning, on
    #: training layouts (demonstrations.py; reset seeds from the run's seed + 1,000,000), at most the
    #: phase's steps / 25 (STEPS_PER_FLAT_DEMONSTRATION). Not in the paper: 0 is the paper's GT Flat; GT Flat +
    #: demos sets it (docs/methods.md, session 32).
    demonstrations: int = 0
    #: Weight of a Q-filtered behaviour-cloning term on those demonstrations in the actor's loss
    #: (FastSAC's ``demonstration_bc``; Nair et al. 2018). Not in the paper: 0 is SB3's SAC.
    demonstration_bc: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.instruction_relabel_fraction <= 1.0:
            raise ValueError(f"instruction_relabel_fraction {self.instruction_relabel_fraction!r} is outside [0, 1]")
        check_demonstrations(self.demonstrations, self.demonstration_bc)

    def to_dict(self) -> dict:
        return asdict(self)

    def policy_kwargs(self) -> dict:
        return {"net_arch": list(self.net_arch)}

    def replay_buffer(self, task: str) -> dict:
        """SAC's ``replay_buffer_class`` and ``replay_buffer_kwargs``: SB3's default buffer, or with
        ``instruction_relabel_fraction`` the relabelling one (its env needs StartLayoutInfo)."""
        if self.instruction_relabel_fraction == 0.0:
            return {}
        return {"replay_buffer_class": InstructionRelabelBuffer,
                "replay_buffer_kwargs": {"task": task, "relabel_fraction": self.instruction_relabel_fraction,
                                         "reward_scale": self.reward_scale}}


@dataclass(frozen=True)
class PixelFlatConfig:
    """Pixel Flat's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted."""

    #: TASK_SPEC: CNN filters 32, 64, 64 (ReLU after each, no padding).
    filters: tuple[int, ...] = (32, 64, 64)
    #: TASK_SPEC: CNN kernels 5, 3, 3.
    kernels: tuple[int, ...] = (5, 3, 3)
    #: TASK_SPEC: CNN strides 3, 1, 1.
    strides: tuple[int, ...] = (3, 1, 1)
    #: TASK_SPEC: instruction concatenated to the flattened features, then FC 64-64.
    net_arch: tuple[int, ...] = (64, 64)
    #: TASK_SPEC: SAC lr 3e-4 (policy, critics and entropy coefficient).
    learning_rate: float = 3e-4
    #: TASK_SPEC: batch 64.
    batch_size: int = 64
    #: Discount. Not in the TASK_SPEC for the baselines; IFIG's value (TASK_SPEC), also SB3's default.
    gamma: float = 0.99
    #: Target network update rate. Not in the TASK_SPEC for the baselines; IFIG's value, also SB3's default.
    tau: float = 0.005
    #: Separate CNNs for actor and critics (SB3's default). Sharing is faster (13-14 vs 9
    #: updates/s, measured on 2 cores) but SB3 then trains the shared CNN with the actor's loss only (the
    #: critics' TD error never reaches it), a weaker pixel learner; the paper says nothing about
    #: sharing, so we keep each network's own CNN and buy speed with the update-to-data ratio.
    share_features_extractor: bool = False
    #: Episodes of the scripted oracle (:class:`FlatOracle`, reading the state from the step's info,
    #: :class:`StateInInfo`) put in the replay before learning, as GT Flat's: at most the phase's steps
    #: / 25. Not in the paper: 0 is the paper's Pixel Flat; Pixel Flat + demos + BC sets it.
    demonstrations: int = 0
    #: Weight of the Q-filtered behaviour-cloning term on them (FastSAC's ``demonstration_bc``), as
    #: GT Flat's. Not in the paper: 0 is SB3's SAC.
    demonstration_bc: float = 0.0
    #: Every sampled image shifted by up to this many pixels before an update (DrQ's random shift,
    #: FastSAC's ``image_shift``). Not in the paper: 0 is none (docs/methods.md, session 34).
    image_shift: int = 0

    def __post_init__(self):
        check_demonstrations(self.demonstrations, self.demonstration_bc)
        check_shift(self.image_shift)

    def to_dict(self) -> dict:
        return asdict(self)

    def policy_kwargs(self) -> dict:
        return {"net_arch": list(self.net_arch), "features_extractor_class": PixelInstructionExtractor,
                "features_extractor_kwargs": {"filters": self.filters, "kernels": self.kernels,
                                              "strides": self.strides},
                "share_features_extractor": self.share_features_extractor}


# -- the trainer -------------------------------------------------------------------------------
class FlatSACPolicy:
    """A trained SAC actor acting on the raw env's observation, deterministic (the mean action):
    ``observe`` picks from the raw observation what the model was trained on."""

    def __init__(self, model: SAC, observe: Callable):
        self.model, self.observe = model, observe

    def reset(self, observation, info) -> None:
        pass

    def act(self, observation, info) -> np.ndarray:
        return act_deterministic(self.model, self.observe(observation, info))


class FlatSACTrainer:
    """One phase, ``train``: SB3 SAC on ``observation``'s view of the env. The model is
    ``<name with _>.zip`` and the learning curve ``curves/<name with _>.csv``."""

    phases = ("train",)

    def __init__(self, name: str, observation: ObservationMap, config):
        self.name, self.observation, self.config = name, observation, config
        self.curve_name = name.replace("-", "_")
        self.model_file = f"{self.curve_name}.zip"
        self.needs_images = observation.needs_images

    def policy_kwargs(self) -> dict:
        return self.config.policy_kwargs()

    def parameter_counts(self, task: str) -> dict:
        policy = sac_policy(self.observation.policy_space(task), spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), np.float32),
                            self.policy_kwargs(), multi_input=self.observation.sb3_policy == "MultiInputPolicy")
        return sac_counts(policy)

    def hyperparameters(self) -> dict:
        return {**self.config.to_dict(), "parameter_counts": per_task(self.parameter_counts)}

    def plan(self, budget: SACBudget) -> list[dict]:
        return [{"phase": "train", "env_steps": budget.steps,
                 "updates": {self.observation.update_kind: budget.updates()}}]

    def run_phase(self, phase: str, ctx) -> None:
        c, b = self.config, ctx.budget
        torch.manual_seed(ctx.seed)
        demonstrations = min(getattr(c, "demonstrations", 0), b.steps // STEPS_PER_FLAT_DEMONSTRATION)
        env = self.observation.training_env(EpisodeLog(ctx.make_env(include_image=self.observation.needs_images)),
                                            demonstrations=bool(demonstrations))
        buffer = c.replay_buffer(ctx.task) if hasattr(c, "replay_buffer") else {}
        if buffer:
            env = StartLayoutInfo(env)
        reward_scale = getattr(c, "reward_scale", 1.0)
        if reward_scale != 1.0:
            env = TransformReward(env, lambda r: reward_scale * r)
        probe = [env.reset(seed=s)[0] for s in PROBE_SEEDS]
        train_freq, gradient_steps = utd_schedule(b.utd)

        def build() -> SAC:
            # once, before learning (a resumed phase has them in its saved buffer), and before the
            # buffer exists, so that it has room for exactly what was shown
            shown = collect_demonstrations(env, FlatOracle(ctx.task, self.observation.state_from), demonstrations,
                                           ctx.seed + DEMONSTRATION_SEED_OFFSET) if demonstrations else None
            model = FastSAC(self.observation.sb3_policy, env, learning_rate=c.learning_rate,
                            buffer_size=b.replay_capacity + (shown.decisions if shown else 0),
                            learning_starts=b.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                            train_freq=train_freq, gradient_steps=gradient_steps,
                            policy_kwargs=self.policy_kwargs(), seed=ctx.seed, device="cpu", verbose=0,
                            demonstration_bc=getattr(c, "demonstration_bc", 0.0),
                            image_shift=getattr(c, "image_shift", 0), **buffer)
            if shown:
                add_demonstrations(model, shown)
                model.demonstration_rows = shown.decisions  # the buffer's first rows (saved with the model)
                atomic_write_json(ctx.run_dir.root / DEMONSTRATIONS_FILE,
                                  {"episodes": demonstrations, **shown.summary()})
            return model

        train_sac_phase(ctx, env=env, build=build, total_steps=b.steps, checkpoint_every=b.checkpoint_every,
                        model_file=self.model_file, curve=self.curve_name,
                        desc=f"{self.name} ({self.observation.describe})", probe=probe, return_scale=reward_scale,
                        exact_resume=True)
        env.close()

    def load_model(self, ctx) -> SAC:
        return SAC.load(ctx.output("train") / self.model_file, device="cpu", custom_objects={"buffer_size": 1})

    def make_policy(self, ctx) -> FlatSACPolicy:
        return FlatSACPolicy(self.load_model(ctx), self.observation.select)
