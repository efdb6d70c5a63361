"""Read a runs directory into tables: one row per run (finished, failed or unfinished), one row
per (run, phase) of timings, and the transfer evaluations. The only reader of run directories
for ``table``, ``plot`` and ``sweep``: they never parse the files themselves.

Layout (ifig_bench/experiment/run_dir.py): ``<runs_dir>/<task>/<backend>/<method>/seed<k>/`` with config.json,
status.json, metrics.json (when finished) and timings.json; transfer evaluations of that run
on another engine in ``.../seed<k>/transfer/<engine>/metrics.json`` (ifig_bench/experiment/transfer.py).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from backends.registry import FIRST_REALISATION, REALISATIONS, stored_realisation
from ifig_bench.evaluation import family_scores
from ifig_bench.experiment.fingerprint import fingerprint_of_config
from ifig_bench.experiment.run_dir import (
    CONFIG_FILE,
    EVALUATION_FILE,
    METRICS_FILE,
    STATUS_FILE,
    TIMINGS_FILE,
    curve_path,
    iter_run_dirs,
    run_file_fix,
)
from ifig_bench.experiment.transfer import TRANSFER_DIR
from ifig_bench.files import UnreadableFile, read_csv, read_json
from tasks.instructions import FAMILIES

#: Columns of :func:`collect_runs`.
RUN_COLUMNS = ["task", "backend", "method", "seed", "state", "preset", "fingerprint", "eval_episodes", "episodes",
               "error_cm", "success_rate", "physics_faults", "train_wall_s", "total_wall_s", "env_steps", "error",
               "path"]
#: Per instruction family (tasks.instructions.FAMILIES), columns ``<family>:error_cm`` and
#: ``<family>:success_rate`` of :func:`collect_runs` (NaN where the family did not occur).
FAMILY_COLUMNS = [f"{family}:{metric}" for family in FAMILIES for metric in ("error_cm", "success_rate")]
RUN_COLUMNS += FAMILY_COLUMNS
#: Columns of :func:`collect_phase_timings`.
PHASE_COLUMNS = ["task", "backend", "method", "seed", "phase", "wall_s", "env_steps", "physics_s", "render_s",
                 "learning_s"]
#: Columns of :func:`collect_transfers`.
TRANSFER_COLUMNS = ["task", "trained_on", "evaluated_on", "method", "seed", "preset", "episodes", "error_cm",
                    "success_rate", "physics_faults", "path"]


def _seed_of(folder: Path) -> int:
    return int(folder.name.removeprefix("seed"))


def collect_runs(runs_dir, preset: str | None = None) -> pd.DataFrame:
    """One row per run directory under ``runs_dir`` (every task, backend, method, seed).

    ``state`` is ``done`` (metrics present), ``failed`` (also: a run file unreadable),
    ``stopped`` (by SIGTERM or Ctrl-C; resumable), ``running`` (unfinished: killed or in
    progress), ``new`` or ``outdated`` (made by an older realisation of its backend: finished or
    not, never averaged); metric columns are NaN unless done. ``error`` is the status's error
    message (or why a file is unreadable), if any. ``preset`` filters by the preset name stored in config.json.
    """
    rows = []
    for folder in iter_run_dirs(runs_dir):
        task, backend, method = folder.parts[-4], folder.parts[-3], folder.parts[-2]
        try:
            config, status, metrics, timings = (_read_run_file(folder, name, default) for name, default in (
                (CONFIG_FILE, {}), (STATUS_FILE, {}), (METRICS_FILE, None), (TIMINGS_FILE, {})))
        except UnreadableFile as exc:  # listed among the failed runs; the others are still read
            config = _config_or_empty(folder)
            run_preset = config.get("preset", {}).get("name")
            if preset is None or run_preset in (preset, None):  # an unreadable config: preset unknown, always listed
                rows.append({"task": task, "backend": backend, "method": method, "seed": _seed_of(folder),
                             "state": "failed", "preset": run_preset, "fingerprint": fingerprint_of_config(config),
                             "error": str(exc), "path": str(folder)})
            continue
        run_preset = config.get("preset", {}).get("name")
        if preset is not None and run_preset != preset:
            continue
        state = status.get("state", "new")
        if state == "done" and metrics is None:
            state = "running"
        made_by, current = stored_realisation(config), REALISATIONS.get(config.get("backend", backend))
        if current is not None and made_by != current:  # old results are replaced, never mixed in
            state = OUTDATED
            status = {"error": f"made by realisation {made_by} of the {config.get('backend', backend)} backend "
                               f"(the code is at {current}: backends/registry.py, REALISATIONS)"}
        row = {"task": config.get("task", task), "backend": config.get("backend", backend),
               "method": config.get("method", method), "seed": config.get("seed", _seed_of(folder)),
               "state": state, "preset": run_preset, "fingerprint": fingerprint_of_config(config),
               "eval_episodes": config.get("preset", {}).get("eval_episodes"),
               "error": status.get("error"), "path": str(folder),
               "env_steps": sum(int(t.get("env_steps", 0)) for k, t in timings.items() if k != "evaluate")}
        if state == "done":
            row.update({k: metrics.get(k) for k in ("episodes", "error_cm", "success_rate", "physics_faults",
                                                     "train_wall_s", "total_wall_s")})
            row.update(_family_columns(folder, row["task"], metrics))
        rows.append(row)
    frame = pd.DataFrame(rows, columns=RUN_COLUMNS)
    for column in ("error_cm", "success_rate", "train_wall_s", "total_wall_s", *FAMILY_COLUMNS):
        frame[column] = frame[column].astype(float)
    return frame


#: The state of a run made by an older realisation of its backend (backends/registry.py): listed
#: with the missing runs, never averaged.
OUTDATED = "outdated"


def _read_run_file(folder: Path, name: str, default):
    """A run's JSON file; one that is unreadable, or not the object it should be, raises UnreadableFile."""
    value = read_json(folder / name, default, fix=run_file_fix(folder))
    if value is not default and not isinstance(value, dict):
        raise UnreadableFile(folder / name, f"expected a JSON object, found {type(value).__name__}",
                             run_file_fix(folder))
    return value


