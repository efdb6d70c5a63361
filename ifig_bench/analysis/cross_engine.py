"""Do the results hold across engines? The analysis behind ``table``, on the DataFrames of
:mod:`ifig_bench.analysis.results` (this module never reads run directories itself).

- :func:`summarise`: Table 1's numbers per (backend, task, method): mean, std and a 95 %
  bootstrap interval over seeds of the final error (cm) and the success rate (%).
- :func:`verdicts`: per (task, method), whether the result "holds" across engines or "differs",
  by the criterion of the ``VERDICT_*`` constants (stated in words by :func:`criterion_sentence`).
- :func:`rank_agreement`: Kendall's tau of the methods' ordering between each pair of engines.
- :func:`timing_per_method`, :func:`timing_per_phase`: wall-clock per method and per phase.
- :func:`transfer_matrix`: train on engine A, evaluate on engine B.
- :func:`grid_gaps`, :func:`budgets`: what the tables were made from and what is missing.

Every function takes the rows of ONE preset: results from different presets are never averaged
(:func:`summarise` refuses a frame with several).
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pandas as pd
from scipy import stats

from ifig_bench.analysis.results import CONFIGURATION_SEPARATOR, base_method
from ifig_bench.experiment.fingerprint import current_fingerprint
from ifig_bench.methods import METHODS, order_methods
from tasks.instructions import FAMILIES

#: The two Table 1 metrics, with their units in the tables.
METRICS = {"error_cm": "cm", "success_rate": "%"}

#: Bootstrap of the mean over seeds (scipy.stats.bootstrap, BCa): confidence level, resamples,
#: and the fixed seed of its random generator, so the same runs always give the same interval.
BOOTSTRAP_CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_RNG_SEED = 0
#: Fewer seeds than this: no interval (with 2 values a bootstrap has 3 distinct resamples).
BOOTSTRAP_MIN_SEEDS = 3

#: The cross-engine criterion, all its numbers in one place. A method's result "holds" when, for
#: the error and for the success rate, the spread between engines (max - min of the engines'
#: means over seeds) is at most ``max(VERDICT_SEED_FACTOR x seed spread, floor)``. The seed spread
#: is the pooled within-engine standard deviation over seeds (ddof=1): how much the result moves
#: when only the training seed changes. It is an effect-size rule (does changing the engine
#: matter more than changing the seed?), not a significance test, so it does not get stricter as
#: seeds are added. The floors are the smallest differences that matter; they decide for methods
#: whose seed spread is (near) zero, e.g. oracle and still, which need no training.
VERDICT_SEED_FACTOR = 2.0
VERDICT_FLOORS = {"error_cm": 0.5, "success_rate": 5.0}
#: Seeds a method needs on an engine to estimate its seed spread (seed-free methods,
#: ``METHODS[name].seed_free``, need 1: their seed spread is 0 by construction). An engine with
#: fewer is left out of the verdict (and named), which is then made over the others if enough remain.
VERDICT_MIN_SEEDS_TRAINED = 2
#: Engines with results a verdict needs.
VERDICT_MIN_ENGINES = 2


def criterion_sentence() -> str:
    """The criterion of :func:`verdicts` in words, from the ``VERDICT_*`` constants."""
    seed_free = ", ".join(name for name, method in METHODS.items() if method.seed_free)
    return (
        f"Criterion: a method's result holds across engines when, for the final error and for the success rate, "
        f"the spread between engines (max - min of the engines' means over seeds) is at most "
        f"max({VERDICT_SEED_FACTOR:g} x the seed spread, floor); the seed spread is the pooled within-engine "
        f"standard deviation over seeds (ddof=1), the floors are {VERDICT_FLOORS['error_cm']:g} cm of error and "
        f"{VERDICT_FLOORS['success_rate']:g} percentage points of success. Otherwise it differs. "
        f"An engine where a method has fewer than {VERDICT_MIN_SEEDS_TRAINED} seeds ({seed_free}: no training, "
        f"no randomness, 1 seed is enough) is left out, and the reason names it. "
        f"n/a: fewer than {VERDICT_MIN_ENGINES} engines left, or engines evaluated on different numbers of episodes."
    )


# -- Table 1 -----------------------------------------------------------------------------------

def finished(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs with metrics (state ``done``): the only ones averaged."""
    return runs[runs["state"] == "done"]


