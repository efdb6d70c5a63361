"""One experiment run: config -> env factory -> training phases (each timed, checkpointed,
resumable) -> evaluation on the task's fixed evaluation set -> run directory (run_dir.py). What a
method is, trains and costs comes from its registry record (ifig_bench/methods/__init__.py).

Timing per phase: wall-clock, env steps, and the split of the wall-clock between simulation
(``env.unwrapped.timing["physics_s"]``), rendering (``render_s``) and learning (the rest:
gradient updates, VAE encoding, policy inference, bookkeeping). Timings count the work that a
run keeps: after a kill, the time between the last checkpoint and the kill is not counted.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

import ifig_bench
from backends.registry import realisation, stored_realisation
from ifig_bench.env import ENV_ID
from ifig_bench.evaluation import EpisodeRecord, EvaluationResult, run_episode
from ifig_bench.experiment.estimates import Estimate, estimate_run, load_rates
from ifig_bench.experiment.fingerprint import budget_entry, configuration_fingerprint, without_added_defaults
from ifig_bench.experiment.machine_speed import describe_machine
from ifig_bench.experiment.presets import Preset, upgrade_preset_dict
from ifig_bench.experiment.run_dir import EVALUATE, EVALUATION_FILE, EVALUATION_TIMING_FILE, RunDir
from ifig_bench.experiment.shared_phases import REUSED_FROM, adopt_phase, find_source, phase_key, record_phase_key
from ifig_bench.files import atomic_write_csv, atomic_write_json, read_csv, read_json
from ifig_bench.methods import get_method
from tasks import spec
from tasks.evaluation_set import evaluation_set


@dataclass(frozen=True)
class RunConfig:
    task: str
    backend: str
    method: str
    seed: int
    preset: Preset
    runs_dir: Path
    #: Copy a phase a sibling run already computed identically instead of training it again
    #: (shared_phases.py: GT Hier and GT Hier + goal's controller).
    share_phases: bool = True

    @property
    def run_dir(self) -> RunDir:
        return RunDir(self.runs_dir, self.task, self.backend, self.method, self.seed)

    def label(self) -> str:
        return f"{self.task}/{self.backend}/{self.method}/seed{self.seed}"


class RunFailed(RuntimeError):
    """A run stopped (non-finite loss, ...); its state is saved and status.json says why."""


def library_versions() -> dict:
    import importlib.metadata as md

    import torch

    from ifig_bench.methods.fast_sac import fast_float32_matmul

    out = {"python": platform.python_version(), "platform": platform.platform(), "ifig_bench": ifig_bench.__version__,
           "task_spec": spec.SPEC_VERSION,
           # the vector instructions torch's kernels use here: the same seed, code and libraries on
           # CPUs of different capability give float sums that differ in the last bits, and an RL
           # run amplifies them (session 11: GT Hier + goal seed 0 scored 5.34 cm and, rerun on an
           # AVX512 machine, 8.67), so two runs are only bit-comparable on the same capability
           "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
           # the float32 matmul route of the phases that ask for the fastest exact one (IFIG's
           # controller): "bf16" = oneDNN's kernels where they keep float32-grade products (fast_sac.py)
           "fast_float32_matmul": fast_float32_matmul()}
    for package in ("numpy", "torch", "stable-baselines3", "gymnasium", "scipy", "mujoco", "pybullet", "robosuite"):
        try:
            out[package] = md.version(package)
        except md.PackageNotFoundError:
            pass
    return out


def make_env(task: str, backend: str, include_image: bool):
    return gym.make(ENV_ID, task=task, backend=backend, include_image=include_image)


class PhaseContext:
    """What a trainer's phase may use: its budget (``budget``: the preset's for the method), the
    env factory (tracked for timing), curves, checkpoints, outputs of earlier phases, progress
    bars, pictures.

    Models and checkpoints are read from the run's directory (``config.run_dir``); envs are made
    on ``env_backend``, the run's own engine unless given (a transfer evaluates a run's policy
    on another engine).
    """

    def __init__(self, config: RunConfig, phase: str, progress: bool, env_backend: str | None = None):
        self.config, self.phase, self.show_progress = config, phase, progress
        self.task, self.seed, self.preset = config.task, config.seed, config.preset
        self.budget = config.preset.budget(config.method, config.task)
        self.backend = env_backend or config.backend
        self.run_dir = config.run_dir
        self._envs: list = []
        self._started = time.perf_counter()
        self._offset = {"wall_s": 0.0, "env_steps": 0, "physics_s": 0.0, "render_s": 0.0}
        point = self.run_dir.load_checkpoint(phase) if phase else None
        if point is not None:
            self._offset.update(point[2].get("timing", {}))

    def make_env(self, include_image: bool):
        env = make_env(self.task, self.backend, include_image)
        self._envs.append(env.unwrapped)
        return env

    def timing(self) -> dict:
        envs = self._envs
        physics = self._offset["physics_s"] + sum(e.timing["physics_s"] for e in envs)
        render = self._offset["render_s"] + sum(e.timing["render_s"] for e in envs)
        wall = self._offset["wall_s"] + time.perf_counter() - self._started
        steps = int(self._offset["env_steps"] + sum(e.timing["steps"] for e in envs))
        return {"wall_s": wall, "env_steps": steps, "physics_s": physics, "render_s": render,
                "learning_s": max(0.0, wall - physics - render)}

    def progress(self, total: int, desc: str, unit: str = "it", initial: int = 0):
        return tqdm(total=total, initial=initial, desc=f"  {desc}", unit=unit, disable=not self.show_progress,
                    dynamic_ncols=True, leave=True, file=sys.stderr,
                    mininterval=0.2 if sys.stderr.isatty() else 15.0)

    def curve(self, name: str, step_key: str):
        return self.run_dir.curve(name, step_key)

    def checkpoint(self, step: int, write, extra: dict | None = None):
        timing = self.timing()
        return self.run_dir.save_checkpoint(self.phase, step, write, {**(extra or {}), "timing": timing})

    def resume_point(self):
        """(step, folder, extra) of this phase's last checkpoint, or None to start it afresh."""
        return self.run_dir.load_checkpoint(self.phase)

    def output(self, phase: str) -> Path:
        point = self.run_dir.load_checkpoint(phase)
        if point is None:
            raise RuntimeError(f"phase {phase!r} has no checkpoint in {self.run_dir.root}; the run is incomplete")
        return point[1]

    def figure_reconstructions(self, vae, images, name: str) -> None:
        from ifig_bench.experiment.figures import save_reconstructions

        save_reconstructions(vae, images, self.run_dir.figures / name)

    def figure_imagined_goals(self, rows, name: str) -> None:
        from ifig_bench.experiment.figures import save_imagined_goals

        save_imagined_goals(rows, self.run_dir.figures / name)


