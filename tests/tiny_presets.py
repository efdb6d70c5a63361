"""Presets smaller than ``smoke`` for the tests that start the real command line in a process of
its own, to kill it (kill -9, SIGTERM) at a checkpoint and resume it: tests/test_resume_identity.py
and tests/test_run_stop.py.

They keep what those tests need: every phase that checkpoints more than once in ``smoke`` still
does (each SAC phase twice, IFIG's Skew-Fit in two rounds, the goal-choosing levels every 10
decisions), the first checkpoint of each flat policy and goal-reaching controller falls after its
first gradient updates, and Pixel Flat's first falls mid-episode (SB3 collects 4 steps per update
there: 125 steps become 128). They are no experiment: nothing here has to learn.

``python tests/tiny_presets.py ARGS`` is ``python -m ifig_bench ARGS`` with these presets
registered (only in that process: the test process's ``PRESETS`` stays the library's).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from ifig_bench.experiment.presets import get_preset
from ifig_bench.methods.budgets import CloningBudget, GTHierBudget, IFIGBudget, SACBudget

#: Kill-and-resume tests: every trained method, the fewest steps that keep the checkpoints above; no
#: evaluation pictures (IFIG's rerun two episodes, and the tests compare no picture).
RESUME_PRESET = replace(get_preset("smoke"), name="resume-test", figure_episodes=0, budgets={
    "pixel-flat": SACBudget(steps=200, learning_starts=100, utd=0.25, buffer_size=200, checkpoint_every=125),
    "gt-flat": SACBudget(steps=400, learning_starts=100, utd=1, buffer_size=400, checkpoint_every=200),
    "gt-hier": GTHierBudget(
        controller=SACBudget(steps=400, learning_starts=100, utd=1, buffer_size=400, checkpoint_every=200),
        high=SACBudget(steps=20, learning_starts=10, utd=2, checkpoint_every=10)),
    "ifig": IFIGBudget(
        explore_steps=200, vae_updates=50,
        controller=SACBudget(steps=400, learning_starts=100, utd=1),
        skewfit_rounds=2, vae_finetune_updates=10,
        meta=SACBudget(steps=20, learning_starts=10, utd=2, checkpoint_every=10)),
    "pixel-flat-bc": CloningBudget(demonstrations=2, updates=60, checkpoint_every=20),
})

PRESETS = {p.name: p for p in (RESUME_PRESET,)}


def cli_command() -> list[str]:
    """The command line (before its arguments) of the CLI with these presets registered."""
    return [sys.executable, str(Path(__file__).resolve())]


if __name__ == "__main__":
    from ifig_bench.cli import main
    from ifig_bench.experiment import presets

    presets.PRESETS.update(PRESETS)
    sys.exit(main())
