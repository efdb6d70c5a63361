"""The method registry: one :class:`Method` record per method, and everything else reads it.

``run`` and ``sweep`` train and evaluate every method listed here unless ``--method`` picks
some; ``evaluate`` scores the ones that need no training; tables and plots take their order,
labels, colours and learning curves from here; the runner's estimate takes the budget and the
evaluation length. Importing this module imports no torch: trainers are built by their
factories, on first use.

A trained method's trainer has ``phases`` (names, run in order, each resumable),
``run_phase(name, ctx)`` (``ctx.budget`` is the preset's budget for the method),
``make_policy(ctx)`` (the evaluation policy, ``reset``/``act``), ``needs_images`` (whether the
evaluation env renders), ``plan(budget)`` (env steps and updates per phase by update kind, for
the estimate), ``hyperparameters()`` (for config.json), ``parameter_counts(task)`` and
optionally ``figures(ctx, env, policy, episodes)``.

The reference rows need no training: ``oracle`` (scripted pusher on ground truth, the task's
upper bound on that backend), ``still`` (zero action, the error of doing nothing) and
``random`` (uniform random actions, seeded). The paper's baselines are "pixel-flat", "gt-flat"
and "gt-hier".

A variant of a method is one more record: its hyperparameters as overrides of the method's
config, and the budget it spends, e.g.::

    "gt-flat-400": Method("gt-flat-400", "GT Flat 400-300", "GT Flat with a 400-300 MLP", "tab:olive",
                          make_trainer=partial(_gt_flat, "gt-flat-400", net_arch=(400, 300)),
                          budget_type=SACBudget, budget_of="gt-flat", curve=_flat_curve("gt-flat-400")),
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ifig_bench.methods.budgets import CloningBudget, GTHierBudget, IFIGBudget, SACBudget
from ifig_bench.methods.reference import OraclePolicy, RandomPolicy, StillPolicy

#: The paper's Figure 5 divides the flat methods' env steps by this.
FLAT_STEP_DIVISOR = 10


@dataclass(frozen=True)
class CurveSource:
    """Where a method's top-level learning curve is and how its steps map onto Figure 5's axis."""

    #: ``curves/<name>.csv`` of the run directory
    name: str
    #: the column counting the trained policy's steps
    x_column: str
    #: Figure 5's x = x_column / x_divisor
    x_divisor: float = 1.0


#: Joins a budget key and a task in a preset's budgets: ``"gt-hier:multi"`` is GT Hier's budget on
#: the multi task, where it differs from the method's own (``"gt-hier"``, every other task).
TASK_BUDGET_SEPARATOR = ":"


def task_budget_key(key: str, task: str) -> str:
    """The key of budget ``key``'s entry for ``task`` in a preset's budgets."""
    return f"{key}{TASK_BUDGET_SEPARATOR}{task}"


def budget_owner(key: str) -> str:
    """The method a preset's budget key belongs to: ``"gt-hier:multi"`` -> ``"gt-hier"``."""
    return key.split(TASK_BUDGET_SEPARATOR)[0]


@dataclass(frozen=True)
class Method:
    """One method, everything the runner, sweep, tables and plots need to know of it."""

    #: Its name on the command line and in run directories.
    name: str
    #: Its name in figures ("GT Hier.").
    label: str
    #: One line: what it is.
    description: str
    #: Its matplotlib colour in figures.
    colour: str
    #: A trained method: () -> its trainer (see the module docstring).
    make_trainer: Callable[[], object] | None = None
    #: A reference row: (task, seed) -> its evaluation policy.
    make_policy: Callable[[str, int], object] | None = None
    #: A trained method: the type of its budget in the presets (ifig_bench/methods/budgets.py).
    budget_type: type | None = None
    #: The method whose budget it spends in a preset that gives it none of its own (a variant's
    #: base method); None: it needs its own.
    budget_of: str | None = None
    #: A trained method: where its top-level learning curve is (Figure 5); None for a method with no
    #: training episodes of its own (a cloning method: its loss curve is not Figure 5's).
    curve: CurveSource | None = None
    #: Its result does not depend on the seed (no training, no randomness): ``sweep`` runs its first
    #: seed only, and the cross-engine verdict needs one seed per engine.
    seed_free: bool = False
    #: Share of the 250 steps an evaluation episode takes on average (the estimate; the Oracle
    #: succeeds, and so stops, early).
    eval_step_fraction: float = 1.0
    #: A picture each run draws into its figures/ that ``plot`` lines up across engines, and its
    #: caption (IFIG's imagined goals, paper Figure 6).
    picture: str | None = None
    picture_caption: str = ""

    def __post_init__(self):
        if (self.make_trainer is None) == (self.make_policy is None):
            raise ValueError(f"method {self.name!r}: give make_trainer (trained) or make_policy (reference), "
                             f"one of them")
        if self.trains and self.budget_type is None:
            raise ValueError(f"trained method {self.name!r} needs a budget_type")
        if self.trains and self.curve is None and self.budget_type is not CloningBudget:
            raise ValueError(f"trained method {self.name!r} needs a curve (only a cloning method has none)")

    @property
    def trains(self) -> bool:
        return self.make_trainer is not None

    def budget_key_in(self, budgets, task: str | None = None) -> str:
        """The key of its budget in ``budgets`` (a preset's): its own name where the preset gives
        it a budget, else ``budget_of``'s; on ``task``, that key's task entry
        (:func:`task_budget_key`, e.g. ``"gt-hier:multi"``) where the preset has one."""
        key = self.name if self.name in budgets or not self.budget_of else self.budget_of
        if task is not None and task_budget_key(key, task) in budgets:
            return task_budget_key(key, task)
        return key

    def trainer(self):
        """Its trainer; a reference row's has no phases and makes its policy."""
        return self.make_trainer() if self.trains else ReferenceTrainer(self)

    def parameter_counts(self, task: str) -> dict:
        """Parameters of its networks on ``task`` (none for a reference row)."""
        return self.trainer().parameter_counts(task)


