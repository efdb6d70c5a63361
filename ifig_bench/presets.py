"""Experiment scales: ``smoke`` (the whole pipeline in minutes), ``quick`` (a meaningful
experiment of tens of minutes per method on 2 cores) and ``paper`` (the paper's scale, for a
cluster).

Budgets are counted in env steps (one step = 0.1 s of simulated time, TASK_SPEC) and gradient
updates; measured rates on 2 cores (ENGINE_NOTES, and ``run``'s own warm-up): about 170 env
steps/s with the 48x48 image rendered, about 120 SAC updates/s for a 400-300 MLP, about 9 for
Pixel Flat's CNN SAC with separate actor and critic CNNs.

The baselines get the same env-step budget as IFIG in every preset (``ifig_env_steps()``: 50k in
``quick``, 960k in ``paper``), so Table 1 compares methods at equal experience. Update-to-data
ratios (``*_utd``) are gradient updates per env step: 1 is the paper's (rlkit's) default; below 1
means one update every 1/utd steps (``ifig_bench.agents.sac_phase.utd_schedule``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from tasks import spec


@dataclass(frozen=True)
class Preset:
    """One experiment scale. Every field is recorded in the run's config.json."""

    name: str
    #: Training seeds when ``--seeds`` is not given.
    seeds: int
    #: Evaluation episodes: the first N of the task's fixed evaluation set (TASK_SPEC: all 100).
    eval_episodes: int
    #: IFIG, phase "explore": env steps of uniformly random actions whose frames train the VAE
    #: and seed Skew-Fit's goal pool.
    explore_steps: int
    #: IFIG, phase "vae": Adam updates (batch 64) of the beta-VAE on the exploration frames.
    vae_updates: int
    #: IFIG, phase "skewfit": env steps of the goal-reaching controller (SAC with HER).
    controller_steps: int
    #: IFIG: random-action steps before the controller's first SAC update (SB3 learning_starts).
    controller_learning_starts: int
    #: IFIG: controller gradient updates per env step (update-to-data ratio; rlkit uses 1).
    controller_updates_per_step: int
    #: IFIG: Skew-Fit rounds; after each, the VAE is fine-tuned on skewed data and the replay
    #: buffer is re-encoded, and a checkpoint is written.
    skewfit_rounds: int
    #: IFIG: VAE fine-tuning updates per Skew-Fit round, on frames drawn by p(z)^alpha.
    vae_finetune_updates: int
    #: IFIG, phase "meta": meta-controller decisions (each = 25 env steps of the frozen
    #: controller; 10 per episode).
    meta_steps: int
    #: IFIG: random latent goals before the meta-controller's first update.
    meta_learning_starts: int
    #: IFIG: meta-controller gradient updates per decision (cheap: a 128-128 MLP).
    meta_updates_per_step: int
    #: IFIG: meta-controller decisions between checkpoints.
    meta_checkpoint_every: int
    #: Pixel Flat: env steps (rendered) of SAC from [image; instruction], 250-step episodes.
    pixel_flat_steps: int
    #: Pixel Flat: random-action steps before the first SAC update (SB3 learning_starts).
    pixel_flat_learning_starts: int
    #: Pixel Flat: gradient updates per env step. The CNN SAC is the slowest learner here (about
    #: 9 updates/s on 2 cores, ENGINE_NOTES), so ``quick`` uses 0.25 to give it IFIG's 50k env
    #: steps in about half an hour; ``paper`` uses 1.
    pixel_flat_utd: float
    #: Pixel Flat: replay capacity in transitions. Images are stored as uint8, twice per
    #: transition (SB3's dict buffer keeps obs and next obs): about 13.9 kB per transition, so
    #: 1M transitions need about 13.9 GB of RAM (and as much disk per checkpoint).
    pixel_flat_buffer_size: int
    #: Pixel Flat: env steps between checkpoints (model + replay buffer).
    pixel_flat_checkpoint_every: int
    #: GT Flat: env steps (no image) of SAC from [state; instruction].
    gt_flat_steps: int
    #: GT Flat: random-action steps before the first update.
    gt_flat_learning_starts: int
    #: GT Flat: gradient updates per env step.
    gt_flat_utd: float
    #: GT Flat: replay capacity in transitions (about 0.2 kB each).
    gt_flat_buffer_size: int
    #: GT Flat: env steps between checkpoints.
    gt_flat_checkpoint_every: int
    #: GT Hier, phase "controller": env steps of the task-agnostic goal-reaching controller in
    #: state space (SAC with HER, 25-step paths, the env reset every 10 paths).
    gt_hier_controller_steps: int
    #: GT Hier: random-action steps before the controller's first update.
    gt_hier_controller_learning_starts: int
    #: GT Hier: controller gradient updates per env step.
    gt_hier_controller_utd: float
    #: GT Hier: the controller's replay capacity in transitions.
    gt_hier_controller_buffer_size: int
    #: GT Hier: controller env steps between checkpoints.
    gt_hier_controller_checkpoint_every: int
    #: GT Hier, phase "high": high-level decisions (each = 25 env steps of the frozen controller
    #: toward a 6-d goal state; 10 per episode).
    gt_hier_high_steps: int
    #: GT Hier: random goals before the high level's first update.
    gt_hier_high_learning_starts: int
    #: GT Hier: high-level gradient updates per decision.
    gt_hier_high_utd: float
    #: GT Hier: high-level decisions between checkpoints (its buffer holds the whole phase).
    gt_hier_high_checkpoint_every: int
    #: Evaluation episodes pictured (initial image, decoded latent goals, final image).
    figure_episodes: int = 3

    def to_dict(self) -> dict:
        return asdict(self)

    def ifig_env_steps(self) -> int:
        goal_steps = spec.MAX_EPISODE_STEPS // 10
        return self.explore_steps + self.controller_steps + self.meta_steps * goal_steps


