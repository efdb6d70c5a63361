"""One run's directory ``runs/<task>/<backend>/<method>/seed<k>/``: its file names (typed here
only), its status protocol, and checkpoints and learning curves that survive a kill -9 at any
moment.

Every file is written atomically (ifig_bench/files.py), so a reader (or a resumed run) sees the
old file or the new one, never half of one. A checkpoint is a folder of files plus a pointer
file written last: the pointer is the commit point, so a kill between the two leaves the
previous checkpoint in force.

Status (``status.json``): :meth:`RunDir.start` (state ``running``), :meth:`RunDir.begin_phase`
and :meth:`RunDir.phase_done` for each training phase and for ``evaluate``,
:meth:`RunDir.finish` (state ``done``), :meth:`RunDir.fail` (state ``failed``: the run stopped
itself, e.g. a non-finite loss), :meth:`RunDir.stopped` (state ``stopped``: SIGTERM or Ctrl-C;
``--resume`` continues) or :meth:`RunDir.interrupted` (an error it did not expect; the state
stays ``running`` and ``--resume`` continues).

Layout::

    config.json            resolved config: task, backend, method, seed, preset, hyperparameters,
                           library and engine versions
    status.json            state (running / done / failed), current phase, completed phases, error
    timings.json           per phase: wall-clock, env steps, simulation / rendering / learning seconds
    curves/<phase>.csv     learning curves, one row per update or episode (step column first)
    checkpoints/<phase>.json + checkpoints/<phase>-<step>/   last checkpoint of each phase
    vae.pt, controller.zip, meta_controller.zip            trained models (IFIG)
    evaluation.csv         one row per evaluation episode (index, instruction, error, success, ...)
    metrics.json           final metrics on the fixed evaluation set
    figures/*.png          VAE reconstructions, imagined goals (paper Figures 4 and 6)
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterable

from ifig_bench.files import atomic_write_csv, atomic_write_json, read_csv, read_json

#: The files and folders of a run directory.
CONFIG_FILE = "config.json"
STATUS_FILE = "status.json"
TIMINGS_FILE = "timings.json"
METRICS_FILE = "metrics.json"
EVALUATION_FILE = "evaluation.csv"
EVALUATION_TIMING_FILE = "evaluation_timing.json"
CURVES_DIR = "curves"
FIGURES_DIR = "figures"
CHECKPOINTS_DIR = "checkpoints"
PROBES_DIR = "probes"
#: The lock file of a run (no leading dot: clean_staging removes dot files on resume).
LOCK_NAME = "run.lock"
#: The phase name of the evaluation in status.json and timings.json.
EVALUATE = "evaluate"
#: The state of a run stopped from outside (SIGTERM, Ctrl-C); it resumes like a killed one.
STOPPED = "stopped"


def run_file_fix(root) -> str:
    """What to do about an unreadable file of the run directory ``root`` (files.UnreadableFile)."""
    return f"remove the run folder {str(root)!r} and run it again, or restore the file from a copy"


class RunBusy(ValueError):
    """The run directory is in use by another process."""


class CurveLog:
    """A learning curve kept in memory and rewritten atomically on :meth:`flush`.

    Rows carry a step column (``step_key``); on resume :meth:`truncate` drops every row past the
    checkpoint's step, so work redone after a kill is logged once, and nothing before it is lost.
    """

    def __init__(self, path, step_key: str):
        self.path = Path(path)
        self.step_key = step_key
        self.rows: list[dict] = read_csv(self.path)
        self._dirty = False

    def truncate(self, max_step: int | None) -> None:
        """Keep rows with step <= max_step (None: drop all)."""
        kept = [] if max_step is None else [r for r in self.rows if float(r[self.step_key]) <= max_step]
        if len(kept) != len(self.rows) or not self.path.exists():
            self.rows = kept
            self._dirty = True
            self.flush()

    def append(self, row: dict) -> None:
        if self.step_key not in row:
            raise KeyError(f"curve row needs a {self.step_key!r} column: {row}")
        self.rows.append(row)
        self._dirty = True

    def flush(self) -> None:
        if self._dirty or not self.path.exists():
            fields = [self.step_key] + [k for r in self.rows for k in r if k != self.step_key]
            atomic_write_csv(self.path, self.rows, list(dict.fromkeys(fields)))
            self._dirty = False

    def column(self, key: str) -> list[float]:
        return [float(r[key]) for r in self.rows if r.get(key) not in (None, "")]


class RunDir:
    """Paths and bookkeeping of one run."""

    def __init__(self, runs_dir, task: str, backend: str, method: str, seed: int):
        self.root = Path(runs_dir) / task / backend / method / f"seed{seed}"

    @classmethod
    def at(cls, root) -> RunDir:
        """The run whose directory is ``root`` (``<runs_dir>/<task>/<backend>/<method>/seed<k>``)."""
        root = Path(root)
        return cls(root.parents[3], root.parents[2].name, root.parents[1].name, root.parent.name,
                   int(root.name.removeprefix("seed")))

    # -- paths ---------------------------------------------------------------------------------
    @property
    def config_path(self) -> Path:
        return self.root / CONFIG_FILE

    @property
    def status_path(self) -> Path:
        return self.root / STATUS_FILE

    @property
    def timings_path(self) -> Path:
        return self.root / TIMINGS_FILE

    @property
    def metrics_path(self) -> Path:
        return self.root / METRICS_FILE

    @property
    def evaluation_path(self) -> Path:
        return self.root / EVALUATION_FILE

    @property
    def checkpoints(self) -> Path:
        return self.root / CHECKPOINTS_DIR

    @property
    def figures(self) -> Path:
        return self.root / FIGURES_DIR

    @property
    def probes(self) -> Path:
        return self.root / PROBES_DIR

    def curve(self, name: str, step_key: str) -> CurveLog:
        return CurveLog(curve_path(self.root, name), step_key)

    def path(self, name: str) -> Path:
        return self.root / name

    def read_json(self, path, default=None):
        """A JSON file of this run; an unreadable one raises files.UnreadableFile naming it."""
        return read_json(path, default, fix=run_file_fix(self.root))

    # -- status ----------------------------------------------------------------------------------
    def status(self) -> dict:
        return self.read_json(self.status_path, default={"state": "new", "phase": None, "completed_phases": []})

    def write_status(self, **changes) -> dict:
        status = {**self.status(), **changes, "updated": time.strftime("%Y-%m-%dT%H:%M:%S")}
        atomic_write_json(self.status_path, status)
        return status

    def is_done(self) -> bool:
        return self.status().get("state") == "done" and self.metrics_path.exists()

    def completed_phases(self) -> list[str]:
        return list(self.status().get("completed_phases", []))

    def start(self) -> None:
        """A new run: running, nothing completed."""
        self.write_status(state="running", phase=None, completed_phases=[], error=None)

    def begin_phase(self, phase: str) -> None:
        self.write_status(state="running", phase=phase, error=None)

    def phase_done(self, phase: str) -> None:
        self.write_status(completed_phases=self.completed_phases() + [phase])

    def finish(self) -> None:
        """Evaluated, metrics written: done."""
        self.write_status(state="done", phase=None, completed_phases=self.completed_phases() + [EVALUATE], error=None)

    def fail(self, error: str) -> None:
        """The run stopped itself (a non-finite loss): failed, with why."""
        self.write_status(state="failed", error=error)

    def stopped(self, reason: str) -> None:
        """Stopped from outside (SIGTERM, Ctrl-C) before finishing: ``--resume`` continues it."""
        self.write_status(state=STOPPED, error=reason)

    def interrupted(self, error: str) -> None:
        """An unexpected error: noted; the state stays running, so ``--resume`` continues."""
        self.write_status(error=error)

    # -- exclusive use -----------------------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self):
        """Hold an exclusive lock on this run for the block; :class:`RunBusy` if another process
        holds it. ``flock`` is released by the kernel when its holder dies, even by kill -9,
        so a killed run never leaves a stale lock behind."""
        import fcntl

        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / LOCK_NAME, "a+") as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.seek(0)
                holder = handle.read().strip() or "another process"
                raise RunBusy(f"{self.root} is in use by {holder}; wait for it to finish or stop it, "
                              f"then run again (finished runs are skipped, unfinished ones resume)") from None
            handle.seek(0)
            handle.truncate()
            handle.write(f"pid {os.getpid()} on {platform.node()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
            handle.flush()
            try:
                yield
            finally:
                handle.seek(0)
                handle.truncate()  # no holder named any more
                handle.flush()
                fcntl.flock(handle, fcntl.LOCK_UN)

    # -- checkpoints -----------------------------------------------------------------------------
    def save_checkpoint(self, phase: str, step: int, write: Callable[[Path], None], extra: dict | None = None) -> Path:
        """Write a checkpoint of ``phase`` at ``step``: ``write(folder)`` fills a fresh folder,
        then the pointer ``checkpoints/<phase>.json`` is replaced (the commit), then older
        folders of the phase are removed."""
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        name = f"{phase}-{int(step):09d}"
        staging = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=self.checkpoints))
        write(staging)
        final = self.checkpoints / name
        if final.exists():
            shutil.rmtree(final)
        os.replace(staging, final)
        atomic_write_json(self.checkpoints / f"{phase}.json",
                          {"phase": phase, "step": int(step), "folder": name, "extra": extra or {}})
        for old in self.checkpoints.glob(f"{phase}-*"):
            if old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        return final

    def load_checkpoint(self, phase: str) -> tuple[int, Path, dict] | None:
        pointer = self.read_json(self.checkpoints / f"{phase}.json")
        if pointer is None:
            return None
        folder = self.checkpoints / pointer["folder"]
        if not folder.is_dir():
            raise RuntimeError(f"checkpoint pointer {self.checkpoints / (phase + '.json')} "
                               f"names a missing folder {folder}")
        return int(pointer["step"]), folder, pointer.get("extra", {})

    def clean_staging(self) -> None:
        """Remove half-written temp files and checkpoint folders a kill left behind."""
        if not self.root.exists():
            return
        for stale in list(self.root.rglob(".*")):
            if stale.is_dir():
                shutil.rmtree(stale, ignore_errors=True)
            elif stale.is_file():
                stale.unlink(missing_ok=True)


def check_writable(directory) -> Path:
    """Create ``directory`` if needed and prove we can write there; a clear error otherwise."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=directory, prefix=".write-probe.", delete=True)
        probe.close()
    except OSError as exc:
        raise ValueError(f"runs directory {str(directory)!r} is not writable ({exc.strerror or exc}); "
                         f"pass --runs-dir with a folder you can write to") from None
    return directory


def iter_run_dirs(runs_dir, task: str | None = None, backend: str | None = None) -> Iterable[Path]:
    base = Path(runs_dir)
    pattern = f"{task or '*'}/{backend or '*'}/*/seed*"
    yield from sorted(p for p in base.glob(pattern) if (p / CONFIG_FILE).exists())


def curve_path(run_root, name: str) -> Path:
    """``curves/<name>.csv`` of the run directory ``run_root``."""
    return Path(run_root) / CURVES_DIR / f"{name}.csv"