def _config_or_empty(folder: Path) -> dict:
    try:
        return _read_run_file(folder, CONFIG_FILE, {})
    except UnreadableFile:
        return {}


#: Joins a method's name and a fingerprint prefix where one method has runs of several configurations.
CONFIGURATION_SEPARATOR = "@"


def base_method(name: str) -> str:
    """The registry name of a (possibly configuration-labelled, ``gt-flat@1a2b3c``) method."""
    return str(name).split(CONFIGURATION_SEPARATOR)[0]


def separate_configurations(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Runs of one method on one task made with different configurations (fingerprints) are never
    averaged: where a method has several on a task, each configuration becomes its own row there,
    ``<method>@<fingerprint prefix>``. Per task, because a preset may give a method another budget
    on one task (``"gt-hier:multi"``, presets.py), and so another fingerprint, without its runs on
    the other task being a second configuration of it. Returns the relabelled runs and one line per
    split (task, method) saying so. Runs of one configuration keep their method's name."""
    runs = runs.copy()
    notes = []
    for (task, method), group in runs.groupby(["task", "method"], sort=True):
        prints = group["fingerprint"].dropna()  # none: a run whose config.json is unreadable (listed as failed)
        if prints.nunique() <= 1:
            continue
        counts = prints.value_counts()
        runs.loc[prints.index, "method"] = [f"{method}{CONFIGURATION_SEPARATOR}{str(p)[:6]}" for p in prints]
        notes.append(f"{method} ({task}): runs of {len(counts)} configurations are kept apart, never averaged "
                     f"(fingerprint: runs) " + ", ".join(f"{str(p)[:6]}: {n}" for p, n in counts.items()))
    return runs, notes


def _family_columns(folder: Path, task: str, metrics: dict) -> dict:
    """A finished run's per-family scores: from metrics.json, or for runs made before it stored
    them, from its evaluation.csv (every episode's instruction, error and success)."""
    families = metrics.get("per_family")
    if families is None:
        # rows without the columns (a hand-made or truncated file) are left out, not a crash
        rows = [r for r in read_csv(folder / EVALUATION_FILE) if {"instruction", "error_cm", "success"} <= set(r)]
        families = family_scores(task, [(r["instruction"], float(r["error_cm"]), bool(int(r["success"])))
                                        for r in rows])
    return {f"{family}:{metric}": scores[metric] for family, scores in families.items()
            for metric in ("error_cm", "success_rate")}


def collect_existing_runs(runs_dir, preset: str | None = None) -> pd.DataFrame:
    """:func:`collect_runs` for a command's ``--runs-dir``: a clear error for a folder that does
    not exist or holds no run directories, instead of empty tables."""
    if not Path(runs_dir).is_dir():
        raise ValueError(f"runs directory {str(runs_dir)!r} does not exist; "
                         f"pass --runs-dir with the folder `run` wrote")
    runs = collect_runs(runs_dir, preset)
    if runs.empty and collect_runs(runs_dir).empty:
        raise ValueError(f"no run directories in {str(runs_dir)!r} "
                         f"(expected <task>/<backend>/<method>/seed<k>/config.json)")
    return runs


def collect_phase_timings(runs_dir, preset: str | None = None) -> pd.DataFrame:
    """One row per (finished run, phase), evaluation included as phase ``evaluate``."""
    rows = []
    runs = collect_runs(runs_dir, preset)
    for run in runs[runs["state"] == "done"].itertuples():
        for phase, timing in read_json(Path(run.path) / TIMINGS_FILE, default={}).items():
            rows.append({"task": run.task, "backend": run.backend, "method": run.method, "seed": run.seed,
                         "phase": phase, **{k: timing.get(k) for k in PHASE_COLUMNS[5:]}})
    return pd.DataFrame(rows, columns=PHASE_COLUMNS)


#: Columns of :func:`collect_controller_evaluations`.
CONTROLLER_COLUMNS = ["task", "backend", "method", "seed", "kind", "goals", "start_distance_cm", "final_distance_cm"]


def collect_controller_evaluations(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (finished run, kind of goal) of a hierarchical method's goal-reaching controller
    measured alone on its fixed goals (``controller_evaluation`` in metrics.json: GT Hier on state
    goals, IFIG on their pictures): how many goals, the moved object's mean start and final
    distance to its goal (cm). ``runs`` is :func:`collect_runs`'s frame (methods possibly labelled
    by configuration); runs without the figures are skipped."""
    rows = []
    for run in runs[runs["state"] == "done"].itertuples():
        metrics = read_json(Path(run.path) / METRICS_FILE, default={}) or {}
        figures = metrics.get("controller_evaluation") if isinstance(metrics, dict) else None
        if not isinstance(figures, dict):
            continue
        for kind, values in figures.items():
            if isinstance(values, dict) and "final_distance_cm" in values:
                rows.append({"task": run.task, "backend": run.backend, "method": run.method, "seed": run.seed,
                             "kind": kind, "goals": values.get("goals"),
                             "start_distance_cm": values.get("start_distance_cm"),
                             "final_distance_cm": values.get("final_distance_cm")})
    return pd.DataFrame(rows, columns=CONTROLLER_COLUMNS)


def collect_transfers(runs_dir, preset: str | None = None, failed: list[str] | None = None) -> pd.DataFrame:
    """One row per finished transfer evaluation (a policy trained on one engine, evaluated on another).

    A transfer whose ``metrics.json`` is unreadable (empty, cut short, not the object the
    ``transfer`` command writes) is left out; when ``failed`` is a list, a line naming it, the
    file and what to do is appended to it (``table`` lists it with the failed runs)."""
    rows = []
    for folder in iter_run_dirs(runs_dir):
        for metrics_path in sorted((folder / TRANSFER_DIR).glob(f"*/{METRICS_FILE}")):
            fix = f"remove the folder {str(metrics_path.parent)!r} and run `transfer` again"
            try:
                m = read_json(metrics_path, fix=fix)
                if not isinstance(m, dict):
                    raise UnreadableFile(metrics_path, f"expected a JSON object, found {type(m).__name__}", fix)
                missing = [k for k in TRANSFER_METRIC_KEYS if k not in m]
                if missing:
                    raise UnreadableFile(metrics_path, f"it lacks {', '.join(missing)}", fix)
            except UnreadableFile as exc:
                run_preset = _config_or_empty(folder).get("preset", {}).get("name")
                if failed is not None and (preset is None or run_preset in (preset, None)):
                    failed.append(f"transfer of {folder.parts[-2]} {folder.parts[-4]} {folder.parts[-3]} "
                                  f"{folder.name} to {metrics_path.parent.name} failed: {exc}")
                continue
            if preset is not None and m.get("preset") != preset:
                continue
            outdated = [(role, m[role], made_by) for role, made_by in (
                ("trained_on", m.get("trained_on_realisation", FIRST_REALISATION)),
                ("evaluated_on", m.get("evaluated_on_realisation", FIRST_REALISATION)))
                if REALISATIONS.get(m[role], made_by) != made_by]
            if outdated:  # old results are replaced, never mixed in
                if failed is not None:
                    failed.append(f"transfer of {m['method']} {m['task']} {m['trained_on']} seed{m['seed']} to "
                                  f"{m['evaluated_on']} outdated: " + "; ".join(
                                      f"made by realisation {made_by} of the {engine} backend (the code is at "
                                      f"{REALISATIONS[engine]})" for _, engine, made_by in outdated))
                continue
            rows.append({"task": m["task"], "trained_on": m["trained_on"], "evaluated_on": m["evaluated_on"],
                         "method": m["method"], "seed": m["seed"], "preset": m.get("preset"),
                         "episodes": m["episodes"], "error_cm": m["error_cm"], "success_rate": m["success_rate"],
                         "physics_faults": m.get("physics_faults", 0), "path": str(metrics_path.parent)})
    return pd.DataFrame(rows, columns=TRANSFER_COLUMNS)


#: The keys of a transfer's metrics.json the tables read.
TRANSFER_METRIC_KEYS = ("task", "trained_on", "evaluated_on", "method", "seed", "episodes", "error_cm",
                        "success_rate")


def read_curve(run_path, name: str) -> pd.DataFrame:
    """A run's learning curve ``curves/<name>.csv`` (one row per update or episode, run_dir.py),
    as written; an empty frame when the file is missing or empty (a run that has not logged yet)."""
    path = curve_path(run_path, name)
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame()
    return pd.read_csv(path)


#: Columns of :func:`collect_image_agreement`.
IMAGE_AGREEMENT_COLUMNS = ["from_engine", "to_engine", "task", "layouts", "max_centroid_gap_px",
                           "mean_abs_pixel_difference", "centroid_gap_px", "path"]


def collect_image_agreement(runs_dir) -> pd.DataFrame:
    """One row per (engine pair, task) of ``<runs_dir>/transfer_images/<from>_to_<to>.json``: how
    much the 48x48 pictures of the same layouts differ between two engines (``centroid_gap_px``
    is the per-object mean centroid gap, a dict)."""
    rows = []
    for path in sorted((Path(runs_dir) / "transfer_images").glob("*_to_*.json")):
        payload = read_json(path)
        for task, figures in sorted(payload.get("tasks", {}).items()):
            rows.append({"from_engine": payload["from"], "to_engine": payload["to"], "task": task,
                         "layouts": figures.get("layouts"), "max_centroid_gap_px": figures.get("max_centroid_gap_px"),
                         "mean_abs_pixel_difference": figures.get("mean_abs_pixel_difference"),
                         "centroid_gap_px": dict(figures.get("centroid_gap_px", {})), "path": str(path)})
    return pd.DataFrame(rows, columns=IMAGE_AGREEMENT_COLUMNS)


#: Columns of :func:`collect_sweeps`.
SWEEP_COLUMNS = ["date", "command", "executor", "workers", "machine", "ran", "skipped", "failed", "wall_s",
                 "wall_s_per_backend", "path"]


def collect_sweeps(runs_dir, preset: str | None = None) -> pd.DataFrame:
    """One row per sweep record (``<runs_dir>/sweeps/<date>.json``, written by ifig_bench.experiment.sweep)
    that ran or failed something: when, with which command, on which machine, and how long."""
    rows = []
    for path in sorted(Path(runs_dir).glob("sweeps/*.json")):
        record = read_json(path)
        if preset is not None and record.get("grid", {}).get("preset") != preset:
            continue
        states = [o.get("state") for o in record.get("outcomes", [])]
        if not any(s in ("done", "failed") for s in states):
            continue
        machine = record.get("machine", {})
        rows.append({"date": record.get("date"), "command": " ".join(record.get("command", [])),
                     "executor": record.get("executor"), "workers": record.get("workers"),
                     "machine": f"{machine.get('processor')}, {machine.get('usable_cpus')} usable cores, "
                                f"{machine.get('memory_gb')} GB",
                     "ran": states.count("done"), "skipped": states.count("skipped"), "failed": states.count("failed"),
                     "wall_s": record.get("wall_s"), "wall_s_per_backend": record.get("wall_s_per_backend", {}),
                     "path": str(path)})
    return pd.DataFrame(rows, columns=SWEEP_COLUMNS)
