"""Method registry: a name -> how to train it and the policy it yields.

``run`` trains and evaluates every method listed here unless ``--method`` picks some. A
method is a trainer object with ``phases`` (names, run in order, each resumable),
``run_phase(name, ctx)``, ``make_policy(ctx)`` (the evaluation policy, ``reset``/``act``),
``needs_images`` (whether the evaluation env renders), ``plan(preset)`` (env steps and updates
per phase, for the time estimate), ``hyperparameters()`` (for config.json) and optionally
``figures(ctx, env, policy, episodes)``.

The reference rows need no training: ``oracle`` (scripted pusher on ground truth, the task's
upper bound on that backend) and ``still`` (zero action, the error of doing nothing). The
paper's baselines are "pixel-flat", "gt-flat" and "gt-hier" (ifig_bench/agents/).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ifig_bench.reference_policies import make_reference_policy


class ReferenceTrainer:
    """A policy that needs no training (oracle, still)."""

    phases: tuple[str, ...] = ()
    needs_images = False

    def __init__(self, name: str):
        self.name = name

    def hyperparameters(self) -> dict:
        return {}

    def plan(self, preset) -> list[dict]:
        return []

    def make_policy(self, ctx):
        return make_reference_policy(self.name, ctx.task)


def _ifig():
    from ifig_bench.agents.ifig import IFIGTrainer  # torch and SB3 only when IFIG runs

    return IFIGTrainer()


def _pixel_flat():
    from ifig_bench.agents.pixel_flat import PixelFlatTrainer

    return PixelFlatTrainer()


def _gt_flat():
    from ifig_bench.agents.gt_flat import GTFlatTrainer

    return GTFlatTrainer()


def _gt_hier():
    from ifig_bench.agents.gt_hier import GTHierTrainer

    return GTHierTrainer()


@dataclass(frozen=True)
class Method:
    name: str
    description: str
    make_trainer: Callable[[], object]
    #: Listed in tables as a reference row (no training) rather than a learnt method.
    reference: bool = False


#: In the paper's Table 1 order (tables.ROW_ORDER): the baselines, IFIG, then the reference rows.
METHODS: dict[str, Method] = {
    "pixel-flat": Method("pixel-flat", "Pixel Flat: SAC from [image; instruction] (CNN 32/64/64 + FC 64-64)", _pixel_flat),
    "gt-flat": Method("gt-flat", "GT Flat: SAC from ground-truth [state; instruction] (MLP 256)", _gt_flat),
    "gt-hier": Method("gt-hier", "GT Hierarchical: state-goal controller (HER) + high level choosing 6-d goal states", _gt_hier),
    "ifig": Method("ifig", "IFIG: beta-VAE + Skew-Fit goal-reaching controller + meta-controller imagining latent goals", _ifig),
    "oracle": Method("oracle", "scripted pusher on ground truth (upper bound)", lambda: ReferenceTrainer("oracle"), reference=True),
    "still": Method("still", "zero action (the error of doing nothing)", lambda: ReferenceTrainer("still"), reference=True),
}


def available_methods() -> list[str]:
    return list(METHODS)


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; allowed: {', '.join(METHODS)}") from None
