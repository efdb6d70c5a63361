"""A grid of runs (backends x tasks x methods x seeds) on a local process pool or a Ray cluster.

Every run of the grid is one :func:`ifig_bench.experiment.runner.run_one` call with ``resume=True``, so a
sweep is idempotent: finished runs are skipped, unfinished ones (killed sweeps) resume from
their last checkpoint, and nothing a run finished is lost. A failing run does not stop the
others: its error is collected and reported at the end, and its log is in ``<run>/sweep.log``.

Executors:

* ``local`` (default): at most ``workers`` runs at a time, each in a fresh Python process
  (``python -m ifig_bench.experiment.sweep CELL``). Why not ``concurrent.futures.ProcessPoolExecutor``:
  a worker that dies abruptly (a segfault in an engine, the OOM killer) breaks the whole pool
  (``BrokenProcessPool``) and with it every other run in flight; a process per run isolates
  them, and is the "spawn" start method by construction, so no GL context crosses a fork. The
  threads of a ``ThreadPoolExecutor`` only wait on those processes.
* ``ray``: one Ray task per run with its CPU/GPU request (``max_calls=1``: a fresh worker
  process per run, for the same reasons), on an existing cluster (``address``) or a local one.
  The runs directory must be a path every node sees (a shared filesystem).

Both executors start a run that can copy a phase from an earlier run of the grid (GT Hier and
GT Hier + goal of one seed share their controller: shared_phases.py) only once that run has
finished the phase, so the grid trains it once; :func:`shared_phase_waits` says which.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import traceback
import uuid
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from tqdm.auto import tqdm

from ifig_bench.experiment.machine_speed import cpu_model
from ifig_bench.experiment.presets import get_preset
from ifig_bench.experiment.run_dir import RunDir
from ifig_bench.files import UnreadableFile, atomic_write_json

EXECUTORS = ("local", "ray")
#: Name of each run's log inside its run directory.
LOG_NAME = "sweep.log"


@dataclass(frozen=True)
class Cell:
    """One run of the grid, as plain data (it crosses process and machine boundaries)."""

    task: str
    backend: str
    method: str
    seed: int
    preset: str
    runs_dir: str
    eval_episodes: int | None = None
    #: RunConfig.share_phases: copy a phase a sibling run already computed identically.
    share_phases: bool = True

    def label(self) -> str:
        return f"{self.task}/{self.backend}/{self.method}/seed{self.seed}"

    def run_config(self):
        from ifig_bench.experiment.runner import RunConfig

        preset = get_preset(self.preset)
        if self.eval_episodes is not None:
            preset = replace(preset, eval_episodes=self.eval_episodes)
        return RunConfig(self.task, self.backend, self.method, self.seed, preset, Path(self.runs_dir),
                         share_phases=self.share_phases)

    @property
    def run_dir(self) -> RunDir:
        return RunDir(self.runs_dir, self.task, self.backend, self.method, self.seed)


@dataclass
class Outcome:
    """What became of one cell: ``done`` (ran now), ``skipped`` (finished earlier) or ``failed``."""

    cell: Cell
    state: str
    wall_s: float = 0.0
    error: str | None = None
    metrics: dict | None = None

    def to_dict(self) -> dict:
        return {**asdict(self), "label": self.cell.label()}


@dataclass(frozen=True)
class Grid:
    backends: list[str]
    tasks: list[str]
    methods: list[str]
    seeds: list[int]
    preset: str
    runs_dir: Path
    eval_episodes: int | None = None
    share_phases: bool = True

    def cells(self) -> list[Cell]:
        """Seed-major, then method-major in the order given: every seed-0 run starts before any
        seed-1 run, and each method's runs on every task and engine are next to each other, so
        a sweep stopped midway leaves whole cross-engine comparisons (list the cheap methods
        first to have the most of them soonest)."""
        runs_dir = str(Path(self.runs_dir).resolve())
        return [Cell(task, backend, method, seed, self.preset, runs_dir, self.eval_episodes, self.share_phases)
                for seed in self.seeds for method in self.methods if seed in self.seeds_of(method)
                for task in self.tasks for backend in self.backends]

    def seeds_of(self, method: str) -> list[int]:
        """The seeds a method runs with: all of them, but only the first for a seed-free method
        (oracle, still: no training, no randomness), where every seed would repeat the same evaluation."""
        from ifig_bench.methods import get_method

        return self.seeds[:1] if get_method(method).seed_free else list(self.seeds)


# -- one cell, in whatever process runs it ------------------------------------------------------
def execute(cell: Cell) -> Outcome:
    """Run (or resume) one cell in this process, its output appended to ``<run>/sweep.log``."""
    from ifig_bench.experiment.runner import run_one

    started = time.perf_counter()
    cell.run_dir.root.mkdir(parents=True, exist_ok=True)
    with open(cell.run_dir.path(LOG_NAME), "a", buffering=1) as log, \
            contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        print(f"== {time.strftime('%Y-%m-%d %H:%M:%S')} {cell.label()} on {platform.node()} (pid {os.getpid()})")
        try:
            metrics = run_one(cell.run_config(), resume=True, progress=False, echo=print)
        except Exception as exc:  # reported with the grid's results; the other runs go on
            traceback.print_exc()
            return Outcome(cell, "failed", time.perf_counter() - started, f"{type(exc).__name__}: {exc}")
    return Outcome(cell, "done", time.perf_counter() - started, metrics=metrics)


def _finished_earlier(cell: Cell) -> Outcome | None:
    """A skip for a finished run; raises (as run_one would) when it was made with other settings."""
    rd = cell.run_dir
    if not rd.is_done():
        return None
    from ifig_bench.experiment.runner import check_compatible
    from ifig_bench.methods import get_method

    check_compatible(rd.read_json(rd.config_path), cell.run_config(), get_method(cell.method).trainer())
    return Outcome(cell, "skipped", metrics=rd.read_json(rd.metrics_path))


# -- runs that copy a phase from another run of the grid -----------------------------------------
#: Seconds between two looks at whether a waiting run's source phase is done.
SOURCE_POLL_S = 10.0


def shared_phase_waits(cells: list[Cell]) -> dict[Cell, list[tuple[Cell, str]]]:
    """For each cell, the earlier cells of ``cells`` that compute one of its phases identically
    (shared_phases.py: GT Hier and GT Hier + goal's controller, at one task, engine and seed),
    with the phase. Started beside its source, a run would train that phase a second time (both
    find no finished copy); started once the source has finished it, it copies it. Sources are
    always earlier in the list, so waiting never deadlocks; a phase the cell already finished (a
    resumed run) needs no wait, and a cell with ``share_phases`` off waits for nothing."""
    from ifig_bench.experiment.shared_phases import phase_key
    from ifig_bench.methods import get_method

    computed: dict[str, Cell] = {}  # the first cell of the list to compute each (phase, key)
    waits: dict[Cell, list[tuple[Cell, str]]] = {}
    for cell in cells:
        if not cell.share_phases:
            continue
        config, trainer = cell.run_config(), get_method(cell.method).trainer()
        done = _completed_phases(cell)
        for phase in trainer.phases:
            key = phase_key(trainer, config, phase)
            if key is None:
                continue
            name = json.dumps([cell.runs_dir, phase, key], sort_keys=True)
            if name not in computed:
                computed[name] = cell
            elif phase not in done:
                waits.setdefault(cell, []).append((computed[name], phase))
    return waits


def _completed_phases(cell: Cell) -> list[str]:
    try:
        return cell.run_dir.completed_phases()
    except UnreadableFile:  # run_one will say so when the cell starts
        return []


def may_start(cell: Cell, waits: dict[Cell, list[tuple[Cell, str]]], unfinished: set[Cell]) -> bool:
    """Whether ``cell`` can start: each run it waits for has finished the phase, or has ended
    (done, failed or stopped: then the cell trains the phase itself)."""
    return all(source not in unfinished or phase in _completed_phases(source)
               for source, phase in waits.get(cell, ()))


# -- executors ----------------------------------------------------------------------------------
def _worker_env(threads: int) -> dict:
    """The environment of a run's process: torch gets the cores the run asked for."""
    return {**os.environ, "IFIG_TORCH_THREADS": str(threads)}  # read by runner.TORCH_THREADS


#: The run processes of the local executor now running, so a stopped sweep can stop them too.
_ACTIVE: set[subprocess.Popen] = set()
_ACTIVE_LOCK = threading.Lock()
#: Set while a stopped sweep stops its runs: no new run process starts after that.
_STOPPING = threading.Event()


def _run_in_subprocess(cell: Cell, threads: int) -> Outcome:
    started = time.perf_counter()
    cell.run_dir.root.mkdir(parents=True, exist_ok=True)
    with _ACTIVE_LOCK:
        if _STOPPING.is_set():
            return Outcome(cell, "failed", 0.0, "the sweep was stopped before this run started")
        process = subprocess.Popen([sys.executable, "-m", "ifig_bench.experiment.sweep", json.dumps(asdict(cell))],
                                   env=_worker_env(threads), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _ACTIVE.add(process)
    try:
        stdout, stderr = process.communicate()
    finally:
        with _ACTIVE_LOCK:
            _ACTIVE.discard(process)
    wall = time.perf_counter() - started
    try:
        outcome = json.loads(stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        # The process died before it could answer (a signal, the OOM killer): say how.
        how = f"signal {-process.returncode}" if process.returncode < 0 else f"exit code {process.returncode}"
        tail = (stderr.strip().splitlines() or ["no output"])[-1]
        return Outcome(cell, "failed", wall, f"worker process died ({how}): {tail}; log: {cell.run_dir.path(LOG_NAME)}")
    return Outcome(cell, outcome["state"], wall, outcome["error"], outcome["metrics"])


def _stop_active_runs() -> None:
    """Terminate the run processes in flight (they resume from their last checkpoint next time)."""
    with _ACTIVE_LOCK:
        _STOPPING.set()
        processes = list(_ACTIVE)
    for process in processes:
        process.terminate()
    for process in processes:
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()


def _local(cells: list[Cell], workers: int, cpus_per_run: int, on_outcome: Callable[[Outcome], None],
           waits: dict[Cell, list[tuple[Cell, str]]] | None = None) -> None:
    """At most ``workers`` runs at a time, in the grid's order, each started once the phases it
    can copy (``waits``, :func:`shared_phase_waits`) are done: a waiting run takes no worker."""
    _STOPPING.clear()
    waits, pending, unfinished = waits or {}, list(cells), set(cells)
    running: dict = {}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        try:
            while pending or running:
                for cell in [c for c in pending if may_start(c, waits, unfinished)][:workers - len(running)]:
                    pending.remove(cell)
                    running[pool.submit(_run_in_subprocess, cell, cpus_per_run)] = cell
                done, _ = wait(running, timeout=SOURCE_POLL_S, return_when=FIRST_COMPLETED)
                for future in done:
                    unfinished.discard(running.pop(future))
                    on_outcome(future.result())
        except BaseException:  # Ctrl-C or SIGTERM: stop the runs in flight before the pool waits on them
            for future in running:
                future.cancel()
            _stop_active_runs()
            raise


def _ray(cells: list[Cell], address: str | None, cpus_per_run: float, gpus_per_run: float, workers: int,
         on_outcome: Callable[[Outcome], None], waits: dict[Cell, list[tuple[Cell, str]]] | None = None) -> None:
    """One Ray task per run, each submitted once the phases it can copy (``waits``) are done."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--executor ray needs Ray: pip install -e '.[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        options = {"address": address} if address else {"num_cpus": workers * cpus_per_run, "include_dashboard": False}
        ray.init(log_to_driver=False, **options)
    threads = max(1, int(cpus_per_run))
    remote = ray.remote(max_calls=1, max_retries=0)(execute).options(
        num_cpus=cpus_per_run, num_gpus=gpus_per_run,
        runtime_env={"env_vars": {k: v for k, v in _worker_env(threads).items()
                                  if k.startswith(("IFIG_", "MUJOCO_GL"))}})
    waits, waiting, unfinished, pending = waits or {}, list(cells), set(cells), {}
    try:
        while waiting or pending:
            for cell in [c for c in waiting if may_start(c, waits, unfinished)]:
                waiting.remove(cell)
                pending[remote.remote(cell)] = cell
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=SOURCE_POLL_S if waiting else None)
            for ref in ready:
                cell = pending.pop(ref)
                unfinished.discard(cell)
                try:
                    outcome = ray.get(ref)
                except Exception as exc:  # the worker died (Ray wraps it): the others go on
                    outcome = Outcome(cell, "failed", 0.0, f"{type(exc).__name__}: {str(exc).strip().splitlines()[0]}")
                on_outcome(outcome)
    finally:
        if started_here:
            ray.shutdown()


def default_workers(cpus_per_run: float = 1) -> int:
    """Runs at a time on this machine: its usable cores over the cores a run takes."""
    return max(1, int(len(os.sched_getaffinity(0)) // max(cpus_per_run, 1)))


@dataclass
class SweepReport:
    outcomes: list[Outcome] = field(default_factory=list)
    wall_s: float = 0.0

    def by_state(self, state: str) -> list[Outcome]:
        return [o for o in self.outcomes if o.state == state]

    def wall_per_backend(self) -> dict[str, float]:
        """Seconds of run time spent now per engine (skipped runs cost nothing)."""
        out: dict[str, float] = {}
        for o in self.outcomes:
            out[o.cell.backend] = out.get(o.cell.backend, 0.0) + o.wall_s
        return out


def run_sweep(grid: Grid, *, executor: str = "local", workers: int | None = None, address: str | None = None,
              cpus_per_run: float = 1, gpus_per_run: float = 0, progress: bool = True, dry_run: bool = False,
              echo: Callable[[str], None] = print) -> SweepReport:
    """Run every cell of ``grid`` that is not finished; returns what became of each. With
    ``dry_run``, only say what would run (and where each unfinished run stands)."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; allowed: {', '.join(EXECUTORS)}")
    workers = workers or default_workers(cpus_per_run)
    report, started = SweepReport(), time.perf_counter()
    todo = []
    for cell in grid.cells():
        try:
            skipped = _finished_earlier(cell)
        except ValueError as exc:
            report.outcomes.append(Outcome(cell, "failed", error=f"ValueError: {exc}"))
            continue
        if skipped is not None:
            report.outcomes.append(skipped)
        else:
            todo.append(cell)
    for o in report.outcomes:
        echo(f"[{o.state}] {o.cell.label()}" + (f": {o.error}" if o.error else ""))
    echo(f"sweep: {len(todo)} to run, {len(report.by_state('skipped'))} finished earlier, "
         f"{len(report.by_state('failed'))} refused; executor {executor}, {workers} at a time")
    if dry_run:
        _echo_plan(todo, Path(grid.runs_dir), workers, echo)
        return report

    bar = tqdm(total=len(todo), desc="sweep", unit="run", disable=not progress, dynamic_ncols=True, file=sys.stderr)

    def on_outcome(outcome: Outcome) -> None:
        report.outcomes.append(outcome)
        if outcome.state == "failed":
            echo(f"[failed] {outcome.cell.label()} after {outcome.wall_s:.0f} s: {outcome.error}")
        else:
            m = outcome.metrics or {}
            echo(f"[done] {outcome.cell.label()}: error {m.get('error_cm', float('nan')):.2f} cm, "
                 f"success {m.get('success_rate', float('nan')):.1f} %, {outcome.wall_s:.0f} s")
        bar.update(1)
        bar.set_postfix(failed=len(report.by_state("failed")))

    try:
        with sigterm_as_exit():
            waits = shared_phase_waits(todo)
            if todo and executor == "local":
                _local(todo, workers, int(max(1, cpus_per_run)), on_outcome, waits)
            elif todo:
                _ray(todo, address, cpus_per_run, gpus_per_run, workers, on_outcome, waits)
    finally:  # also when stopped: the record keeps every run that finished
        bar.close()
        report.wall_s = time.perf_counter() - started
        _write_record(grid, report, executor, workers)
    return report


def _echo_plan(todo: list[Cell], runs_dir: Path, workers: int, echo: Callable[[str], None]) -> None:
    """``--dry-run``: each unfinished cell, where it stands and how long it should take in all
    (ifig_bench/experiment/estimates.py; a resumed run needs less), then the sweep's total."""
    from ifig_bench.experiment.estimates import format_duration, load_rates
    from ifig_bench.experiment.runner import estimate_run_config, measure_env_rates

    rates, total, env_rates, waits = load_rates(runs_dir), 0.0, {}, shared_phase_waits(todo)
    for cell in todo:
        status = cell.run_dir.status()
        where = "new" if status.get("state") == "new" else (
            f"{status.get('state')}, resumes at phase {status.get('phase')!r} "
            f"(done: {', '.join(status.get('completed_phases', [])) or 'none'})")
        copies = tuple(phase for _, phase in waits.get(cell, ()))
        where += "".join(f"; copies phase {phase!r} from {source.label()} once that has it"
                         for source, phase in waits.get(cell, ()))
        try:
            estimate = estimate_run_config(cell.run_config(), rates=rates, will_copy=copies)
        except ValueError:  # an engine no finished run has measured (with this observation): measure it now
            if cell.backend not in env_rates:
                env_rates[cell.backend] = measure_env_rates(cell.task, cell.backend)
            estimate = estimate_run_config(cell.run_config(), env_rates[cell.backend], rates, will_copy=copies)
        total += estimate.seconds
        echo(f"[to run] {cell.label()}: {where}, ~{format_duration(estimate.seconds)} in all{estimate.note()}")
    if todo:
        wall = total / max(1, min(workers, len(todo)))
        sources = "; ".join(rates.sources) or "the speed suite"
        measured_now = f" and env rates measured now on {', '.join(env_rates)}" if env_rates else ""
        echo(f"estimated: ~{format_duration(total)} of run time, ~{format_duration(wall)} of wall-clock "
             f"with {workers} at a time; from {sources}{measured_now}")


@contextlib.contextmanager
def sigterm_as_exit():
    """SIGTERM (``kill``, a batch scheduler's stop) unwinds like Ctrl-C instead of ending the
    process on the spot (exit code 143), so the runs in flight are stopped and marked so (their
    status ``stopped``, lock released, resumable) and a sweep's record is written. Used by
    ``sweep``, its worker processes and ``run``."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _command_line() -> list[str]:
    """How the sweep was started, as a user would type it (``python -m ifig_bench ...``)."""
    if sys.argv and Path(sys.argv[0]).name == "__main__.py" and Path(sys.argv[0]).parent.name == "ifig_bench":
        return ["python", "-m", "ifig_bench", *sys.argv[1:]]
    return list(sys.argv)


def _memory_gb() -> float | None:
    try:
        return round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        return None


def _write_record(grid: Grid, report: SweepReport, executor: str, workers: int) -> Path:
    """``<runs_dir>/sweeps/<date>-<random>.json``: the command, grid, machine and what became of each run."""
    from ifig_bench.experiment.runner import library_versions

    stamp = time.strftime("%Y-%m-%dT%H-%M-%S")
    # a random suffix: two sweeps can end in the same second (concurrent sweeps over disjoint grids)
    path = Path(grid.runs_dir) / "sweeps" / f"{stamp}-{uuid.uuid4().hex[:8]}.json"
    atomic_write_json(path, {
        "date": stamp, "command": _command_line(), "executor": executor, "workers": workers,
        "grid": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(grid).items()},
        "machine": {"node": platform.node(), "cpus": os.cpu_count(), "usable_cpus": len(os.sched_getaffinity(0)),
                    "processor": cpu_model(), "memory_gb": _memory_gb()},
        "versions": library_versions(), "wall_s": report.wall_s, "wall_s_per_backend": report.wall_per_backend(),
        "outcomes": [{k: v for k, v in o.to_dict().items() if k != "cell"} for o in report.outcomes],
    })
    return path


def _main(argv: list[str]) -> int:
    """``python -m ifig_bench.experiment.sweep CELL_JSON``: one cell in a fresh process (the local executor's
    worker). Prints its outcome as the last line of stdout."""
    with sigterm_as_exit():  # stopped by its sweep: the run is marked stopped, resumable
        outcome = execute(Cell(**json.loads(argv[0])))
    print(json.dumps({"state": outcome.state, "error": outcome.error, "metrics": outcome.metrics}))
    return 0 if outcome.state != "failed" else 1


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