def resolved_config(config: RunConfig, trainer, describe: dict | None) -> dict:
    preset = _as_json(config.preset.to_dict())
    hyperparameters = _as_json(trainer.hyperparameters())
    return {
        "task": config.task, "backend": config.backend, "method": config.method, "seed": config.seed,
        "fingerprint": configuration_fingerprint(config.method, hyperparameters,
                                                 budget_entry(config.method, preset, config.task)),
        "backend_realisation": realisation(config.backend),
        "preset": preset, "hyperparameters": hyperparameters,
        "versions": library_versions(), "backend_describe": describe, "command": sys.argv,
        "machine": describe_machine(),
    }


#: The preset's fields every run shares (its budgets are compared for the run's method only).
SHARED_PRESET_FIELDS = ("name", "seeds", "eval_episodes", "figure_episodes")


def _as_json(value):
    return json.loads(json.dumps(value))


def check_compatible(stored: dict, config: RunConfig, trainer) -> None:
    """A stored run may be resumed (or skipped as done) only with the same preset (its shared
    fields and the method's budget), method settings and backend realisation (backends/registry.py).
    A stored preset of the older flat format is read as today's (``upgrade_preset_dict``)."""
    root = config.run_dir.root
    wanted = config.preset.to_dict()
    have = upgrade_preset_dict(stored.get("preset", {}))
    # A field or budget the stored run does not have was added after it started: the run cannot
    # have used it, so it is no conflict.
    diffs = [k for k in SHARED_PRESET_FIELDS if k in have and have[k] != wanted[k]]
    record = get_method(config.method)
    key = record.budget_key_in(wanted["budgets"], config.task)
    stored_budget = have.get("budgets", {}).get(record.budget_key_in(have.get("budgets", {}), config.task))
    if stored_budget is not None and _as_json(stored_budget) != _as_json(wanted["budgets"].get(key)):
        have[f"budget of {key}"], wanted[f"budget of {key}"] = stored_budget, wanted["budgets"].get(key)
        diffs.append(f"budget of {key}")
    if diffs:
        detail = ", ".join(f"{k}={have.get(k)!r} (asked {wanted[k]!r})" for k in diffs[:4])
        raise ValueError(
            f"{root} was started with preset {have.get('name')!r} and you asked for {wanted['name']!r} "
            f"(differs in {detail}); rerun with --preset {have.get('name')} (and the same --eval-episodes), "
            f"or choose another --runs-dir")
    if not same_hyperparameters(stored, trainer):
        raise ValueError(f"{root} was started with other {config.method} hyperparameters; choose another --runs-dir")
    made_by, current = stored_realisation(stored), realisation(config.backend)
    if made_by != current:
        raise ValueError(f"{root} was made by realisation {made_by} of the {config.backend} backend and this code is "
                         f"realisation {current} (backends/registry.py, REALISATIONS): its results would mix two "
                         f"engines; move the folder away, or choose another --runs-dir")


