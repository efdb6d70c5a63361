"""IFIG's goal-reaching controller past `quick`'s 20k Skew-Fit steps: what budget does it need to
reach hand and puck goals? (issue 13: "measure what budget it would need")

Runs IFIG's first three phases (explore, VAE, Skew-Fit) through the runner with the `quick`
budget except the controller's steps, which are ``STEPS``, in rounds of `quick`'s size (6,650
steps: so the first 20k steps are the `quick` run's, bit for bit). The meta-controller and the
evaluation on the fixed set are not run: the figure read is the controller alone on the fixed
goal pictures (``controller_evaluation.json``: hand and puck goals, true final distance in cm),
which does not touch the evaluation set. The runs directory is a scratch one, never exported.

    python docs/results/tuning/ifig_controller_budget.py RUNS_DIR STEPS SEED [TASK] [JSON_EXTRA]

JSON_EXTRA (optional): IFIGConfig fields to change, e.g. {"relabel_prior_fraction": 0.0}, and
``"vae": {...}``, VAEConfig fields changed from IFIG's VAE (e.g. {"vae": {"latent_dim": 32}}); a
changed configuration needs its own RUNS_DIR. Writes
docs/results/tuning/ifig_controller_<task>_<steps>_s<seed>[_extra].json (the controller evaluation,
the probe curve, the VAE report and the phase timings) when the Skew-Fit phase ends; a killed run
resumes from its last round when started again.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import torch

import ifig_bench.methods.ifig as ifig_module
from ifig_bench.experiment import runner
from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.runner import RunConfig, run_one
from ifig_bench.methods.ifig import IFIGTrainer


class _StopBeforeMeta(Exception):
    pass


def main() -> None:
    runs_dir, steps, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    task = sys.argv[4] if len(sys.argv) > 4 else "single"
    extra = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    torch.set_num_threads(1)
    # the registry builds IFIG's trainer with ifig.IFIGConfig(): make that one the changed configuration
    frozen = ifig_module.IFIGConfig
    fields_changed = dict(extra)
    if "vae" in fields_changed:
        fields_changed["vae"] = replace(frozen().vae, **fields_changed["vae"])
    ifig_module.IFIGConfig = lambda **fields: frozen(**{**fields_changed, **fields})
    quick = get_preset("quick")
    budget = quick.budgets["ifig"]
    round_steps = budget.controller.steps // budget.skewfit_rounds
    rounds = max(1, steps // round_steps)
    preset = replace(quick, name="quick", budgets={**quick.budgets, "ifig": replace(
        budget, controller=replace(budget.controller, steps=rounds * round_steps), skewfit_rounds=rounds)})
    # the first three phases only: stop where the meta-controller would start
    IFIGTrainer.phases = ("explore", "vae", "skewfit")

    def stop(*args, **kwargs):
        raise _StopBeforeMeta

    runner.evaluate_run_policy = stop
    config = RunConfig(task, "mujoco", "ifig", seed, preset, runs_dir)
    try:
        run_one(config, resume=True, progress=False)
    except _StopBeforeMeta:
        pass
    root = config.run_dir.root
    read = lambda name: json.loads((root / name).read_text())  # noqa: E731
    probe = (root / "curves" / "controller_probe.csv").read_text().splitlines()
    out = {"task": task, "seed": seed, "controller_steps": rounds * round_steps, "rounds": rounds,
           "controller_evaluation": read("controller_evaluation.json"), "vae_report": read("vae_report.json"),
           "controller_probe_csv": probe, "timings": read("timings.json")}
    flat = {**{k: v for k, v in extra.items() if k != "vae"},
            **{f"vae_{k}": v for k, v in extra.get("vae", {}).items()}}
    suffix = "".join(f"_{k}{v}" for k, v in flat.items())
    out["extra"] = extra
    path = Path(__file__).parent / f"ifig_controller_{task}_{rounds * round_steps}_s{seed}{suffix}.json"
    path.write_text(json.dumps(out, indent=1))
    print(json.dumps(out["controller_evaluation"]), flush=True)


if __name__ == "__main__":
    main()
