"""Pixel BC (``pixel-flat-bc``, not in the paper): Pixel Flat's actor trained by behaviour cloning
alone on the scripted oracle's episodes, every sampled image shifted by up to 4 pixels (DrQ's
random shift), no RL. An informative variant beside the paper's Pixel Flat: it asks whether the
paper's observation (the 48x48 image and the instruction) holds what following the instructions
needs on each engine, without the experience SAC would need to find the pushes that pay.

On MuJoCo validation episodes (single task, seed 0) it scored 8.19 cm, 62 % (Still 11.78), where
the same actor cloned from the images as rendered scored 16.19, and SAC started from it fell back
to 12.02 within 12.5k env steps (docs/methods.md, "Pixel Flat + demos + BC: tuning on validation
episodes").

One phase, ``clone``: the oracle's episodes are collected (the oracle reads the state from the
step's info, which the learnt policy never sees) into a FastSAC's replay buffer exactly as Pixel
Flat + demos + BC puts them there; then the actor is cloned (behaviour_cloning.clone_actor) with an
Adam of its own. The critics are built (the model is an SB3 SAC, so evaluation, transfer and
``SAC.load`` treat it as Pixel Flat's) and never trained. A checkpoint stores the model, the cloning
optimiser and torch's generator; a resumed phase collects the same episodes again (the env is
seeded) and goes on as an uninterrupted one would.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from gymnasium import spaces
from stable_baselines3 import SAC

from ifig_bench.files import atomic_write_json
from ifig_bench.methods.behaviour_cloning import CLONING_BATCH, clone_actor, cloning_optimizer
from ifig_bench.methods.budgets import CloningBudget
from ifig_bench.methods.demonstrations import (
    DEMONSTRATION_SEED_OFFSET,
    DEMONSTRATIONS_FILE,
    add_demonstrations,
    collect_demonstrations,
)
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.flat_sac import FlatOracle, FlatSACPolicy, ObservationMap, PixelFlatConfig
from ifig_bench.methods.image_augmentation import check_shift
from ifig_bench.methods.sac import count, per_task, sac_policy
from tasks import spec

#: The cloning state a checkpoint stores besides the model.
CLONING_STATE_FILE = "cloning_state.pt"
#: Decisions of an oracle episode on average (1,500 episodes on MuJoCo's single task: 23,670), for
#: the runner's estimate of the rendering the phase does before a run of it has been measured.
ORACLE_STEPS_PER_EPISODE = 16


@dataclass(frozen=True)
class CloningConfig:
    """Pixel BC's hyperparameters: Pixel Flat's networks (TASK_SPEC "Agents"), then the cloning."""

    #: The actor's networks: Pixel Flat's CNN and FC (its SAC settings are not used).
    network: PixelFlatConfig = field(default_factory=PixelFlatConfig)
    #: Adam's learning rate for the cloning loss (session 34's diagnostic; not in the paper).
    learning_rate: float = 1e-3
    #: Batch of demonstrated transitions per update (the baselines' SAC batch).
    batch_size: int = CLONING_BATCH
    #: Every sampled image shifted by up to this many pixels (DrQ's random shift; without it the
    #: actor fits the demonstrated frames and fails off them: 16.19 cm against 8.19).
    image_shift: int = 4

    def __post_init__(self):
        check_shift(self.image_shift)
        if isinstance(self.batch_size, bool) or not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise ValueError(f"batch_size {self.batch_size!r} must be a whole number >= 1")

    def to_dict(self) -> dict:
        return asdict(self)

    def policy_kwargs(self) -> dict:
        return self.network.policy_kwargs()


class CloningTrainer:
    """One phase, ``clone`` (module docstring). The model is ``<name with _>.zip`` and the cloning
    loss ``curves/<name with _>_losses.csv`` (``update``, ``bc_loss``)."""

    phases = ("clone",)

    def __init__(self, name: str, observation: ObservationMap, config: CloningConfig):
        self.name, self.observation, self.config = name, observation, config
        self.curve_name = name.replace("-", "_")
        self.model_file = f"{self.curve_name}.zip"
        self.needs_images = observation.needs_images

    def parameter_counts(self, task: str) -> dict:
        policy = sac_policy(self.observation.policy_space(task), spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), "float32"),
                            self.config.policy_kwargs(), multi_input=self.observation.sb3_policy == "MultiInputPolicy")
        return {"actor": count(policy.actor), "actor_features_extractor": count(policy.actor.features_extractor),
                "trained_total": count(policy.actor)}

    def hyperparameters(self) -> dict:
        return {**self.config.to_dict(), "parameter_counts": per_task(self.parameter_counts)}

    def plan(self, budget: CloningBudget) -> list[dict]:
        return [{"phase": "clone", "env_steps": budget.demonstrations * ORACLE_STEPS_PER_EPISODE,
                 "updates": {self.observation.update_kind.replace("sac", "bc"): budget.updates}}]

    def run_phase(self, phase: str, ctx) -> None:
        c, b = self.config, ctx.budget
        env = self.observation.training_env(ctx.make_env(include_image=self.needs_images), demonstrations=True)
        shown = collect_demonstrations(env, FlatOracle(ctx.task, self.observation.state_from), b.demonstrations,
                                       ctx.seed + DEMONSTRATION_SEED_OFFSET)
        # seeds torch, numpy and python: the actor's initial weights, then the cloning batches
        model = FastSAC(self.observation.sb3_policy, env, buffer_size=shown.decisions + 1,
                        policy_kwargs=c.policy_kwargs(), seed=ctx.seed, device="cpu", verbose=0)
        add_demonstrations(model, shown)
        atomic_write_json(ctx.run_dir.root / DEMONSTRATIONS_FILE, {"episodes": b.demonstrations, **shown.summary()})
        optimizer = cloning_optimizer(model, c.learning_rate)
        done, resume = 0, ctx.resume_point()
        if resume is not None:
            done, folder, _ = resume
            saved = torch.load(folder / CLONING_STATE_FILE, weights_only=False)
            model.actor.load_state_dict(saved["actor"])
            optimizer.load_state_dict(saved["optimizer"])
            torch.set_rng_state(saved["torch_rng"])
        losses = ctx.curve(f"{self.curve_name}_losses", "update")
        losses.truncate(done if resume is not None else None)
        bar = ctx.progress(b.updates, f"{self.name} ({self.observation.describe}, cloning)", unit="update",
                           initial=done)
        log_every = max(1, min(50, b.checkpoint_every))

        def write(folder) -> None:
            model.save(folder / self.model_file)
            torch.save({"actor": model.actor.state_dict(), "optimizer": optimizer.state_dict(),
                        "torch_rng": torch.get_rng_state()}, folder / CLONING_STATE_FILE)

        try:
            while done < b.updates:
                chunk = min(b.checkpoint_every, b.updates - done)
                start = done

                def log(k, loss, start=start):
                    losses.append({"update": start + k, "bc_loss": loss})

                loss = clone_actor(model, shown.decisions, chunk, c.learning_rate, c.image_shift, c.batch_size,
                                   every=log_every, on_every=log, optimizer=optimizer)
                done += chunk
                bar.update(chunk)
                bar.set_postfix(bc_loss=f"{loss:.3f}")
                losses.flush()
                ctx.checkpoint(done, write)
        finally:
            bar.close()
            env.close()

    def load_model(self, ctx) -> SAC:
        return SAC.load(ctx.output("clone") / self.model_file, device="cpu", custom_objects={"buffer_size": 1})

    def make_policy(self, ctx) -> FlatSACPolicy:
        return FlatSACPolicy(self.load_model(ctx), self.observation.select)