class ReferenceTrainer:
    """The runner's view of a reference row: nothing to train, a policy to evaluate."""

    phases: tuple[str, ...] = ()
    needs_images = False

    def __init__(self, method: Method):
        self.method = method
        self.name = method.name

    def hyperparameters(self) -> dict:
        return {}

    def parameter_counts(self, task: str) -> dict:
        return {}

    def plan(self, budget) -> list[dict]:
        return []

    def make_policy(self, ctx):
        return self.method.make_policy(ctx.task, ctx.seed)


# -- trainer factories (torch and SB3 are imported only when a method runs) --------------------
def _pixel_flat(name: str = "pixel-flat", **overrides):
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, FlatSACTrainer, PixelFlatConfig

    return FlatSACTrainer(name, IMAGE_INSTRUCTION, PixelFlatConfig(**overrides))


def _gt_flat(name: str = "gt-flat", **overrides):
    from ifig_bench.methods.flat_sac import STATE_INSTRUCTION, FlatSACTrainer, GTFlatConfig

    return FlatSACTrainer(name, STATE_INSTRUCTION, GTFlatConfig(**overrides))


def _gt_flat_goal(name: str = "gt-flat-goal", **overrides):
    from ifig_bench.methods.flat_sac import STATE_INSTRUCTION_GOAL, FlatSACTrainer, GTFlatConfig

    return FlatSACTrainer(name, STATE_INSTRUCTION_GOAL, GTFlatConfig(**overrides))


def _gt_flat_relabel(name: str = "gt-flat-relabel", **overrides):
    from ifig_bench.methods.flat_sac import STATE_INSTRUCTION, FlatSACTrainer, GTFlatConfig

    # the paper's observation; 80 % of sampled transitions get another feasible instruction of their
    # layout (instruction_relabel.py; HER's 4 relabelled per real one; docs/methods.md, session 23)
    return FlatSACTrainer(name, STATE_INSTRUCTION, GTFlatConfig(**{"instruction_relabel_fraction": 0.8, **overrides}))


def _gt_flat_demo_bc(name: str = "gt-flat-demo-bc", **overrides):
    from ifig_bench.methods.flat_sac import STATE_INSTRUCTION, FlatSACTrainer, GTFlatConfig

    # the paper's observation; its replay starts with 1,500 episodes of the scripted oracle on
    # training layouts, and its actor loss adds a Q-filtered behaviour-cloning term on them, weight
    # 100 (FastSAC demonstration_bc; docs/methods.md, session 32)
    return FlatSACTrainer(name, STATE_INSTRUCTION,
                          GTFlatConfig(**{"demonstrations": 1500, "demonstration_bc": 100.0, **overrides}))


def _pixel_flat_demo_bc(name: str = "pixel-flat-demo-bc", **overrides):
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION, FlatSACTrainer, PixelFlatConfig

    # the paper's Pixel Flat (image and instruction) with GT Flat + demos + BC's setting unchanged:
    # 1,500 oracle episodes first in its replay, a Q-filtered cloning term of weight 100
    # (docs/methods.md, "Pixel Flat + demos + BC")
    return FlatSACTrainer(name, IMAGE_INSTRUCTION,
                          PixelFlatConfig(**{"demonstrations": 1500, "demonstration_bc": 100.0, **overrides}))


