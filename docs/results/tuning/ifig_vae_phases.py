"""IFIG's first two phases only (explore, VAE) at `quick`, for the scripts that need a VAE and no
controller (ifig_split_controller.py, ifig_reward_profile.py, ifig_picture_repeatability.py).

Runs them through the runner into a scratch runs directory (never exported); the VAE is then at
RUNS_DIR/single/<backend>/ifig/seed<k>/checkpoints/<vae.json's folder>/vae.pt and its report
(reconstruction per object, the latent probe) at .../vae_report.json. A killed run resumes.

    python docs/results/tuning/ifig_vae_phases.py RUNS_DIR SEED [JSON_EXTRA] [BACKEND]

JSON_EXTRA: IFIGConfig fields to change, ``"vae": {...}`` for VAEConfig fields (e.g.
'{"vae": {"object_weight": 30.0}}'); a changed configuration needs its own RUNS_DIR.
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


class _StopAfterVAE(Exception):
    pass


def main() -> None:
    runs_dir, seed = Path(sys.argv[1]), int(sys.argv[2])
    extra = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
    backend = sys.argv[4] if len(sys.argv) > 4 else "mujoco"
    torch.set_num_threads(1)
    frozen = ifig_module.IFIGConfig
    changed = dict(extra)
    if "vae" in changed:
        changed["vae"] = replace(frozen().vae, **changed["vae"])
    # the registry builds IFIG's trainer with ifig.IFIGConfig(): make that one the changed configuration
    ifig_module.IFIGConfig = lambda **fields: frozen(**{**changed, **fields})
    IFIGTrainer.phases = ("explore", "vae")

    def stop(*args, **kwargs):
        raise _StopAfterVAE

    runner.evaluate_run_policy = stop
    config = RunConfig("single", backend, "ifig", seed, get_preset("quick"), runs_dir)
    try:
        run_one(config, resume=True, progress=False)
    except _StopAfterVAE:
        pass
    print(config.run_dir.root, flush=True)


if __name__ == "__main__":
    main()
