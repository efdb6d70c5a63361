"""Method registry: a name -> how to train it and the policy it yields.

``run`` trains and evaluates every method listed here unless ``--method`` picks some. A
method is a trainer object with ``phases`` (names, run in order, each resumable),
``run_phase(name, ctx)``, ``make_policy(ctx)`` (the evaluation policy, ``reset``/``act``),
``needs_images`` (whether the evaluation env renders), ``plan(preset)`` (env steps and updates
per phase, for the time estimate), ``hyperparameters()`` (for config.json) and optionally
``figures(ctx, env, policy, episodes)``.

The reference rows need no training: ``oracle`` (scripted pusher on ground truth, the task's
upper bound on that backend) and ``still`` (zero action, the error of doing nothing). The
baselines of the paper will register as "pixel-flat", "gt-flat", "gt-hier".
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


@dataclass(frozen=True)
class Method:
    name: str
    description: str
    make_trainer: Callable[[], object]
    #: Listed in tables as a reference row (no training) rather than a learnt method.
    reference: bool = False


METHODS: dict[str, Method] = {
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
