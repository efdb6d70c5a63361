"""Compact copies of finished runs: what a reader of the results needs (config, status, metrics,
timings, every evaluation episode, learning curves, pictures, transfer evaluations, sweep
records), without checkpoints, replay buffers or model files.

A compact runs directory has the layout of a full one, so ``table`` and ``plot`` read it as
they read ``runs/``. It is what ``docs/results/`` holds: a few hundred kB per run.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from ifig_bench.analysis.results import collect_existing_runs
from ifig_bench.experiment import run_dir as rd
from ifig_bench.experiment.transfer import TIMING_FILE as TRANSFER_TIMING_FILE
from ifig_bench.experiment.transfer import TRANSFER_DIR
from ifig_bench.files import check_writable_folder
from ifig_bench.methods.demonstrations import DEMONSTRATIONS_FILE

#: Files of a run directory that are copied (relative paths or glob patterns).
RUN_FILES = (rd.CONFIG_FILE, rd.STATUS_FILE, rd.METRICS_FILE, rd.TIMINGS_FILE, rd.EVALUATION_FILE,
             rd.EVALUATION_TIMING_FILE, DEMONSTRATIONS_FILE, f"{rd.CURVES_DIR}/*.csv", f"{rd.FIGURES_DIR}/*.png",
             f"{TRANSFER_DIR}/*/{rd.METRICS_FILE}", f"{TRANSFER_DIR}/*/{rd.EVALUATION_FILE}",
             f"{TRANSFER_DIR}/*/{TRANSFER_TIMING_FILE}")
#: Files at the top of a runs directory: image agreement between engines, sweep records.
TOP_FILES = ("transfer_images/*.json", "sweeps/*.json")


def _copy_matching(source_root: Path, dest_root: Path, patterns) -> int:
    copied = 0
    for pattern in patterns:
        for source in sorted(source_root.glob(pattern)):
            if not source.is_file():
                continue
            target = dest_root / source.relative_to(source_root)
            if target.exists() and target.stat().st_size == source.stat().st_size \
                    and target.stat().st_mtime_ns >= source.stat().st_mtime_ns:
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
            copied += 1
    return copied


def export_compact(runs_dir, dest, preset: str | None = None) -> dict:
    """Copy the finished runs of ``runs_dir`` (of ``preset``, if given) into ``dest``.

    Idempotent: files already there and up to date are not copied again. Returns counts of runs
    exported and files copied.
    """
    runs_dir, dest = Path(runs_dir), Path(dest)
    if runs_dir.resolve() == dest.resolve():
        raise ValueError(f"export destination {str(dest)!r} is the runs directory itself; choose another folder")
    runs = collect_existing_runs(runs_dir, preset)
    check_writable_folder(dest, "export destination (--to)")  # before the first copy, not inside it
    done = runs[runs["state"] == "done"]
    files = 0
    for path in done["path"]:
        source = Path(path)
        files += _copy_matching(source, dest / source.relative_to(runs_dir), RUN_FILES)
    files += _copy_matching(runs_dir, dest, TOP_FILES)
    return {"runs": len(done), "not_finished": len(runs) - len(done), "files_copied": files}
