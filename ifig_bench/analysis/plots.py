"""Figures across engines from a runs directory (``python -m ifig_bench plot``).

Three figures per task, each with one panel, bar or row per engine, from the runs of one preset:

* ``learning_curves_<task>.png``: the paper's Figure 5 -- the cumulative distance to goals of
  each training episode (= -episode return: the task reward is minus the summed object-goal
  distance in metres, every env step) against the training steps of the top-level policy.
  Hierarchical methods count their decisions (GT Hier.'s high level, IFIG's meta-controller: 10
  per episode, 25 env steps each); flat methods count env steps divided by 10, as the paper
  does, so that they share the axis. Each seed's curve is smoothed by a rolling mean over
  episodes, put on a common grid, and the seeds' mean is drawn with +- std shaded.
* ``table1_bars_<task>.png``: the paper's Table 1 as grouped bars, one bar per engine: final
  error (cm) and success (%) of finished runs on the fixed evaluation set, std over seeds.
* ``imagined_goals_<task>.png``: each engine's IFIG imagined-goal picture (paper Figure 6) of
  its lowest seed, one row per engine (for every method whose registry record names a
  ``picture``: ``<picture>_<task>.png``).

Order, labels, colours and learning-curve files come from the method registry
(ifig_bench/methods/__init__.py).

The data functions (loading, smoothing, grids, summaries) are separate from the drawing and
use no matplotlib. Runs are listed by :func:`ifig_bench.analysis.results.collect_runs` only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from backends.registry import available_backends  # noqa: E402
from ifig_bench.analysis.results import (  # noqa: E402
    OUTDATED,
    base_method,
    collect_existing_runs,
    read_curve,
    separate_configurations,
)
from ifig_bench.experiment.presets import PRESETS  # noqa: E402
from ifig_bench.experiment.run_dir import FIGURES_DIR  # noqa: E402
from ifig_bench.files import atomic_write_via  # noqa: E402
from ifig_bench.methods import FLAT_STEP_DIVISOR, METHODS, order_methods  # noqa: E402
from ifig_bench.methods import label as method_label  # noqa: E402

#: Episodes in the rolling mean applied to each seed's curve before averaging seeds.
SMOOTHING_WINDOW = 10
#: Points of the common x grid the seeds' curves are interpolated onto.
GRID_POINTS = 200
ENGINE_COLOURS = {"mujoco": "tab:blue", "pybullet": "tab:orange", "robosuite": "tab:green"}


CURVE_CAPTION = (f"y: cumulative distance to goals over a training episode (= -episode return; metres summed over its "
                 f"env steps, at most 250). x: GT Hier. and IFIG: high-level decisions (25 env steps each); "
                 f"flat methods: "
                 f"env steps / {FLAT_STEP_DIVISOR} (paper Figure 5).\nEach seed: rolling mean over {SMOOTHING_WINDOW} "
                 f"episodes, interpolated onto {GRID_POINTS} points spanning the steps every seed reached; line = mean "
                 f"over seeds, band = +- std (ddof 1; none for 1 seed).")


# -- data --------------------------------------------------------------------------------------


def method_order(methods) -> list[str]:
    """The paper's Table 1 order (the registry's), then any other method by name."""
    return order_methods(methods)


def engine_order(backends) -> list[str]:
    present = set(backends)
    return [b for b in available_backends() if b in present] + sorted(present - set(available_backends()))


def learning_curve(run_path, method: str) -> pd.DataFrame:
    """One row per training episode of the run's top-level policy: ``x`` (Figure 5's training
    steps) and ``cumulative_distance`` (-episode_return, m); empty when nothing was logged."""
    source = METHODS[base_method(method)].curve
    raw = read_curve(run_path, source.name)
    if raw.empty:
        return pd.DataFrame({"x": [], "cumulative_distance": []})
    curve = pd.DataFrame({"x": raw[source.x_column].astype(float) / source.x_divisor,
                          "cumulative_distance": -raw["episode_return"].astype(float)})
    return curve.sort_values("x", kind="stable").reset_index(drop=True)


def smooth(values, window: int = SMOOTHING_WINDOW) -> np.ndarray:
    """Trailing rolling mean over ``window`` episodes (shorter at the start)."""
    return pd.Series(values, dtype=float).rolling(window, min_periods=1).mean().to_numpy()


def mean_std_across_seeds(curves: list[pd.DataFrame], window: int = SMOOTHING_WINDOW,
                          points: int = GRID_POINTS) -> pd.DataFrame:
    """Mean and std (ddof 1, as the tables; 0 for one seed) across seeds of smoothed curves (``learning_curve`` frames).

    Each curve is smoothed, then linearly interpolated onto ``points`` x values spanning the
    range every seed covers (so no seed is extrapolated); columns x, mean, std. Empty when the
    seeds' ranges do not overlap.
    """
    curves = [c for c in curves if not c.empty]
    if not curves:
        return pd.DataFrame({"x": [], "mean": [], "std": []})
    start = max(c["x"].iloc[0] for c in curves)
    end = min(c["x"].iloc[-1] for c in curves)
    if start > end:
        return pd.DataFrame({"x": [], "mean": [], "std": []})
    grid = np.linspace(start, end, points if end > start else 1)
    values = np.stack([np.interp(grid, c["x"].to_numpy(), smooth(c["cumulative_distance"], window)) for c in curves])
    std = values.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros_like(grid)
    return pd.DataFrame({"x": grid, "mean": values.mean(axis=0), "std": std})


@dataclass
class MethodCurve:
    """One method's Figure 5 line on one engine."""

    backend: str
    method: str
    seeds: list[int]
    #: seeds whose run has not finished (its curve ends early)
    unfinished_seeds: list[int]
    summary: pd.DataFrame

    @property
    def label(self) -> str:
        text = f"{method_label(self.method)} ({len(self.seeds)} seed{'s' * (len(self.seeds) > 1)})"
        return text + (", unfinished" if self.unfinished_seeds else "")


