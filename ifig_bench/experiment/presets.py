"""Experiment scales: ``smoke`` (the whole pipeline in minutes), ``quick`` (a meaningful
experiment of tens of minutes per method on 2 cores) and ``paper`` (the paper's scale, for a
cluster).

A preset is a few shared numbers (seeds, evaluation episodes) and a budget per trained method,
of the type its registry record names (ifig_bench/methods/budgets.py documents every field).
Budgets are counted in env steps (one step = 0.1 s of simulated time, TASK_SPEC) and gradient
updates; measured rates on 2 cores (docs/results/speed.md, and ``run``'s own warm-up): about 170 env
steps/s with the 48x48 image rendered, about 120 SAC updates/s for a 400-300 MLP, about 9 for
Pixel Flat's CNN SAC with separate actor and critic CNNs.

The baselines get the same env-step budget as IFIG in every preset (``IFIGBudget.env_steps()``:
50k in ``quick``, 960k in ``paper``), so Table 1 compares methods at equal experience.

Run directories made before budgets were grouped per method store the preset as one flat dict
(``gt_flat_steps``, ``controller_updates_per_step``, ...): :func:`upgrade_preset_dict` reads
those too.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from ifig_bench.methods import budget_owner, get_method, task_budget_key
from ifig_bench.methods.budgets import CloningBudget, GTHierBudget, IFIGBudget, SACBudget, budget_from_dict
from tasks import spec


@dataclass(frozen=True)
class Preset:
    """One experiment scale. Every field is recorded in the run's config.json."""

    name: str
    #: Training seeds when ``--seeds`` is not given.
    seeds: int
    #: Evaluation episodes: the first N of the task's fixed evaluation set (TASK_SPEC: all 100).
    eval_episodes: int
    #: Evaluation episodes pictured (initial image, decoded latent goals, final image).
    figure_episodes: int
    #: Method name -> its budget (a variant without one spends its base method's: ``Method.budget_of``).
    budgets: dict = field(default_factory=dict, hash=False)

    def to_dict(self) -> dict:
        return asdict(self)

    def budget(self, method: str, task: str | None = None):
        """The budget of ``method`` on ``task`` (its task entry where the preset has one, e.g.
        ``"gt-hier:multi"``, else the method's own; None for a reference row, which trains nothing)."""
        record = get_method(method)
        if not record.trains:
            return None
        key = record.budget_key_in(self.budgets, task)
        try:
            return self.budgets[key]
        except KeyError:
            raise ValueError(f"preset {self.name!r} has no budget for {key!r}") from None


#: GT Hier's `quick` controller, one object for GT Hier and GT Hier + goal: the same phase budget
#: is what lets them share the controller (shared_phases.py).
QUICK_HIER_CONTROLLER = SACBudget(steps=60_000, learning_starts=2_000, utd=1, buffer_size=60_000,
                                  checkpoint_every=10_000)
#: ... and on the multi task, where two pucks need more experience: under an oracle high level
#: (validation episodes, seed 0; Still 6.45 cm there) the controller scores 6.53 cm at 60k steps,
#: 5.27 at 90k, 4.03 at 120k and 2.39 at 150k (docs/methods.md, "GT Hier on the multi task").
QUICK_HIER_MULTI_CONTROLLER = SACBudget(steps=150_000, learning_starts=2_000, utd=1, buffer_size=150_000,
                                        checkpoint_every=10_000)
#: GT Hier's `quick` high level, on every task: one update per decision, not four. Four overfit
#: the few transitions of each instruction. On validation, 4,000 decisions, each seed's own
#: controller: multi task (Still 6.45 cm) seeds 0-2 6.23 / 5.77 / 6.32 cm with 1, 6.78 / 6.99 /
#: 6.61 with 4 (session 19); single task (Still 11.78) 7.91 / 7.90 / 7.34 with 1, 9.22 / 8.84 / 7.41 with 4 (session 24)
#: (docs/methods.md, "GT Hier's high level on the single task: one update per decision").
QUICK_HIER_HIGH = SACBudget(steps=4_000, learning_starts=200, utd=1, checkpoint_every=500)
#: GT Hier + goal's `quick` high level (its own budget key; frozen in session 9).
QUICK_HIER_GOAL_HIGH = SACBudget(steps=2_000, learning_starts=200, utd=4, checkpoint_every=500)
#: GT Hier + goal's high level on the multi task, with the 150k controller: on validation episodes
#: (Still 6.45 cm) seeds 0-2 scored 6.13 cm on average at 1,500 decisions, 5.52 at 3,000 and 4.61
#: at 6,000 (docs/methods.md, "GT Hier + goal on the multi task: more decisions (session 19)").
QUICK_HIER_GOAL_MULTI_HIGH = replace(QUICK_HIER_GOAL_HIGH, steps=6_000)