def same_hyperparameters(stored: dict, trainer) -> bool:
    """Whether a stored run's config.json has this code's settings for its method (as JSON
    stores them: tuples become lists). A hyperparameter added after the run was made
    (fingerprint.ADDED_LATER) agrees while this code holds it at the value that means "as before",
    as the fingerprint does."""
    method = stored.get("method") or trainer.name
    return (without_added_defaults(method, trainer.hyperparameters())
            == without_added_defaults(method, stored.get("hyperparameters") or {}))


def _record_row(record: EpisodeRecord) -> dict:
    return {"index": record.index, "instruction": record.instruction, "error_cm": record.error_cm,
            "success": int(record.success), "steps": record.steps, "episode_return": record.episode_return,
            "physics_fault": int(record.physics_fault), "physics_fault_reason": record.physics_fault_reason or "",
            "final_distances": json.dumps(record.final_distances)}


def _row_record(row: dict) -> EpisodeRecord:
    return EpisodeRecord(index=int(row["index"]), instruction=row["instruction"], error_cm=float(row["error_cm"]),
                         success=bool(int(row["success"])), steps=int(row["steps"]),
                         episode_return=float(row["episode_return"]), physics_fault=bool(int(row["physics_fault"])),
                         physics_fault_reason=row["physics_fault_reason"] or None,
                         final_distances=json.loads(row["final_distances"]))


#: Torch intra-op threads. One: the networks are small, and on a shared 2-core machine a second
#: spinning OpenMP thread made VAE updates 20x slower (measured); IFIG_TORCH_THREADS overrides.
TORCH_THREADS = int(os.environ.get("IFIG_TORCH_THREADS", "1"))


def run_one(config: RunConfig, *, resume: bool = False, progress: bool = True, echo=print) -> dict:
    """Train (or resume) and evaluate one run. Returns its metrics; a finished run is not redone.

    The run directory is locked for the duration (``RunDir.lock``): a second process asked for
    the same run (two sweeps over overlapping grids, a ``run`` beside a sweep) is refused with
    a clear error instead of interleaving checkpoints with the first.
    """
    config.run_dir.root.mkdir(parents=True, exist_ok=True)
    with config.run_dir.lock():
        return _run_one_locked(config, resume=resume, progress=progress, echo=echo)


def check_startable(config: RunConfig, resume: bool, trainer=None) -> dict | None:
    """What :func:`run_one` refuses before any work, checked from the run directory alone (a
    command calls it for every run before its first): a stored run of other settings, an
    unfinished run without ``resume``. Returns the stored config.json, or None for a new run."""
    rd = config.run_dir
    stored = rd.read_json(rd.config_path)
    if stored is None:
        return None
    check_compatible(stored, config, trainer or get_method(config.method).trainer())
    if not resume and not rd.is_done():
        status = rd.status()
        raise ValueError(f"{rd.root} holds an unfinished run (state {status.get('state')!r}, phase "
                         f"{status.get('phase')!r}); pass --resume to continue it, or remove the folder")
    return stored