def _gt_hier(name: str = "gt-hier", **overrides):
    from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer

    # its high level picks one object and a target for it, at most 30 cm from where that object
    # started (gt_hier.TargetGoals); the controller gets goals of its own training kind toward it
    # (docs/methods.md, session 11: 9.42 cm on validation over seeds 0-2, the step form 11.39)
    return GTHierTrainer(GTHierConfig(**{"high_goal_anchor": "start", "high_goal_form": "target",
                                         "high_target_reach": 0.3, **overrides}), name=name)


def _gt_hier_relabel(**overrides):
    # GT Hier's configuration; 80 % of the high level's sampled decisions get another instruction
    # feasible for their layout (instruction_relabel.DecisionRelabelBuffer; as GT Flat + relabel);
    # its high level's entropy coefficient is fixed at 0.01 (docs/methods.md, session 27: lower
    # validation error than SB3's learnt one on every seed)
    return _gt_hier(name="gt-hier-relabel", **{"high_instruction_relabel_fraction": 0.8, "high_ent_coef": 0.01,
                                               **overrides})


def _gt_hier_relabel_demo(**overrides):
    # GT Hier + relabel whose high level's replay starts with 300 episodes of the oracle high level
    # on training layouts (gt_hier.add_demonstrations): its critic had undervalued the pushes it had
    # not seen (docs/methods.md, session 30: multi-task validation 4.11 cm against 5.45 on seed 0),
    # sampled under their own instruction only (session 31: 3.99 +- 0.31 cm against 4.53 +- 0.67 on
    # high-level seeds 0-2 when relabelled like the learner's own decisions)
    return _gt_hier(name="gt-hier-relabel-demo", **{"high_instruction_relabel_fraction": 0.8, "high_ent_coef": 0.01,
                                                    "high_demonstrations": 300, "high_demonstration_relabel": False,
                                                    **overrides})


def _gt_hier_goal(**overrides):
    from ifig_bench.methods.gt_hier import GTHierConfig, GTHierTrainer

    # its high level picks one object's next target (gt_hier.TargetGoals), a step of at most 15 cm
    # from where it is now, which its goal offsets say directly (docs/methods.md, session 9)
    return GTHierTrainer(GTHierConfig(**{"high_context": "goal", "high_goal_form": "target",
                                         "high_target_reach": 0.15, **overrides}), name="gt-hier-goal")


def _ifig(**overrides):
    from ifig_bench.methods.ifig import IFIGConfig, IFIGTrainer

    return IFIGTrainer(IFIGConfig(**overrides))


def _pixel_flat_bc(name: str = "pixel-flat-bc", **overrides):
    from ifig_bench.methods.cloned_flat import CloningConfig, CloningTrainer
    from ifig_bench.methods.flat_sac import IMAGE_INSTRUCTION

    # Pixel Flat's actor cloned alone from the oracle's episodes, images shifted by up to 4 pixels;
    # no RL (docs/methods.md, "Pixel Flat + demos + BC: tuning on validation episodes")
    return CloningTrainer(name, IMAGE_INSTRUCTION, CloningConfig(**overrides))


def _flat_curve(name: str) -> CurveSource:
    """A flat SAC's curve: ``curves/<name with _>.csv`` per episode, env steps / 10 on Figure 5."""
    return CurveSource(name.replace("-", "_"), "env_step", FLAT_STEP_DIVISOR)