PRESETS: dict[str, Preset] = {
    # Every phase runs and writes every file; the numbers are no result. The evaluation uses
    # the first 20 of the 100 fixed episodes (an IFIG episode is 250 rendered steps, about 1.5 s
    # here, so all 100 on both tasks would alone take 5 minutes).
    "smoke": Preset(name="smoke", seeds=1, eval_episodes=20, figure_episodes=2, budgets={
        "pixel-flat": SACBudget(steps=500, learning_starts=100, utd=0.25, buffer_size=500, checkpoint_every=250),
        "gt-flat": SACBudget(steps=1_000, learning_starts=100, utd=1, buffer_size=1_000, checkpoint_every=500),
        "gt-hier": GTHierBudget(
            controller=SACBudget(steps=1_500, learning_starts=100, utd=1, buffer_size=1_500, checkpoint_every=500),
            high=SACBudget(steps=20, learning_starts=10, utd=2, checkpoint_every=10)),
        "ifig": IFIGBudget(
            explore_steps=500, vae_updates=150,
            controller=SACBudget(steps=500, learning_starts=100, utd=1),
            skewfit_rounds=2, vae_finetune_updates=20,
            meta=SACBudget(steps=20, learning_starts=10, utd=2, checkpoint_every=10)),
        "pixel-flat-bc": CloningBudget(demonstrations=4, updates=40, checkpoint_every=20),
    }),
    # About 15 minutes per task for IFIG on 2 cores: the controller gets 20k steps (Skew-Fit's
    # pusher needs ~450k for 4 cm puck accuracy, so expect hand reaching, little pushing), the
    # meta-controller 1,000 decisions (100 episodes), evaluation all 100 episodes.
    "quick": Preset(name="quick", seeds=1, eval_episodes=spec.EVAL_SET_SIZE, figure_episodes=3, budgets={
        # Baselines: IFIG's 50k env steps each. Pixel Flat at 0.25 updates per step (12k CNN updates,
        # ~25 min of updates + ~5 min of rendering): the CNN SAC is the slowest learner here (about 9
        # updates/s on 2 cores); the ground-truth SACs are cheap and get 1.
        "pixel-flat": SACBudget(steps=50_000, learning_starts=1_000, utd=0.25, buffer_size=50_000,
                                checkpoint_every=10_000),
        # GT Flat (and its + goal variant): 5k random steps first (docs/methods.md), then one update per step.
        "gt-flat": SACBudget(steps=50_000, learning_starts=5_000, utd=1, buffer_size=50_000, checkpoint_every=10_000),
        # GT Hier: a 60k-step controller (it pushes a puck from 9.0 to 2.9 cm of its goal at 60k
        # steps, and only to 8.4 at 30k: docs/methods.md), then 4,000 high-level decisions (400
        # episodes, 100k env steps of the frozen controller; session 11: with its target form the
        # validation error fell from 11.47 / 8.23 cm at 2,000 to 9.99 / 6.47 at 4,000, seeds 0 / 1),
        # where the paper-sized 1,000 gave 100 episodes for 15-22 instructions; one update per
        # decision since session 24 (QUICK_HIER_HIGH).
        "gt-hier": GTHierBudget(controller=QUICK_HIER_CONTROLLER, high=QUICK_HIER_HIGH),
        # GT Hier + goal: GT Hier's controller (the same phase: shared_phases.py) and the 2,000
        # decisions its configuration was frozen with in session 9 (before session 11 it spent
        # GT Hier's budget, which then had 2,000)
        "gt-hier-goal": GTHierBudget(controller=QUICK_HIER_CONTROLLER, high=QUICK_HIER_GOAL_HIGH),
        # Both on the multi task: the longer controller (one phase for both again); GT Hier's high
        # level keeps its 4,000 decisions (more made it worse on validation: docs/methods.md) at
        # one update each, GT Hier + goal's gets 6,000.
        task_budget_key("gt-hier", "multi"): GTHierBudget(controller=QUICK_HIER_MULTI_CONTROLLER,
                                                          high=QUICK_HIER_HIGH),
        task_budget_key("gt-hier-goal", "multi"): GTHierBudget(controller=QUICK_HIER_MULTI_CONTROLLER,
                                                               high=QUICK_HIER_GOAL_MULTI_HIGH),
        "ifig": IFIGBudget(
            explore_steps=5_000, vae_updates=3_000,
            controller=SACBudget(steps=20_000, learning_starts=1_000, utd=1),
            skewfit_rounds=3, vae_finetune_updates=500,
            meta=SACBudget(steps=1_000, learning_starts=100, utd=4, checkpoint_every=200)),
        # Pixel BC: the 1,500 oracle episodes Pixel Flat + demos + BC learns from (about 24k rendered
        # env steps) and 10k cloning updates, session 34's diagnostic (8.19 cm on validation at 10k,
        # 13.01 at 5k): about 20 min of updates on 2 cores.
        "pixel-flat-bc": CloningBudget(demonstrations=1_500, updates=10_000, checkpoint_every=2_500),
    }),
    # The paper's scale (Skew-Fit's pusher: ~450k env steps for the controller); for a cluster.
    "paper": Preset(name="paper", seeds=3, eval_episodes=spec.EVAL_SET_SIZE, figure_episodes=3, budgets={
        # Baselines: IFIG's 960k env steps each, one update per step; 1M-transition buffers hold a
        # whole run. Pixel Flat's stores uint8 images twice per transition (SB3's dict buffer keeps obs
        # and next obs): about 13.9 kB per transition, so 13.9 GB of RAM (and as much disk per checkpoint).
        "pixel-flat": SACBudget(steps=960_000, learning_starts=10_000, utd=1, buffer_size=1_000_000,
                                checkpoint_every=50_000),
        "gt-flat": SACBudget(steps=960_000, learning_starts=10_000, utd=1, buffer_size=1_000_000,
                             checkpoint_every=50_000),
        "gt-hier": GTHierBudget(
            controller=SACBudget(steps=460_000, learning_starts=10_000, utd=1, buffer_size=460_000,
                                 checkpoint_every=50_000),
            high=SACBudget(steps=20_000, learning_starts=1_000, utd=1, checkpoint_every=1_000)),
        "ifig": IFIGBudget(
            explore_steps=10_000, vae_updates=20_000,
            controller=SACBudget(steps=450_000, learning_starts=10_000, utd=1),
            skewfit_rounds=15, vae_finetune_updates=1_000,
            meta=SACBudget(steps=20_000, learning_starts=1_000, utd=1, checkpoint_every=1_000)),
        # Pixel BC is not in the paper: ten times quick's data and updates.
        "pixel-flat-bc": CloningBudget(demonstrations=15_000, updates=100_000, checkpoint_every=10_000),
    }),
}