def _run_one_locked(config: RunConfig, *, resume: bool, progress: bool, echo) -> dict:
    import torch

    torch.set_num_threads(TORCH_THREADS)
    trainer = get_method(config.method).trainer()
    rd = config.run_dir
    stored = check_startable(config, resume, trainer)
    if stored is not None:
        if rd.is_done():
            echo(f"[skip] {config.label()}: finished earlier ({rd.root})")
            return rd.read_json(rd.metrics_path)
        echo(f"[resume] {config.label()} from phase {rd.status().get('phase')!r}")
        rd.clean_staging()
    else:
        rd.root.mkdir(parents=True, exist_ok=True)
        env = make_env(config.task, config.backend, include_image=False)
        try:
            describe = env.unwrapped.backend.describe()
        finally:
            env.close()
        atomic_write_json(rd.config_path, resolved_config(config, trainer, describe))
        rd.start()
        echo(f"[start] {config.label()} -> {rd.root}")

    timings = rd.read_json(rd.timings_path, default={})
    completed = rd.completed_phases()
    try:
        for phase in trainer.phases:
            if phase in completed:
                continue
            rd.begin_phase(phase)
            key = phase_key(trainer, config, phase)
            source = find_source(config, phase, key) if config.share_phases else None
            if source is not None:
                timings[phase] = adopt_phase(source, rd, phase, trainer.shared_phase_files(phase))
                echo(f"[reuse] {config.label()}: phase {phase!r} copied from {source} (the same computation)")
            else:
                ctx = PhaseContext(config, phase, progress)
                trainer.run_phase(phase, ctx)
                timings[phase] = ctx.timing()
            atomic_write_json(rd.timings_path, timings)
            record_phase_key(rd, phase, key)
            rd.phase_done(phase)
        rd.begin_phase(EVALUATE)
        result, eval_timing = evaluate_run_policy(config, trainer, backend=config.backend, out_dir=rd.root,
                                                  timing_name=EVALUATION_TIMING_FILE, progress=progress)
    except Exception as exc:
        from ifig_bench.methods.vae import NonFiniteLoss

        if isinstance(exc, NonFiniteLoss):
            rd.fail(str(exc))
            raise RunFailed(f"{config.label()} stopped: {exc}. The last checkpoint and the state at the failure are in "
                            f"{rd.root} (status.json says which phase); "
                            f"a lower learning rate or another seed may help") from exc
        rd.interrupted(f"{type(exc).__name__}: {exc}")
        raise
    except (KeyboardInterrupt, SystemExit) as exc:  # SIGTERM (sigterm_as_exit) or Ctrl-C: resumable
        how = "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else "SIGTERM" if exc.code == 143 else f"exit {exc.code}"
        phase = rd.status().get("phase")
        rd.stopped(f"stopped from outside ({how}) in phase {phase!r}; --resume continues it")
        echo(f"[stopped] {config.label()} ({how}) in phase {phase!r}: resumable from its last checkpoint "
             f"with --resume ({rd.root})")
        raise
    timings[EVALUATE] = eval_timing
    atomic_write_json(rd.timings_path, timings)
    metrics = {**result.summary(), "seed": config.seed, "preset": config.preset.name,
               "eval_set_size": spec.EVAL_SET_SIZE,
               "train_wall_s": sum(t["wall_s"] for k, t in timings.items() if k != EVALUATE),
               "total_wall_s": sum(t["wall_s"] for t in timings.values())}
    reused = {k: t[REUSED_FROM] for k, t in timings.items() if REUSED_FROM in t}
    if reused:  # the training time above still counts them: the method's whole cost
        metrics["reused_phases"] = reused
    if hasattr(trainer, "run_metrics"):  # a method's own figures (GT Hier: its controller's goal reaching)
        metrics.update(trainer.run_metrics(rd.root))
    atomic_write_json(rd.metrics_path, metrics)
    rd.finish()
    echo(f"[done] {config.label()}: error {result.error_cm:.2f} cm, success {result.success_rate:.1f} % "
         f"over {len(result.episodes)} episodes, {metrics['total_wall_s']:.0f} s")
    return metrics