def check_single_preset(frame: pd.DataFrame) -> None:
    presets = sorted({str(p) for p in frame["preset"].dropna().unique()})
    if len(presets) > 1:
        raise ValueError(f"runs of several presets ({', '.join(presets)}) are never averaged together; pick one preset")


def bootstrap_interval(values) -> tuple[float, float] | None:
    """95 % bootstrap interval of the mean (scipy, BCa, fixed rng seed); None below 3 values.

    Identical values give the degenerate interval (v, v) (BCa is undefined there).
    """
    values = np.asarray(values, dtype=np.float64)
    if len(values) < BOOTSTRAP_MIN_SEEDS:
        return None
    if np.all(values == values[0]):
        return float(values[0]), float(values[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.bootstrap((values,), np.mean, n_resamples=BOOTSTRAP_RESAMPLES,
                                 confidence_level=BOOTSTRAP_CONFIDENCE, method="BCa",
                                 rng=np.random.default_rng(BOOTSTRAP_RNG_SEED))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def summarise_families(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (backend, task, method, instruction family) over the finished runs: mean and
    sample std over seeds of the family's error (cm) and success (%) (collect_runs' ``<family>:``
    columns). A method that beats Still overall by solving only the ARM instructions shows it here."""
    check_single_preset(runs)
    rows = []
    for (backend, task, method), group in finished(runs).groupby(["backend", "task", "method"], sort=True):
        for family in FAMILIES:
            errors = group[f"{family}:error_cm"].dropna().to_numpy(dtype=np.float64)
            if not len(errors):
                continue
            successes = group[f"{family}:success_rate"].dropna().to_numpy(dtype=np.float64)
            rows.append({"backend": backend, "task": task, "method": method, "family": family, "n": len(errors),
                         "error_cm_mean": float(errors.mean()), "error_cm_std": _seed_std(errors),
                         "success_rate_mean": float(successes.mean()), "success_rate_std": _seed_std(successes)})
    columns = ["backend", "task", "method", "family", "n", "error_cm_mean", "error_cm_std", "success_rate_mean",
               "success_rate_std"]
    return pd.DataFrame(rows, columns=columns)


def _seed_std(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (backend, task, method) over the finished runs of ``runs`` (collect_runs).

    Columns: backend, task, method, preset, seeds (sorted list), n, episodes (sorted list of the
    evaluation episode counts), and per metric (error_cm, success_rate) ``<metric>_mean``,
    ``<metric>_std`` (sample std over seeds, ddof=1; 0.0 for a single seed) and ``<metric>_ci``
    (95 % bootstrap interval of the mean, a (low, high) tuple, None below 3 seeds); then the
    means over seeds of total_wall_s, train_wall_s and env_steps. Failed and unfinished runs are
    left out (see :func:`grid_gaps`).
    """
    check_single_preset(runs)
    rows = []
    for (backend, task, method), group in finished(runs).groupby(["backend", "task", "method"], sort=True):
        row = {"backend": backend, "task": task, "method": method,
               "preset": group["preset"].iloc[0], "seeds": sorted(int(s) for s in group["seed"]), "n": len(group),
               "episodes": sorted({int(e) for e in group["episodes"].dropna()})}
        for metric in METRICS:
            values = group[metric].to_numpy(dtype=np.float64)
            row[f"{metric}_mean"] = float(values.mean())
            row[f"{metric}_std"] = _seed_std(values)
            row[f"{metric}_ci"] = bootstrap_interval(values)
        for column in ("total_wall_s", "train_wall_s", "env_steps"):
            row[f"{column}_mean"] = float(group[column].astype(float).mean())
        rows.append(row)
    columns = ["backend", "task", "method", "preset", "seeds", "n", "episodes"]
    columns += [f"{m}_{s}" for m in METRICS for s in ("mean", "std", "ci")]
    columns += ["total_wall_s_mean", "train_wall_s_mean", "env_steps_mean"]
    return pd.DataFrame(rows, columns=columns)


# -- cross-engine verdict ----------------------------------------------------------------------

def pooled_seed_std(group: pd.DataFrame, metric: str) -> float:
    """Pooled within-engine std over seeds: sqrt(sum (n_i - 1) s_i^2 / sum (n_i - 1)); 0 with no
    degrees of freedom (every engine with 1 seed, only allowed for seed-free methods)."""
    dof = (group["n"] - 1).clip(lower=0)
    if dof.sum() == 0:
        return 0.0
    return float(np.sqrt((dof * group[f"{metric}_std"] ** 2).sum() / dof.sum()))


def _enough_seeds(group: pd.DataFrame, method: str) -> tuple[pd.DataFrame, str]:
    """The engines where ``method`` has enough seeds for a seed spread, and the others as text
    ("robosuite (1 seed)"; empty when none is left out)."""
    if METHODS.get(method) and METHODS[method].seed_free:
        return group, ""
    few = group["n"] < VERDICT_MIN_SEEDS_TRAINED
    listed = ", ".join(f"{r.backend} ({r.n} seed{'s' if r.n != 1 else ''})" for r in group[few].itertuples())
    return group[~few], listed


def _not_applicable(group: pd.DataFrame, method: str, left_out: str = "") -> str | None:
    if len(group) < VERDICT_MIN_ENGINES:
        if left_out:
            return (f"a method whose result depends on the seed needs >= {VERDICT_MIN_SEEDS_TRAINED} seeds on an "
                    f"engine: too few on {left_out}")
        engines = ", ".join(group["backend"]) or "no engine"
        return f"results on {engines} only"
    if len({tuple(e) for e in group["episodes"]}) > 1:
        return "engines evaluated on different numbers of episodes"
    return None


VERDICT_COLUMNS = ["task", "method", "engines", "verdict"] + [
    f"{m}_{k}" for m in METRICS for k in ("engine_spread", "seed_spread", "threshold")] + ["reason"]


def verdicts(summary: pd.DataFrame) -> pd.DataFrame:
    """One row per (task, method) of ``summary``: verdict ("holds", "differs", "n/a"), the numbers
    it used per metric (``<metric>_engine_spread``, ``_seed_spread``, ``_threshold``; NaN for
    n/a) and the reason (which metric differs, or why n/a). See :data:`VERDICT_SEED_FACTOR`."""
    rows = []
    for (task, method), group in summary.groupby(["task", "method"], sort=True):
        row = {"task": task, "method": method,
               "engines": ", ".join(f"{r.backend} ({r.n})" for r in group.itertuples())}
        group, left_out = _enough_seeds(group, method)
        reason = _not_applicable(group, method, left_out)
        if reason is not None:
            rows.append({**row, "verdict": "n/a", "reason": reason})
            continue
        exceeded = []
        for metric in METRICS:
            engine_spread = float(group[f"{metric}_mean"].max() - group[f"{metric}_mean"].min())
            seed_spread = pooled_seed_std(group, metric)
            threshold = max(VERDICT_SEED_FACTOR * seed_spread, VERDICT_FLOORS[metric])
            row.update({f"{metric}_engine_spread": engine_spread, f"{metric}_seed_spread": seed_spread,
                        f"{metric}_threshold": threshold})
            if engine_spread > threshold:
                exceeded.append(metric)
        reasons = (["spread > threshold: " + ", ".join(exceeded)] if exceeded else []) + (
            [f"over {', '.join(group['backend'])}; left out: {left_out}"] if left_out else [])
        rows.append({**row, "verdict": "differs" if exceeded else "holds", "reason": "; ".join(reasons)})
    return pd.DataFrame(rows, columns=VERDICT_COLUMNS)


def _kendall(a: pd.Series, b: pd.Series) -> float:
    if len(a) < 2:
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # constant input: tau undefined, NaN
        return float(stats.kendalltau(a.to_numpy(), b.to_numpy()).statistic)


def rank_agreement(summary: pd.DataFrame) -> pd.DataFrame:
    """Kendall's tau (tau-b, scipy) of the methods' ordering between each pair of engines, per task
    and metric, over the methods both engines have: all of them (``tau_all``, ``n_all``) and the
    trained ones only (``tau_trained``, ``n_trained``; oracle and still order the same on any
    sane engine and lift tau). NaN when fewer than 2 common methods or tau is undefined (ties)."""
    rows = []
    engines = sorted(summary["backend"].unique())
    for task in sorted(summary["task"].unique()):
        per_task = summary[summary["task"] == task]
        for first, second in itertools.combinations(engines, 2):
            a = per_task[per_task["backend"] == first].set_index("method")
            b = per_task[per_task["backend"] == second].set_index("method")
            common = sorted(set(a.index) & set(b.index))
            trained = [m for m in common if not (m in METHODS and not METHODS[m].trains)]
            for metric in METRICS:
                column = f"{metric}_mean"
                rows.append({"task": task, "engines": f"{first} vs {second}", "metric": metric,
                             "tau_all": _kendall(a.loc[common, column], b.loc[common, column]), "n_all": len(common),
                             "tau_trained": _kendall(a.loc[trained, column], b.loc[trained, column]),
                             "n_trained": len(trained), "methods": ", ".join(common)})
    return pd.DataFrame(rows, columns=["task", "engines", "metric", "tau_all", "n_all", "tau_trained", "n_trained",
                                       "methods"])


# -- timings -------------------------------------------------------------------------------------

def timing_per_method(runs: pd.DataFrame) -> pd.DataFrame:
    """Per (task, method, backend), means over finished seeds: total wall-clock, training and
    evaluation (total - training) seconds."""
    done = finished(runs).assign(eval_wall_s=lambda f: f["total_wall_s"] - f["train_wall_s"])
    grouped = done.groupby(["task", "method", "backend"], sort=True)
    out = grouped[["total_wall_s", "train_wall_s", "eval_wall_s"]].mean()
    out["n"] = grouped.size()
    return out.reset_index()


def timing_per_phase(phases: pd.DataFrame) -> pd.DataFrame:
    """Per (task, method, phase), the phase's wall-clock seconds (mean over seeds), engines as
    columns (NaN where an engine has no such run). ``phases`` is collect_phase_timings'."""
    if phases.empty:
        return pd.DataFrame(columns=["task", "method", "phase"])
    # the runs' phase order (timings.json), evaluation last
    order = {phase: i for i, phase in enumerate(p for p in dict.fromkeys(phases["phase"]) if p != "evaluate")}
    order["evaluate"] = len(order)
    table = phases.pivot_table(index=["task", "method", "phase"], columns="backend", values="wall_s", aggfunc="mean")
    table = table.reset_index()
    table["_order"] = table["phase"].map(order)
    table = table.sort_values(["task", "method", "_order"]).drop(columns="_order")
    table.columns.name = None
    return table.reset_index(drop=True)


# -- transfer ------------------------------------------------------------------------------------

TRANSFER_COLUMNS = ["task", "method", "trained_on", "evaluated_on", "source", "n", "seeds", "error_cm",
                    "success_rate"]


def transfer_matrix(summary: pd.DataFrame, transfers: pd.DataFrame) -> pd.DataFrame:
    """Long form of the train-on-A / evaluate-on-B matrices: one row per (task, method,
    trained_on, evaluated_on) with means over seeds. The diagonal (source "run") is the ordinary
    runs of ``summary``; off-diagonal cells (source "transfer") come from ``transfers``
    (collect_transfers). Only (task, method) pairs with at least one transfer are included."""
    rows = []
    off_diagonal = transfers[transfers["trained_on"] != transfers["evaluated_on"]]
    for (task, method, source, target), group in off_diagonal.groupby(
            ["task", "method", "trained_on", "evaluated_on"], sort=True):
        rows.append({"task": task, "method": method, "trained_on": source, "evaluated_on": target,
                     "source": "transfer", "n": len(group), "seeds": sorted(int(s) for s in group["seed"]),
                     "error_cm": float(group["error_cm"].mean()), "success_rate": float(group["success_rate"].mean())})
    with_transfers = {(r["task"], r["method"]) for r in rows}
    for r in summary.itertuples():
        if (r.task, r.method) in with_transfers:
            rows.append({"task": r.task, "method": r.method, "trained_on": r.backend, "evaluated_on": r.backend,
                         "source": "run", "n": r.n, "seeds": r.seeds, "error_cm": r.error_cm_mean,
                         "success_rate": r.success_rate_mean})
    frame = pd.DataFrame(rows, columns=TRANSFER_COLUMNS)
    return frame.sort_values(["task", "method", "trained_on", "evaluated_on"]).reset_index(drop=True)


# -- what the tables were made from -----------------------------------------------------------

def _seed_list(seeds) -> str:
    return ",".join(str(s) for s in sorted(seeds)) or "none"


def grid_gaps(runs: pd.DataFrame, task_order=("single", "multi")) -> list[str]:
    """Lines naming what is missing from the grid (tasks x engines x methods present), with its
    failed and unfinished runs and their error. A method's expected seeds are all the seeds it has
    anywhere (any task, any engine), so one seed missing on one engine shows, e.g.
    ``gt-flat single pybullet: missing seed 2 (finished: 0,1); seed2 failed: RuntimeError ...``.

    A method split by configuration on a task (``gt-hier@1a2b3c``, results.separate_configurations,
    which splits per task) is expected on that task under its split labels only: the bare name is
    not expected there, and a split label not on the other tasks, where the method has one
    configuration under its bare name. A split label whose fingerprint is not the one the
    method's registered configuration gives now (fingerprint.current_fingerprint) is a superseded
    configuration: it is not expected anywhere, and one line says where its runs are."""
    lines = []
    tasks = [t for t in task_order if t in set(runs["task"])] + sorted(set(runs["task"]) - set(task_order))
    engines = sorted(runs["backend"].unique())
    methods = order_methods(runs["method"])
    labels_on = {task: set(runs.loc[runs["task"] == task, "method"]) for task in tasks}
    split_on = {task: {base_method(m) for m in labels if CONFIGURATION_SEPARATOR in m}
                for task, labels in labels_on.items()}
    states = {"failed": "failed", "running": "unfinished (running or killed)", "new": "not started",
              "stopped": "stopped (resumable with --resume)", "outdated": "outdated"}
    superseded = _superseded_labels(runs)
    for (task, method), current in sorted(superseded.items(), key=lambda item: tasks.index(item[0][0])):
        kept = runs.loc[(runs["task"] == task) & (runs["method"] == method), "backend"]
        lines.append(f"{method} {task}: a superseded configuration (the current one is {current[:6]}), "
                     f"not expected; its runs are kept on {', '.join(sorted(kept.unique()))}")
    for task, engine in itertools.product(tasks, engines):
        cell_runs = runs[(runs["task"] == task) & (runs["backend"] == engine)]
        if cell_runs.empty:
            lines.append(f"{task} {engine}: no runs")
            continue
        for method in methods:
            if (method not in labels_on[task] if CONFIGURATION_SEPARATOR in method else method in split_on[task]):
                continue
            if (task, method) in superseded:
                continue
            expected = set(runs.loc[runs["method"] == method, "seed"].astype(int))
            cell = cell_runs[cell_runs["method"] == method]
            have = set(finished(cell)["seed"].astype(int))
            if have == expected:
                continue
            missing = expected - have
            line = (f"{method} {task} {engine}: missing seed{'s' if len(missing) > 1 else ''} {_seed_list(missing)} "
                    f"({'finished: ' + _seed_list(have) if have else 'none finished'})")
            unfinished = cell[cell["state"] != "done"].sort_values("seed")
            errors = unfinished["error"].where(unfinished["error"].apply(isinstance, args=(str,)), "")
            # runs with the same state and error are named once (an outdated engine's seeds, say)
            for (state, error), group in unfinished.groupby([unfinished["state"], errors], sort=False):
                seeds = group["seed"].astype(int).tolist()
                label = f"seed{seeds[0]}" if len(seeds) == 1 else f"seeds {_seed_list(seeds)}"
                line += f"; {label} {states.get(state, state)}{': ' + error if error else ''}"
            lines.append(line)
    return lines


def _superseded_labels(runs: pd.DataFrame) -> dict[tuple[str, str], str]:
    """(task, split label) -> the current fingerprint, for each split label whose runs' fingerprint
    is not the one its method's registered configuration gives now on that task and preset."""
    if not {"fingerprint", "preset"} <= set(runs.columns):
        return {}
    out = {}
    split = runs[runs["method"].astype(str).str.contains(CONFIGURATION_SEPARATOR, regex=False)]
    for (task, label), group in split.groupby(["task", "method"], sort=True):
        prints, presets = group["fingerprint"].dropna().unique(), group["preset"].dropna().unique()
        if len(prints) != 1 or len(presets) != 1:
            continue
        current = current_fingerprint(base_method(label), task, presets[0])
        if current is not None and current != prints[0]:
            out[task, label] = current
    return out


def budgets(runs: pd.DataFrame) -> dict[str, str]:
    """Per method, the training env steps the finished runs actually used (from timings.json):
    one number, or "min-max" when the runs differ."""
    out = {}
    done = finished(runs)
    for method in order_methods(done["method"]):
        steps = done.loc[done["method"] == method, "env_steps"].astype(int)
        low, high = int(steps.min()), int(steps.max())
        out[method] = f"{low:,}" if low == high else f"{low:,}-{high:,}"
    return out