def gather_learning_curves(task_runs: pd.DataFrame) -> tuple[list[MethodCurve], list[str]]:
    """Figure 5's lines for one task's runs (a ``collect_runs`` frame): every run of a trained
    method that has logged episodes, finished or not (unfinished ones are noted), grouped by
    (engine, method). Returns the lines and notes on what was left out or cut short."""
    lines, notes = [], []
    trained = task_runs[
        task_runs["method"].map(base_method).isin([m.name for m in METHODS.values() if m.curve is not None])
    ]
    for (backend, method), group in trained.groupby(["backend", "method"]):
        curves, seeds, unfinished = [], [], []
        for run in group.sort_values("seed").itertuples():
            if run.state == OUTDATED:  # made by an older engine realisation: never drawn with today's
                notes.append(f"{run.task}/{backend}/{method}/seed{run.seed}: outdated, not drawn ({run.error})")
                continue
            curve = learning_curve(run.path, method)
            if curve.empty:
                notes.append(
                    f"{run.task}/{backend}/{method}/seed{run.seed}: no learning curve logged yet ({run.state})"
                )
                continue
            curves.append(curve)
            seeds.append(int(run.seed))
            if run.state != "done":
                unfinished.append(int(run.seed))
                notes.append(f"{run.task}/{backend}/{method}/seed{run.seed}: {run.state}, plotted up to "
                             f"x = {curve['x'].iloc[-1]:g} ({len(curve)} episodes)")
        if not curves:
            continue
        summary = mean_std_across_seeds(curves)
        if summary.empty:
            notes.append(f"{task_runs['task'].iloc[0]}/{backend}/{method}: the seeds' curves do not overlap; not drawn")
            continue
        if len(curves) > 1 and any(c["x"].iloc[-1] > summary["x"].iloc[-1] for c in curves):
            notes.append(f"{task_runs['task'].iloc[0]}/{backend}/{method}: cut at x = {summary['x'].iloc[-1]:g}, "
                         f"where its shortest seed ends")
        lines.append(MethodCurve(backend, method, seeds, unfinished, summary))
    return lines, notes


def table1_summary(task_runs: pd.DataFrame) -> pd.DataFrame:
    """Per (engine, method), over finished runs: seeds, mean and std of the final error (cm) and
    the success rate (%), from :func:`ifig_bench.analysis.cross_engine.summarise` (the tables' numbers:
    sample std over seeds, ddof 1)."""
    from ifig_bench.analysis.cross_engine import summarise

    columns = ["backend", "method", "seeds", "error_cm_mean", "error_cm_std", "success_rate_mean", "success_rate_std"]
    summary = summarise(task_runs)
    if summary.empty:
        return pd.DataFrame(columns=columns)
    return summary.assign(seeds=summary["n"])[columns]


def run_pictures(task_runs: pd.DataFrame, method: str) -> dict[str, tuple[int, Path]]:
    """Per engine, the run of ``method`` of lowest seed that has its picture (the record's
    ``picture`` in figures/): (seed, path)."""
    pictures = {}
    name = METHODS[method].picture
    runs = task_runs[task_runs["method"] == method].sort_values("seed")
    for run in runs.itertuples():
        path = Path(run.path) / FIGURES_DIR / name
        if run.backend not in pictures and path.exists():
            pictures[run.backend] = (int(run.seed), path)
    return pictures