def evaluate_run_policy(config: RunConfig, trainer, *, backend: str, out_dir: Path, timing_name: str,
                        progress: bool, figures: bool = True) -> tuple[EvaluationResult, dict]:
    """Evaluate the policy of run ``config`` (loaded from its run directory by
    ``trainer.make_policy``) on ``backend``: the task's fixed evaluation set's first
    ``config.preset.eval_episodes`` episodes, resumable episode by episode.

    ``out_dir/evaluation.csv`` is rewritten atomically after each episode, with the timing so
    far in ``out_dir/<timing_name>``; the rows already there that match the set's order are
    kept, so a killed evaluation continues where it stopped. ``figures``: let the trainer draw
    its evaluation pictures (into the run's figures/). Returns the result and the timing.
    """
    evaluation_path, timing_path = Path(out_dir) / EVALUATION_FILE, Path(out_dir) / timing_name
    ctx = PhaseContext(config, "", progress, env_backend=backend)
    ctx._offset.update(read_json(timing_path, default={}))
    episodes = evaluation_set(config.task)[: config.preset.eval_episodes]
    stored_rows = read_csv(evaluation_path)
    rows = [r for k, r in enumerate(stored_rows) if k < len(episodes) and int(r["index"]) == episodes[k].index]
    # rows past the kept prefix (an evaluation over more episodes) are dropped from the file too
    dropped_rows = len(rows) < len(stored_rows)
    env = ctx.make_env(include_image=trainer.needs_images)
    try:
        policy = trainer.make_policy(ctx)
        result = EvaluationResult(task=config.task, backend=backend, method=config.method,
                                  episodes=[_row_record(r) for r in rows])
        where = "" if backend == config.backend else f" on {backend}"
        bar = ctx.progress(len(episodes), f"evaluate {config.method}{where} (fixed set)", unit="ep", initial=len(rows))
        for episode in episodes[len(rows):]:
            record = run_episode(env, policy, episode)
            result.episodes.append(record)
            rows.append(_record_row(record))
            atomic_write_csv(evaluation_path, rows)
            atomic_write_json(timing_path, {k: v for k, v in ctx.timing().items() if k != "learning_s"})
            bar.update(1)
            bar.set_postfix(error=f"{result.error_cm:.2f}cm", success=f"{result.success_rate:.0f}%")
        bar.close()
        if not rows or dropped_rows:
            atomic_write_csv(evaluation_path, rows)
        draw = getattr(trainer, "figures", None)
        if figures and draw is not None and config.preset.figure_episodes > 0:
            draw(ctx, env, policy, episodes[: config.preset.figure_episodes])
    finally:
        env.close()
    return result, ctx.timing()


# -- estimates --------------------------------------------------------------------------------
def measure_env_rates(task: str, backend: str, steps: int = 30) -> dict:
    """Env steps per second with and without the rendered image, from a short warm-up."""
    rates = {}
    for include_image in (True, False):
        env = make_env(task, backend, include_image)
        try:
            env.reset(seed=0)
            rng = np.random.default_rng(0)
            started = time.perf_counter()
            for _ in range(steps):
                env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            rates["image" if include_image else "state"] = steps / (time.perf_counter() - started)
        finally:
            env.close()
    return rates


def estimate_seconds(config: RunConfig, env_rates: dict | None = None, rates=None) -> float:
    """Seconds ``config`` should take (ifig_bench/experiment/estimates.py): the committed rates and
    the finished runs in ``config.runs_dir``; ``env_rates`` (:func:`measure_env_rates`) price the env
    steps of an engine no finished run has measured."""
    return estimate_run_config(config, env_rates, rates).seconds


def estimate_run_config(config: RunConfig, env_rates: dict | None = None, rates=None,
                        will_copy: tuple[str, ...] = ()) -> Estimate:
    """:func:`estimate_seconds` with the note of what no finished run measured (an ``Estimate``); the
    phases a finished sibling run already computed (shared_phases.py), and ``will_copy`` (phases a
    sweep's earlier run will have computed when this one starts), are not counted."""
    rates = load_rates(config.runs_dir) if rates is None else rates
    trainer = get_method(config.method).trainer()
    done = config.run_dir.completed_phases() if config.run_dir.status_path.exists() else []
    reused = [phase for phase in trainer.phases if phase not in done and config.share_phases
              and (phase in will_copy or find_source(config, phase, phase_key(trainer, config, phase)) is not None)]
    return estimate_run(config.method, config.backend, config.preset, rates, env_rates, reused=reused,
                        task=config.task)
