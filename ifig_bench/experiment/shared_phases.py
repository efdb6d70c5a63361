"""Training phases that two methods compute identically, done once and reused.

GT Hier and GT Hier + goal train the same goal-reaching controller: the same configuration of its
phase, seed, task, engine and budget give a byte-identical ``controller.zip`` (measured in session
9: identical ``curves/controller.csv`` for the two methods at one seed). Their high levels differ.
Training the controller twice costs about 25 minutes per run at ``quick`` on MuJoCo, more on the
slower engines, so a run whose phase was already computed by a finished phase of a sibling run
(same runs directory, task, engine and seed) copies it instead of training it again.

What a phase depends on is the trainer's to say: ``trainer.shared_phase_key(phase, budget)``
returns a JSON-able dict of everything the phase reads besides the task, engine and seed (its
settings and budget), or None for a phase that is not shared; ``trainer.shared_phase_files(phase)``
lists the files (relative to the run directory) the phase writes besides its checkpoint. This
module adds the task, engine, seed, ifig_bench's version and the task spec's version, and records
the key of every finished phase in the run's ``phase_keys.json``; a run made before this file
existed is never a source (nothing says what its phase was computed from).

A reused phase keeps the source's timing, marked ``reused_from`` in ``timings.json`` (the source's
``<task>/<backend>/<method>/seed<k>`` in the same runs directory): the run's
training time stays the method's whole cost (the tables compare methods as if each ran alone),
and the rate estimates (estimates.py) count it for the copying method too (the same computation;
within one method no measurement is counted twice).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import ifig_bench
from backends.registry import realisation
from ifig_bench.experiment.run_dir import CHECKPOINTS_DIR, RunDir, iter_run_dirs
from ifig_bench.files import UnreadableFile, atomic_write_json, read_json
from tasks import spec

#: Each run's keys of its finished shareable phases: {phase: key}.
PHASE_KEYS_FILE = "phase_keys.json"
#: The timings.json field that names the run a reused phase was copied from.
REUSED_FROM = "reused_from"


def phase_key(trainer, config, phase: str) -> dict | None:
    """What phase ``phase`` of run ``config`` computes from, or None when it is not shared."""
    own = getattr(trainer, "shared_phase_key", None)
    part = own(phase, config.preset.budget(config.method, config.task)) if own is not None else None
    if part is None:
        return None
    key = {"phase_key": part, "task": config.task, "backend": config.backend, "seed": int(config.seed),
           "backend_realisation": realisation(config.backend),
           "ifig_bench": ifig_bench.__version__, "task_spec": spec.SPEC_VERSION}
    return json.loads(json.dumps(key))  # as stored: tuples become lists


def record_phase_key(run_dir: RunDir, phase: str, key: dict | None) -> None:
    """Note in the run's phase_keys.json what its finished phase ``phase`` was computed from."""
    if key is None:
        return
    path = run_dir.path(PHASE_KEYS_FILE)
    keys = read_json(path, default={})
    keys[phase] = key
    atomic_write_json(path, keys)


def find_source(config, phase: str, key: dict | None) -> Path | None:
    """A sibling run (same runs directory, task, engine, seed; another method) whose finished phase
    was computed from ``key``, or None."""
    if key is None:
        return None
    own = config.run_dir.root.resolve()
    for folder in iter_run_dirs(config.runs_dir, config.task, config.backend):
        if folder.name != f"seed{config.seed}" or folder.resolve() == own:
            continue
        try:
            keys = read_json(folder / PHASE_KEYS_FILE, default={})
            status = read_json(folder / "status.json", default={})
            timings = read_json(folder / "timings.json", default={})
        except UnreadableFile:  # a half-written sibling is no source; it is not ours to repair
            continue
        if keys.get(phase) == key and phase in status.get("completed_phases", []) and phase in timings \
                and (folder / CHECKPOINTS_DIR / f"{phase}.json").exists():
            return folder
    return None


def adopt_phase(source: Path, run_dir: RunDir, phase: str, files) -> dict:
    """Copy ``source``'s finished phase into ``run_dir``: its other files first, then its last
    checkpoint folder and, last, the pointer (the commit point, as RunDir.save_checkpoint), so a
    kill midway leaves the phase not done and a resume trains or copies it again. Returns the
    source's timing of the phase, marked with where it came from."""
    step, folder, extra = RunDir.at(source).load_checkpoint(phase)
    for name in files:
        origin = Path(source) / name
        if origin.exists():
            target = run_dir.path(name)
            target.parent.mkdir(parents=True, exist_ok=True)
            handle, staging = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
            os.close(handle)
            shutil.copyfile(origin, staging)
            os.replace(staging, target)
    run_dir.checkpoints.mkdir(parents=True, exist_ok=True)
    staging_folder = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=run_dir.checkpoints))
    shutil.copytree(folder, staging_folder, dirs_exist_ok=True)
    final = run_dir.checkpoints / folder.name
    if final.exists():
        shutil.rmtree(final)
    os.replace(staging_folder, final)
    atomic_write_json(run_dir.checkpoints / f"{phase}.json",
                      {"phase": phase, "step": int(step), "folder": folder.name, "extra": extra})
    timing = read_json(Path(source) / "timings.json")[phase]
    # the source as <task>/<backend>/<method>/seed<k> of the same runs directory: it stays true
    # when the runs directory is moved, exported or read on another machine
    label = Path(source).resolve().relative_to(run_dir.root.resolve().parents[3]).as_posix()
    return {**timing, REUSED_FROM: label}