def expected_seeds(runs: pd.DataFrame, preset: str | None) -> list[int]:
    """Seeds 0..N-1, N the preset's default seed count or one past the highest seed found."""
    highest = int(runs["seed"].max()) if not runs.empty else -1
    default = PRESETS[preset].seeds if preset in PRESETS else 0
    return list(range(max(default, highest + 1)))


def missing_runs(task_runs: pd.DataFrame, task: str, seeds: list[int], backends=None) -> list[str]:
    """One line per engine saying which (method, seed) runs are absent or unfinished, e.g.
    ``single/pybullet: no gt-flat seed0, ifig seed0; unfinished: pixel-flat seed0 (running)``."""
    lines = []
    for backend in engine_order(list(backends or available_backends()) + list(task_runs["backend"])):
        on_engine = task_runs[task_runs["backend"] == backend]
        if on_engine.empty:
            lines.append(f"{task}/{backend}: no runs")
            continue
        absent, unfinished = [], []
        for method in method_order(list(METHODS) + list(on_engine["method"])):
            runs = on_engine[on_engine["method"] == method]
            absent += [f"{method} seed{s}" for s in seeds if s not in set(runs["seed"])]
            unfinished += [f"{method} seed{r.seed} ({r.state})" for r in runs.itertuples() if r.state != "done"]
        parts = (([f"no {', '.join(absent)}"] if absent else [])
                 + ([f"unfinished: {', '.join(unfinished)}"] if unfinished else []))
        if parts:
            lines.append(f"{task}/{backend}: " + "; ".join(parts))
    return lines


def select_preset(runs: pd.DataFrame, runs_dir, preset: str | None) -> tuple[pd.DataFrame, str | None]:
    """The runs of one preset: ``preset`` if given, else the only one present. Figures never
    mix presets (their budgets differ by orders of magnitude), so several without a choice is
    an error that lists them."""
    found = sorted({str(p) for p in runs["preset"]})
    if preset is None:
        if len(found) > 1:
            raise ValueError(f"{runs_dir} holds runs of several presets ({', '.join(found)}); "
                             f"choose one with --preset (figures never mix presets)")
        return runs, (found[0] if found else None)
    chosen = runs[runs["preset"] == preset]
    if chosen.empty:
        raise ValueError(f"no runs of preset {preset!r} in {runs_dir}; presets there: {', '.join(found)}")
    return chosen, preset


# -- drawing -----------------------------------------------------------------------------------


def _save(fig, path: Path) -> Path:
    atomic_write_via(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)
    return path


def draw_learning_curves(lines: list[MethodCurve], engines: list[str], title: str, path: Path) -> Path:
    """Figure 5: one panel per engine, one line (mean, +- std band over seeds) per method."""
    fig, axes = plt.subplots(1, len(engines), figsize=(4.8 * len(engines), 4.4), sharey=True, squeeze=False)
    for ax, engine in zip(axes[0], engines):
        on_engine = {line.method: line for line in lines if line.backend == engine}
        for method in method_order(on_engine):
            line = on_engine[method]
            colour = METHODS[base_method(method)].colour if base_method(method) in METHODS else None
            ax.plot(line.summary["x"], line.summary["mean"], color=colour, label=line.label,
                    linestyle="--" if line.unfinished_seeds else "-")
            if len(line.seeds) > 1:
                ax.fill_between(line.summary["x"], line.summary["mean"] - line.summary["std"],
                                line.summary["mean"] + line.summary["std"], color=colour, alpha=0.2, linewidth=0)
        if on_engine:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no learning curves", transform=ax.transAxes, ha="center", va="center", color="gray")
        ax.set_title(engine)
        ax.set_xlabel(f"training steps (decisions; flat: env steps / {FLAT_STEP_DIVISOR})")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("cumulative distance to goals per episode (m)")
    fig.suptitle(title)
    fig.text(0.01, 0.01, CURVE_CAPTION, fontsize=6.5, va="bottom", wrap=True)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    return _save(fig, path)


def _seed_counts(summary: pd.DataFrame, engine: str) -> str:
    counts = sorted(set(summary.loc[summary["backend"] == engine, "seeds"]))
    if not counts:
        return "no runs"
    text = "/".join(map(str, counts))
    return f"{text} seed{'s' * (counts != [1])}"


