"""Pixel Flat (the paper's first baseline): SAC from [image; instruction] straight to actions,
trained on the task reward every step, 250-step episodes.

SB3 does all of it (SAC, MultiInputPolicy, the dict replay buffer with uint8 images, the
channel-last -> channel-first transpose and the /255 scaling); hand-written is only the
features extractor below, because the spec's CNN (filters 32/64/64, kernels 5/3/3, strides
3/1/1) with the instruction concatenated to the flattened features is none of SB3's built-in
extractors (NatureCNN has other layers and a linear layer of its own). The agent sees
``image`` and ``instruction`` only (gymnasium's FilterObservation drops the ground-truth state).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.wrappers import FilterObservation
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from ifig_bench.agents.params import per_task, sac_counts, sac_policy
from ifig_bench.agents.sac_phase import FlatSACPolicy, train_sac_phase, utd_schedule
from tasks import spec
from tasks.instructions import encoding_dim

#: The observation keys Pixel Flat sees.
KEYS = ("image", "instruction")
#: Fixed observations (from fixed reset seeds) on which the policy's change is recorded.
PROBE_SEEDS = tuple(range(900, 908))


@dataclass(frozen=True)
class PixelFlatConfig:
    """Pixel Flat's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted."""

    #: TASK_SPEC: CNN filters 32, 64, 64, kernels 5, 3, 3, strides 3, 1, 1 (ReLU after each, no padding).
    filters: tuple[int, ...] = (32, 64, 64)
    kernels: tuple[int, ...] = (5, 3, 3)
    strides: tuple[int, ...] = (3, 1, 1)
    #: TASK_SPEC: instruction concatenated to the flattened features, then FC 64-64.
    net_arch: tuple[int, ...] = (64, 64)
    #: TASK_SPEC: SAC lr 3e-4 (policy, critics and entropy coefficient), batch 64.
    learning_rate: float = 3e-4
    batch_size: int = 64
    #: Not in the TASK_SPEC for the baselines; IFIG's values (TASK_SPEC), also SB3's defaults.
    gamma: float = 0.99
    tau: float = 0.005
    #: Separate CNNs for actor and critics (SB3's default). Sharing is faster (13-14 vs 9
    #: updates/s, ENGINE_NOTES) but SB3 then trains the shared CNN with the actor's loss only (the
    #: critics' TD error never reaches it), a weaker pixel learner; the paper says nothing about
    #: sharing, so we keep each network's own CNN and buy speed with the update-to-data ratio.
    share_features_extractor: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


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


def image_and_instruction(observation) -> dict:
    """What Pixel Flat sees of the raw observation."""
    return {k: observation[k] for k in KEYS}


class PixelFlatTrainer:
    name = "pixel-flat"
    phases = ("train",)
    needs_images = True
    model_file = "pixel_flat.zip"

    def __init__(self, config: PixelFlatConfig = PixelFlatConfig()):
        self.config = config

    def policy_kwargs(self) -> dict:
        c = self.config
        return {"net_arch": list(c.net_arch), "features_extractor_class": PixelInstructionExtractor,
                "features_extractor_kwargs": {"filters": c.filters, "kernels": c.kernels, "strides": c.strides},
                "share_features_extractor": c.share_features_extractor}

    def parameter_counts(self, task: str) -> dict:
        policy = sac_policy(policy_observation_space(task), spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), np.float32),
                            self.policy_kwargs(), multi_input=True)
        return sac_counts(policy)

    def hyperparameters(self) -> dict:
        return {**self.config.to_dict(), "parameter_counts": per_task(self.parameter_counts)}

    def plan(self, preset) -> list[dict]:
        updates = (preset.pixel_flat_steps - preset.pixel_flat_learning_starts) * preset.pixel_flat_utd
        # the runner's rate table has no CNN SAC: counted in 400-300 MLP updates (~120/s vs ~9/s)
        return [{"phase": "train", "env_steps": preset.pixel_flat_steps, "updates": {"sac_400_300": updates * 120 / 9}}]

    def run_phase(self, phase: str, ctx) -> None:
        c, p = self.config, ctx.preset
        torch.manual_seed(ctx.seed)
        env = FilterObservation(ctx.make_env(include_image=True), list(KEYS))
        probe = [env.reset(seed=s)[0] for s in PROBE_SEEDS]
        train_freq, gradient_steps = utd_schedule(p.pixel_flat_utd)

        def build() -> SAC:
            return SAC("MultiInputPolicy", env, learning_rate=c.learning_rate, buffer_size=p.pixel_flat_buffer_size,
                       learning_starts=p.pixel_flat_learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                       train_freq=train_freq, gradient_steps=gradient_steps, policy_kwargs=self.policy_kwargs(),
                       seed=ctx.seed, device="cpu", verbose=0)

        train_sac_phase(ctx, env=env, build=build, total_steps=p.pixel_flat_steps,
                        checkpoint_every=p.pixel_flat_checkpoint_every, model_file=self.model_file, curve="pixel_flat",
                        desc="pixel-flat (SAC from pixels)", probe=probe)
        env.close()

    def load_model(self, ctx) -> SAC:
        return SAC.load(ctx.output("train") / self.model_file, device="cpu", custom_objects={"buffer_size": 1})

    def make_policy(self, ctx) -> FlatSACPolicy:
        return FlatSACPolicy(self.load_model(ctx), image_and_instruction)