#: In the paper's Table 1 order: the baselines, IFIG, then variants of ours, then the reference rows.
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("pixel-flat", "Pixel Flat", "Pixel Flat: SAC from [image; instruction] (CNN 32/64/64 + FC 64-64)",
           "tab:orange", make_trainer=_pixel_flat, budget_type=SACBudget, curve=_flat_curve("pixel-flat")),
    Method("gt-flat", "GT Flat", "GT Flat: SAC from ground-truth [state; instruction] (MLP 256-256)",
           "tab:green", make_trainer=_gt_flat, budget_type=SACBudget, curve=_flat_curve("gt-flat")),
    Method("gt-hier", "GT Hier.",
           "GT Hierarchical: state-goal controller (HER) + high level choosing one object's target from its start",
           "tab:purple", make_trainer=_gt_hier, budget_type=GTHierBudget, curve=CurveSource("high_level", "decision")),
    Method("ifig", "IFIG",
           "IFIG: beta-VAE + Skew-Fit goal-reaching controller + meta-controller imagining latent goals",
           "tab:blue", make_trainer=_ifig, budget_type=IFIGBudget, curve=CurveSource("meta", "meta_step"),
           picture="imagined_goals.png", picture_caption="imagined goals"),
    Method("gt-flat-goal", "GT Flat + goal",
           "GT Flat that also sees each scored object's goal offset (not the paper's; "
           "shows what the paper's observation withholds)", "tab:cyan", make_trainer=_gt_flat_goal,
           budget_type=SACBudget, budget_of="gt-flat", curve=_flat_curve("gt-flat-goal")),
    Method("gt-flat-relabel", "GT Flat + relabel",
           "GT Flat (the paper's observation) whose replay gives sampled transitions other instructions "
           "feasible for their layout (hindsight instruction relabelling; not the paper's)", "tab:red",
           make_trainer=_gt_flat_relabel, budget_type=SACBudget, budget_of="gt-flat",
           curve=_flat_curve("gt-flat-relabel")),
    Method("gt-flat-demo-bc", "GT Flat + demos + BC",
           "GT Flat (the paper's observation) whose replay starts with episodes of the scripted oracle on "
           "training layouts, its actor also cloning them where its critic rates them higher (not the paper's)",
           "sienna", make_trainer=_gt_flat_demo_bc, budget_type=SACBudget, budget_of="gt-flat",
           curve=_flat_curve("gt-flat-demo-bc")),
    Method("pixel-flat-demo-bc", "Pixel Flat + demos + BC",
           "Pixel Flat (the paper's image and instruction) whose replay starts with episodes of the scripted "
           "oracle on training layouts, its actor also cloning them where its critic rates them higher (not "
           "the paper's)", "peru", make_trainer=_pixel_flat_demo_bc, budget_type=SACBudget,
           budget_of="pixel-flat", curve=_flat_curve("pixel-flat-demo-bc")),
    Method("pixel-flat-bc", "Pixel BC",
           "Pixel Flat's actor (the paper's image and instruction) trained by behaviour cloning alone on "
           "episodes of the scripted oracle on training layouts, every image randomly shifted; no RL (not "
           "the paper's)", "goldenrod", make_trainer=_pixel_flat_bc, budget_type=CloningBudget),
    Method("gt-hier-goal", "GT Hier + goal",
           "GT Hier whose high level also sees GT Flat + goal's goal offsets and picks one object's "
           "next target (not the paper's; the hierarchical twin of GT Flat + goal)", "tab:pink",
           make_trainer=_gt_hier_goal,
           budget_type=GTHierBudget, budget_of="gt-hier", curve=CurveSource("high_level", "decision")),
    Method("gt-hier-relabel", "GT Hier + relabel",
           "GT Hier (the paper's observation) whose high level's replay gives sampled decisions other "
           "instructions feasible for their layout (hindsight instruction relabelling; not the paper's)",
           "goldenrod", make_trainer=_gt_hier_relabel,
           budget_type=GTHierBudget, budget_of="gt-hier", curve=CurveSource("high_level", "decision")),
    Method("gt-hier-relabel-demo", "GT Hier + relabel + demos",
           "GT Hier + relabel whose high level's replay starts with episodes of an oracle high level "
           "(the instructed object's true goal as its target) on training layouts, kept under their own "
           "instruction (not the paper's)",
           "darkslateblue", make_trainer=_gt_hier_relabel_demo,
           budget_type=GTHierBudget, budget_of="gt-hier", curve=CurveSource("high_level", "decision")),
    Method("oracle", "Oracle", "scripted pusher on ground truth (upper bound)", "tab:gray",
           make_policy=lambda task, seed: OraclePolicy(task), seed_free=True, eval_step_fraction=0.5),
    Method("still", "Still", "zero action (the error of doing nothing)", "tab:brown",
           make_policy=lambda task, seed: StillPolicy(), seed_free=True),
    Method("random", "Random", "uniform random actions, seeded (the level of acting blindly)", "tab:olive",
           make_policy=lambda task, seed: RandomPolicy(seed)),
)}


def available_methods() -> list[str]:
    return list(METHODS)


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; allowed: {', '.join(METHODS)}") from None


def order_methods(names) -> list[str]:
    """``names`` in the registry's order (the paper's Table 1), then any unknown ones by name."""
    present = set(names)
    return [m for m in METHODS if m in present] + sorted(present - set(METHODS))


def label(name: str) -> str:
    """A method's figure label (its name when it is not registered)."""
    return METHODS[name].label if name in METHODS else name