PRESETS: dict[str, Preset] = {
    # Every phase runs and writes every file; the numbers are no result. The evaluation uses
    # the first 20 of the 100 fixed episodes (an IFIG episode is 250 rendered steps, about 1.5 s
    # here, so all 100 on both tasks would alone take 5 minutes).
    "smoke": Preset(
        name="smoke", seeds=1, eval_episodes=20,
        explore_steps=500, vae_updates=150,
        controller_steps=500, controller_learning_starts=100, controller_updates_per_step=1,
        skewfit_rounds=2, vae_finetune_updates=20,
        meta_steps=20, meta_learning_starts=10, meta_updates_per_step=2, meta_checkpoint_every=10,
        pixel_flat_steps=500, pixel_flat_learning_starts=100, pixel_flat_utd=0.25, pixel_flat_buffer_size=500,
        pixel_flat_checkpoint_every=250,
        gt_flat_steps=1_000, gt_flat_learning_starts=100, gt_flat_utd=1, gt_flat_buffer_size=1_000,
        gt_flat_checkpoint_every=500,
        gt_hier_controller_steps=1_500, gt_hier_controller_learning_starts=100, gt_hier_controller_utd=1,
        gt_hier_controller_buffer_size=1_500, gt_hier_controller_checkpoint_every=500,
        gt_hier_high_steps=20, gt_hier_high_learning_starts=10, gt_hier_high_utd=2, gt_hier_high_checkpoint_every=10,
        figure_episodes=2,
    ),
    # About 15 minutes per task for IFIG on 2 cores: the controller gets 20k steps (Skew-Fit's
    # pusher needs ~450k for 4 cm puck accuracy, so expect hand reaching, little pushing), the
    # meta-controller 1,000 decisions (100 episodes), evaluation all 100 episodes.
    "quick": Preset(
        name="quick", seeds=1, eval_episodes=spec.EVAL_SET_SIZE,
        explore_steps=5_000, vae_updates=3_000,
        controller_steps=20_000, controller_learning_starts=1_000, controller_updates_per_step=1,
        skewfit_rounds=3, vae_finetune_updates=500,
        meta_steps=1_000, meta_learning_starts=100, meta_updates_per_step=4, meta_checkpoint_every=200,
        # Baselines: IFIG's 50k env steps each. Pixel Flat at 0.25 updates per step (12k CNN updates,
        # ~25 min of updates + ~5 min of rendering); the ground-truth SACs are cheap and get 1.
        pixel_flat_steps=50_000, pixel_flat_learning_starts=1_000, pixel_flat_utd=0.25, pixel_flat_buffer_size=50_000,
        pixel_flat_checkpoint_every=10_000,
        gt_flat_steps=50_000, gt_flat_learning_starts=1_000, gt_flat_utd=1, gt_flat_buffer_size=50_000,
        gt_flat_checkpoint_every=10_000,
        gt_hier_controller_steps=25_000, gt_hier_controller_learning_starts=1_000, gt_hier_controller_utd=1,
        gt_hier_controller_buffer_size=25_000, gt_hier_controller_checkpoint_every=5_000,
        gt_hier_high_steps=1_000, gt_hier_high_learning_starts=100, gt_hier_high_utd=4, gt_hier_high_checkpoint_every=200,
    ),
    # The paper's scale (Skew-Fit's pusher: ~450k env steps for the controller); for a cluster.
    "paper": Preset(
        name="paper", seeds=3, eval_episodes=spec.EVAL_SET_SIZE,
        explore_steps=10_000, vae_updates=20_000,
        controller_steps=450_000, controller_learning_starts=10_000, controller_updates_per_step=1,
        skewfit_rounds=15, vae_finetune_updates=1_000,
        meta_steps=20_000, meta_learning_starts=1_000, meta_updates_per_step=1, meta_checkpoint_every=1_000,
        # Baselines: IFIG's 960k env steps each, one update per step; 1M-transition buffers hold a
        # whole run (Pixel Flat's: about 13.9 GB of uint8 images, see pixel_flat_buffer_size).
        pixel_flat_steps=960_000, pixel_flat_learning_starts=10_000, pixel_flat_utd=1, pixel_flat_buffer_size=1_000_000,
        pixel_flat_checkpoint_every=50_000,
        gt_flat_steps=960_000, gt_flat_learning_starts=10_000, gt_flat_utd=1, gt_flat_buffer_size=1_000_000,
        gt_flat_checkpoint_every=50_000,
        gt_hier_controller_steps=460_000, gt_hier_controller_learning_starts=10_000, gt_hier_controller_utd=1,
        gt_hier_controller_buffer_size=460_000, gt_hier_controller_checkpoint_every=50_000,
        gt_hier_high_steps=20_000, gt_hier_high_learning_starts=1_000, gt_hier_high_utd=1, gt_hier_high_checkpoint_every=1_000,
    ),
}

DEFAULT_PRESET = "quick"


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}") from None


def preset_from_dict(values: dict) -> Preset:
    known = {f.name for f in fields(Preset)}
    return Preset(**{k: v for k, v in values.items() if k in known})