DEFAULT_PRESET = "quick"


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}") from None


# -- run directories of the older, flat format ------------------------------------------------
def _legacy_sac(values: dict, steps: str, learning_starts: str, utd: str, buffer_size: str | None = None,
                checkpoint_every: str | None = None) -> dict | None:
    keys = [steps, learning_starts, utd] + [k for k in (buffer_size, checkpoint_every) if k]
    if not all(k in values for k in keys):
        return None
    return {"steps": values[steps], "learning_starts": values[learning_starts], "utd": values[utd],
            "buffer_size": values[buffer_size] if buffer_size else None,
            "checkpoint_every": values[checkpoint_every] if checkpoint_every else None}


def _legacy_budgets(values: dict) -> dict:
    """The per-method budgets of a flat preset dict, for the methods whose fields it has."""
    out = {}
    for method, prefix in (("pixel-flat", "pixel_flat"), ("gt-flat", "gt_flat")):
        budget = _legacy_sac(values, f"{prefix}_steps", f"{prefix}_learning_starts", f"{prefix}_utd",
                             f"{prefix}_buffer_size", f"{prefix}_checkpoint_every")
        if budget is not None:
            out[method] = budget
    controller = _legacy_sac(values, "gt_hier_controller_steps", "gt_hier_controller_learning_starts",
                             "gt_hier_controller_utd", "gt_hier_controller_buffer_size",
                             "gt_hier_controller_checkpoint_every")
    high = _legacy_sac(values, "gt_hier_high_steps", "gt_hier_high_learning_starts", "gt_hier_high_utd",
                       checkpoint_every="gt_hier_high_checkpoint_every")
    if controller is not None and high is not None:
        out["gt-hier"] = {"controller": controller, "high": high}
    controller = _legacy_sac(values, "controller_steps", "controller_learning_starts", "controller_updates_per_step")
    meta = _legacy_sac(values, "meta_steps", "meta_learning_starts", "meta_updates_per_step",
                       checkpoint_every="meta_checkpoint_every")
    own = ("explore_steps", "vae_updates", "skewfit_rounds", "vae_finetune_updates")
    if controller is not None and meta is not None and all(k in values for k in own):
        out["ifig"] = {"explore_steps": values["explore_steps"], "vae_updates": values["vae_updates"],
                       "controller": controller, "skewfit_rounds": values["skewfit_rounds"],
                       "vae_finetune_updates": values["vae_finetune_updates"], "meta": meta}
    return out


def upgrade_preset_dict(values: dict) -> dict:
    """A stored preset (config.json's ``preset``) in today's form: ``name``, ``seeds``,
    ``eval_episodes``, ``figure_episodes`` (those it has) and ``budgets``. A run made before budgets
    were grouped per method stored one flat dict: its fields are regrouped."""
    if "budgets" in values:
        return dict(values)
    shared = {k: values[k] for k in ("name", "seeds", "eval_episodes", "figure_episodes") if k in values}
    return {**shared, "budgets": _legacy_budgets(values)}


def preset_from_dict(values: dict) -> Preset:
    """A Preset from a stored preset of either format (budgets of unknown methods are dropped)."""
    values = upgrade_preset_dict(values)
    budgets = {}
    for name, budget in values.get("budgets", {}).items():
        try:
            budget_type = get_method(budget_owner(name)).budget_type
        except ValueError:
            continue
        if budget_type is not None:
            budgets[name] = budget_from_dict(budget_type, budget)
    return Preset(name=values["name"], seeds=values["seeds"], eval_episodes=values["eval_episodes"],
                  figure_episodes=values.get("figure_episodes", 3), budgets=budgets)