def draw_table1_bars(summary: pd.DataFrame, methods: list[str], engines: list[str], title: str, path: Path) -> Path:
    """Table 1 as grouped bars: ``methods`` on x, one bar per engine, each labelled with its
    value; error (cm) and success (%) panels. A missing (engine, method) is labelled n/a, so it
    is not mistaken for a zero."""
    positions = np.arange(len(methods))
    width = 0.8 / max(len(engines), 1)
    fig, axes = plt.subplots(1, 2, figsize=(max(9.0, 1.1 * len(methods) * 2 + 1), 4.2))
    panels = [("error_cm", "final error (cm), lower is better"), ("success_rate", "success (%), higher is better")]
    for ax, (column, label) in zip(axes, panels):
        for k, engine in enumerate(engines):
            rows = summary[summary["backend"] == engine].set_index("method").reindex(methods)
            means = rows[f"{column}_mean"]
            spread = rows[f"{column}_std"].where(rows["seeds"] > 1)  # no error bar from a single seed
            bars = ax.bar(positions + (k - (len(engines) - 1) / 2) * width, means.fillna(0), width, yerr=spread,
                          capsize=2, color=ENGINE_COLOURS.get(engine),
                          label=f"{engine} ({_seed_counts(summary, engine)})")
            ax.bar_label(bars, labels=["n/a" if np.isnan(v) else f"{v:.1f}" for v in means], fontsize=6, padding=1)
        ax.set_xticks(positions, [method_label(m) for m in methods], fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.margins(y=0.1)
    axes[1].set_ylim(0, 108)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.text(0.01, 0.01, "finished runs on the fixed evaluation set; bar = mean over seeds, "
             "error bar = std over seeds (ddof 1; none for 1 seed); n/a = no finished run", fontsize=7, va="bottom")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, path)


def draw_run_pictures(pictures: dict[str, tuple[int, Path]], engines: list[str], method: str, title: str,
                      path: Path) -> Path:
    """Each engine's picture of ``method`` (IFIG's imagined goals), one row per engine, titled by the engine."""
    shown = [e for e in engines if e in pictures]
    images = {e: mpimg.imread(pictures[e][1]) for e in shown}
    width = 13.0
    heights = [width * images[e].shape[0] / images[e].shape[1] + 0.4 for e in shown]
    fig, axes = plt.subplots(len(shown), 1, figsize=(width, sum(heights) + 0.3), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    for ax, engine in zip(axes[:, 0], shown):
        ax.imshow(images[engine])
        ax.set_axis_off()
        ax.set_title(f"{engine} ({method_label(method)} seed {pictures[engine][0]})", fontsize=11)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


# -- everything --------------------------------------------------------------------------------


@dataclass
class PlotReport:
    written: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def plot_runs(runs_dir, output, preset: str | None = None, tasks=("single", "multi")) -> PlotReport:
    """Write the three figures of each task in ``tasks`` from the runs of one preset into
    ``output``; the report lists the files written and what was missing or skipped."""
    runs_dir = Path(runs_dir)
    runs = collect_existing_runs(runs_dir)
    runs, preset = select_preset(runs, runs_dir, preset)
    runs, configuration_notes = separate_configurations(runs)
    output = Path(output)
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the output folder {str(output)!r} ({exc.strerror or exc})") from None
    engines = engine_order(runs["backend"])
    seeds = expected_seeds(runs, preset)
    report = PlotReport(notes=list(configuration_notes))
    for task in tasks:
        task_runs = runs[runs["task"] == task]
        if task_runs.empty:
            report.notes.append(f"{task}: no runs of preset {preset}; no figures")
            continue
        report.notes += missing_runs(task_runs, task, seeds)
        suffix = f"{task} task, preset {preset}"
        lines, notes = gather_learning_curves(task_runs)
        report.notes += notes
        report.written.append(draw_learning_curves(lines, engines, f"Learning curves (paper Figure 5), {suffix}",
                                                   output / f"learning_curves_{task}.png"))
        report.written.append(draw_table1_bars(table1_summary(task_runs), method_order(task_runs["method"]), engines,
                                               f"Table 1 across engines, {suffix}",
                                               output / f"table1_bars_{task}.png"))
        for method in [m for m in METHODS.values() if m.picture]:
            name = f"{Path(method.picture).stem}_{task}.png"
            pictures = run_pictures(task_runs, method.name)
            if pictures:
                report.written.append(draw_run_pictures(pictures, engines, method.name,
                                                        f"{method.label} {method.picture_caption} per engine, {suffix}",
                                                        output / name))
                report.notes += [f"{task}/{e}: no {method.label} {method.picture_caption} picture"
                                 for e in engine_order(task_runs["backend"]) if e not in pictures]
            else:
                report.notes.append(
                    f"{task}: no {method.label} run has {FIGURES_DIR}/{method.picture}; {name} not written"
                )
    return report
