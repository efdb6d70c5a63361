"""What a preset gives a method to spend: env steps and gradient updates, per training phase.

Plain data, no torch: presets (ifig_bench/experiment/presets.py) hold one budget per method, and
a method's record (ifig_bench/methods/__init__.py) names the budget type it takes. Every SAC
phase (Pixel Flat, GT Flat, both levels of GT Hierarchical, IFIG's controller and
meta-controller) is budgeted by one :class:`SACBudget`; IFIG adds the fields of its own phases.

Update-to-data ratios (``utd``) are gradient updates per env step (or per decision for the
goal-choosing levels): 1 is the paper's (rlkit's) default; below 1 means one update every 1/utd
steps (``ifig_bench.methods.sac.utd_schedule``).
"""

from __future__ import annotations

from dataclasses import dataclass

from tasks import spec


@dataclass(frozen=True)
class SACBudget:
    """One SAC phase's budget."""

    #: Steps of the phase: env steps for a flat policy or a goal-reaching controller, decisions
    #: (each = 25 env steps of a frozen controller) for a goal-choosing level.
    steps: int
    #: Random-action steps before the first gradient update (SB3 ``learning_starts``).
    learning_starts: int
    #: Gradient updates per step (update-to-data ratio): a whole number, or 1/k.
    utd: float
    #: Replay capacity in transitions; None: the whole phase (``steps + 1``, or for IFIG's
    #: controller the steps its Skew-Fit rounds run).
    buffer_size: int | None = None
    #: Steps between checkpoints (model + replay buffer); None for IFIG's controller, which
    #: checkpoints after every Skew-Fit round.
    checkpoint_every: int | None = None

    @property
    def replay_capacity(self) -> int:
        return self.steps + 1 if self.buffer_size is None else self.buffer_size

    def updates(self) -> float:
        """Gradient updates the phase makes."""
        return (self.steps - self.learning_starts) * self.utd


@dataclass(frozen=True)
class GTHierBudget:
    """GT Hierarchical: a goal-reaching controller in state space, then the high level."""

    #: Phase "controller": env steps of the task-agnostic goal-reaching controller (SAC with HER,
    #: 25-step paths, the env reset every 10 paths).
    controller: SACBudget
    #: Phase "high": high-level decisions (each = 25 env steps of the frozen controller toward a
    #: 6-d goal state; 10 per episode); its buffer holds the whole phase.
    high: SACBudget


@dataclass(frozen=True)
class IFIGBudget:
    """IFIG's four phases."""

    #: Phase "explore": env steps of uniformly random actions whose frames train the VAE and seed
    #: Skew-Fit's goal pool.
    explore_steps: int
    #: Phase "vae": Adam updates (batch 64) of the beta-VAE on the exploration frames.
    vae_updates: int
    #: Phase "skewfit": the goal-reaching controller (SAC with HER); its env steps are split into
    #: ``skewfit_rounds`` rounds, each ending in a checkpoint.
    controller: SACBudget
    #: Skew-Fit rounds; after each, the VAE is fine-tuned on skewed data and the replay buffer is
    #: re-encoded, and a checkpoint is written.
    skewfit_rounds: int
    #: VAE fine-tuning updates per Skew-Fit round, on frames drawn by p(z)^alpha.
    vae_finetune_updates: int
    #: Phase "meta": meta-controller decisions (each = 25 env steps of the frozen controller; 10
    #: per episode); cheap updates (a 128-128 MLP).
    meta: SACBudget

    def env_steps(self) -> int:
        """Env steps of a whole IFIG run: the baselines get as many in every preset."""
        goal_steps = spec.MAX_EPISODE_STEPS // 10
        return self.explore_steps + self.controller.steps + self.meta.steps * goal_steps


@dataclass(frozen=True)
class CloningBudget:
    """A behaviour-cloning method (not in the paper): the scripted oracle's episodes, then updates
    of the actor alone on them, no env steps of its own."""

    #: Oracle episodes on training layouts (reset seeds from the run's seed + 1,000,000).
    demonstrations: int
    #: Cloning updates of the actor (batch 64).
    updates: int
    #: Updates between checkpoints.
    checkpoint_every: int

    def __post_init__(self):
        for name in ("demonstrations", "updates", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"CloningBudget.{name} {value!r} must be a whole number >= 1")


def budget_from_dict(budget_type, values: dict):
    """A budget of ``budget_type`` from its ``asdict`` form (as config.json stores it): every
    nested dict is a :class:`SACBudget`."""
    return budget_type(**{k: SACBudget(**v) if isinstance(v, dict) else v for k, v in values.items()})
