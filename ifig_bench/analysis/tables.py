"""The tables of ``run`` and ``table``, from run directories only (via :mod:`ifig_bench.analysis.results`),
with the numbers of :mod:`ifig_bench.analysis.cross_engine`.

- :func:`table_1`: the paper's Table 1 for one backend as a rich Table (``run`` prints it).
- :func:`build_report`: everything ``table`` prints (Table 1 per engine, timings, the
  cross-engine verdict, rank agreement, transfer matrices), as a :class:`Report` of sections;
  :func:`render` writes it as markdown, csv or LaTeX.

Each :class:`Section` keeps two frames: ``display`` (formatted cells, "12.39 +- 0.05 [12.3,
12.5]", for people: md and latex) and ``data`` (plain numbers, for machines: csv).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from rich.table import Table

from ifig_bench.analysis import cross_engine
from ifig_bench.analysis.results import (
    collect_controller_evaluations,
    collect_existing_runs,
    collect_image_agreement,
    collect_phase_timings,
    collect_runs,
    collect_sweeps,
    collect_transfers,
    separate_configurations,
)
from ifig_bench.methods import METHODS
from tasks.instructions import FAMILIES

#: Row order: the registry's (the paper's models first, then the reference rows).
ROW_ORDER = tuple(METHODS)
#: Column order of the tasks.
TASK_ORDER = ("single", "multi")
#: Output formats of :func:`render`.
FORMATS = ("md", "csv", "latex")


#: A run's states (ifig_bench.analysis.results.collect_runs), in the order the header counts them.
RUN_STATES = ("done", "failed", "stopped", "running", "new", "outdated")


def _ordered(names, order=ROW_ORDER) -> list[str]:
    names = list(dict.fromkeys(names))
    return [n for n in order if n in names] + sorted(n for n in names if n not in order)


# -- cells -------------------------------------------------------------------------------------

def _number(value: float, metric: str) -> str:
    return f"{value:.2f}" if metric == "error_cm" else f"{value:.1f}"


def metric_cell(row, metric: str) -> str:
    """"mean", "+- std" when more than one seed, "[CI]" when there is one; "-" without a row."""
    if row is None:
        return "-"
    text = _number(row[f"{metric}_mean"], metric)
    if row["n"] > 1:
        text += f" +- {row[f'{metric}_std']:.2f}"
    interval = row[f"{metric}_ci"]
    if interval is not None:
        text += f" [{_number(interval[0], metric)}, {_number(interval[1], metric)}]"
    return text


def _duration(seconds: float) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "-"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def _float(value, digits: int = 2) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


# -- Table 1 -----------------------------------------------------------------------------------

TABLE_1_CAPTION = ("mean over seeds, +- sample std (ddof=1) when more than one seed, "
                   "[95 % bootstrap interval of the mean (scipy, BCa)] when at least 3 seeds")


def _summary_row(summary: pd.DataFrame, backend: str, task: str, method: str):
    match = summary[(summary["backend"] == backend) & (summary["task"] == task) & (summary["method"] == method)]
    return None if match.empty else match.iloc[0]


def table_1_frame(summary: pd.DataFrame, backend: str) -> pd.DataFrame:
    """The paper's Table 1 shape for ``backend``: one row per method, error and success per task."""
    per_engine = summary[summary["backend"] == backend]
    rows = []
    for method in _ordered(per_engine["method"]):
        row = {"model": method}
        seeds = set()
        for task in TASK_ORDER:
            cell = _summary_row(per_engine, backend, task, method)
            if cell is not None:
                seeds.add(int(cell["n"]))
            row[f"{task}: error cm"] = metric_cell(cell, "error_cm")
            row[f"{task}: success %"] = metric_cell(cell, "success_rate")
        row["seeds"] = "/".join(map(str, sorted(seeds)))
        rows.append(row)
    return pd.DataFrame(rows)


def table_1(runs_dir, backend: str, methods=None, preset: str | None = None) -> Table | None:
    """A rich Table in the paper's Table 1 shape for ``backend`` (None when there are no results)."""
    runs, _ = separate_configurations(collect_runs(runs_dir, preset))
    runs = runs[runs["backend"] == backend]
    if methods is not None:
        runs = runs[runs["method"].isin(list(methods))]
    summary = cross_engine.summarise(runs)
    if summary.empty:
        return None
    episodes = sorted({e for listed in summary["episodes"] for e in listed})
    caption = f"{TABLE_1_CAPTION}; {', '.join(map(str, episodes))} evaluation episodes"
    if episodes and max(episodes) < 100:
        caption += " (a subset of the 100 fixed ones: not comparable to the paper)"
    table = Table(title=f"Table 1 on {backend}" + (f" (preset {preset})" if preset else ""), caption=caption)
    frame = table_1_frame(summary, backend)
    for column in frame.columns:
        table.add_column(column, justify="left" if column == "model" else "right")
    for values in frame.itertuples(index=False):
        table.add_row(*map(str, values))
    return table


# -- the report of ``table`` -------------------------------------------------------------------

@dataclass
class Section:
    title: str
    display: pd.DataFrame
    data: pd.DataFrame
    note: str = ""


@dataclass
class Report:
    header: list[str]
    sections: list[Section] = field(default_factory=list)


def _csv_ready(frame: pd.DataFrame) -> pd.DataFrame:
    """Lists become "0;1;2", (low, high) intervals become two columns."""
    out = frame.copy()
    for column in list(out.columns):
        if column.endswith("_ci"):
            position = out.columns.get_loc(column)
            low = out[column].map(lambda ci: ci[0] if ci is not None else float("nan"))
            high = out[column].map(lambda ci: ci[1] if ci is not None else float("nan"))
            out = out.drop(columns=column)
            out.insert(position, f"{column}_high", high)
            out.insert(position, f"{column}_low", low)
        elif out[column].map(lambda v: isinstance(v, (list, tuple, dict))).any():
            out[column] = out[column].map(
                lambda v: ";".join(f"{k}={x}" for k, x in v.items()) if isinstance(v, dict)
                else ";".join(map(str, v)) if isinstance(v, (list, tuple)) else v)
    return out


def _table_1_sections(summary: pd.DataFrame) -> list[Section]:
    sections = []
    for backend in sorted(summary["backend"].unique()):
        data = summary[summary["backend"] == backend]
        episodes = sorted({e for listed in data["episodes"] for e in listed})
        note = f"{TABLE_1_CAPTION}; {', '.join(map(str, episodes))} evaluation episodes."
        sections.append(Section(f"Table 1 on {backend}", table_1_frame(summary, backend), data, note))
    return sections


def _family_section(families: pd.DataFrame) -> Section:
    """Error and success per instruction family, engines side by side: what each method learnt."""
    rows = []
    engines = sorted(families["backend"].unique())
    for task in _ordered(families["task"], TASK_ORDER):
        for method in _ordered(families.loc[families["task"] == task, "method"]):
            for family in FAMILIES:
                chosen = families[(families["task"] == task) & (families["method"] == method)
                                  & (families["family"] == family)]
                if chosen.empty:
                    continue
                row = {"task": task, "method": method, "family": family}
                for engine in engines:
                    match = chosen[chosen["backend"] == engine]
                    if match.empty:
                        row[engine] = "-"
                        continue
                    m = match.iloc[0]
                    spread = (f" +- {m.error_cm_std:.2f}", f" +- {m.success_rate_std:.1f}") if m.n > 1 else ("", "")
                    row[engine] = f"{m.error_cm_mean:.2f}{spread[0]} cm / {m.success_rate_mean:.1f}{spread[1]} %"
                rows.append(row)
    return Section("Per instruction family (error / success, mean +- std over seeds)", pd.DataFrame(rows), families,
                   "arm: ARM <dir> SELF; puck-self: a puck moved relative to its own start; puck-relative: a puck "
                   "placed relative to another object. Every other puck is scored too (its goal: stay).")


def _controller_section(controllers: pd.DataFrame) -> Section | None:
    """The hierarchical methods' controllers alone on fixed goals, engines side by side: the final
    distance of the moved hand or puck to its goal (mean +- std over seeds), from where it started."""
    if controllers.empty:
        return None
    rows = []
    engines = sorted(controllers["backend"].unique())
    for task in _ordered(controllers["task"], TASK_ORDER):
        for method in _ordered(controllers.loc[controllers["task"] == task, "method"]):
            chosen = controllers[(controllers["task"] == task) & (controllers["method"] == method)]
            for kind in sorted(chosen["kind"].unique()):
                row = {"task": task, "method": method, "goal moves": kind}
                for engine in engines:
                    match = chosen[(chosen["kind"] == kind) & (chosen["backend"] == engine)]
                    if match.empty:
                        row[engine] = "-"
                        continue
                    final = match["final_distance_cm"].astype(float)
                    spread = f" +- {final.std(ddof=1):.2f}" if len(final) > 1 else ""
                    start = match["start_distance_cm"].astype(float).mean()
                    seeds = f"{len(final)} seed" + ("s" if len(final) > 1 else "")
                    row[engine] = (f"{final.mean():.2f}{spread} cm from {start:.2f}"
                                   f" ({seeds}, {int(match['goals'].iloc[0])} goals)")
                rows.append(row)
    return Section("Controllers alone on fixed goals (final distance of the moved object to its goal)",
                   pd.DataFrame(rows), controllers,
                   "GT Hier's controller on state goals (gt_hier.controller_goal_set), IFIG's on the pictures of "
                   "those goals a valid layout can show (ifig.picture_goal_set: a moved puck's hand 8.5 cm behind "
                   "it, not 6): the same layouts, not exactly the same goals. One 25-step path per goal.")


def _timing_sections(runs: pd.DataFrame, phases: pd.DataFrame) -> list[Section]:
    per_method = cross_engine.timing_per_method(runs)
    engines = sorted(per_method["backend"].unique())
    rows = []
    for task in _ordered(per_method["task"], TASK_ORDER):
        for method in _ordered(per_method.loc[per_method["task"] == task, "method"]):
            row = {"task": task, "method": method}
            for engine in engines:
                match = per_method[(per_method["task"] == task) & (per_method["method"] == method)
                                   & (per_method["backend"] == engine)]
                if match.empty:
                    row[engine] = "-"
                else:
                    m = match.iloc[0]
                    row[engine] = (f"{_duration(m.total_wall_s)} (train {_duration(m.train_wall_s)}, "
                                   f"eval {_duration(m.eval_wall_s)})")
            rows.append(row)
    sections = [Section("Wall-clock per method (mean over seeds)", pd.DataFrame(rows), per_method,
                        "total = training + evaluation, mean over the finished seeds of each engine.")]
    per_phase = cross_engine.timing_per_phase(phases).sort_values(["task"], key=_task_method_key, kind="stable")
    display = per_phase.copy()
    for engine in [c for c in display.columns if c not in ("task", "method", "phase")]:
        display[engine] = display[engine].map(_duration)
    sections.append(Section("Wall-clock per phase (mean over seeds)", display, per_phase,
                            "phases from timings.json; evaluate is the evaluation on the fixed set."))
    return sections


def _verdict_section(summary: pd.DataFrame) -> Section:
    data = cross_engine.verdicts(summary)
    rows = []
    for v in data.itertuples():
        row = {"task": v.task, "method": v.method, "engines (seeds)": v.engines, "verdict": v.verdict}
        for metric, unit in (("error_cm", "cm"), ("success_rate", "pp")):
            row[f"{metric.split('_')[0]} {unit}: engines / seeds / threshold"] = " / ".join(
                _float(getattr(v, f"{metric}_{k}")) for k in ("engine_spread", "seed_spread", "threshold"))
        row["reason"] = v.reason
        rows.append(row)
    display = pd.DataFrame(rows).sort_values(["task", "method"], key=_task_method_key) if rows else pd.DataFrame(rows)
    return Section("Cross-engine verdict", display, data, cross_engine.criterion_sentence())


def _task_method_key(column: pd.Series) -> pd.Series:
    order = {name: i for i, name in enumerate(TASK_ORDER + ROW_ORDER)}
    return column.map(lambda v: order.get(v, len(order)))


def _rank_section(summary: pd.DataFrame) -> Section:
    data = cross_engine.rank_agreement(summary).sort_values(["task"], key=_task_method_key, kind="stable")
    display = pd.DataFrame({
        "task": data["task"], "engines": data["engines"], "ordered by": data["metric"].map(
            {"error_cm": "mean error", "success_rate": "mean success"}),
        "tau (all methods)": [f"{_float(t)} (n={n})" for t, n in zip(data["tau_all"], data["n_all"])],
        "tau (trained methods)": [f"{_float(t)} (n={n})" for t, n in zip(data["tau_trained"], data["n_trained"])],
    })
    note = ("Kendall's tau-b (scipy.stats.kendalltau) of the methods' ordering between two engines, over the methods "
            "both have (n); 1 = same order, -1 = reversed; '-' with fewer than 2 common methods or when tau is "
            "undefined (all tied).")
    return Section("Rank agreement between engines", display, data, note)


def _transfer_sections(summary: pd.DataFrame, transfers: pd.DataFrame, images: pd.DataFrame) -> list[Section]:
    matrix = cross_engine.transfer_matrix(summary, transfers)
    sections = []
    for task in _ordered(matrix["task"], TASK_ORDER):
        for method in _ordered(matrix.loc[matrix["task"] == task, "method"]):
            cells = matrix[(matrix["task"] == task) & (matrix["method"] == method)]
            engines = sorted(set(cells["trained_on"]) | set(cells["evaluated_on"]))
            display = pd.DataFrame({"trained on \\ evaluated on": engines})
            for target in engines:
                column = []
                for source in engines:
                    cell = cells[(cells["trained_on"] == source) & (cells["evaluated_on"] == target)]
                    column.append("-" if cell.empty else
                                  f"{cell.iloc[0].error_cm:.2f} cm / {cell.iloc[0].success_rate:.1f} % "
                                  f"(n={cell.iloc[0].n})")
                display[target] = column
            sections.append(Section(f"Transfer, {task}, {method}", display, cells,
                                    "error / success, mean over seeds; diagonal: the ordinary runs."))
        pictures = images[images["task"] == task]
        if not pictures.empty:
            display = pd.DataFrame({
                "from": pictures["from_engine"], "to": pictures["to_engine"], "layouts": pictures["layouts"],
                "centroid gap px (mean per object)": pictures["centroid_gap_px"].map(
                    lambda gaps: ", ".join(f"{k} {v:.2f}" for k, v in sorted(gaps.items()))),
                "max centroid gap px": pictures["max_centroid_gap_px"].map(_float),
                "mean abs pixel difference": pictures["mean_abs_pixel_difference"].map(_float),
            })
            sections.append(Section(f"Pictures, {task}: how much the engines' images differ", display,
                                    pictures.drop(columns="path"), "the same layouts rendered 48x48 on both engines."))
        elif not matrix[matrix["task"] == task].empty:
            sections[-1].note += " No picture comparison (transfer_images/) for this task yet."
    return sections


def _sweeps_section(sweeps: pd.DataFrame) -> Section:
    """Where the runs came from: each sweep's date, command, machine and time per engine."""
    display = pd.DataFrame({
        "date": sweeps["date"], "command": sweeps["command"], "machine": sweeps["machine"],
        "runs ran / skipped / failed": [f"{r.ran} / {r.skipped} / {r.failed}" for r in sweeps.itertuples()],
        "wall-clock": [_duration(w) for w in sweeps["wall_s"]],
        "run time per engine": ["; ".join(f"{b} {_duration(w)}" for b, w in per.items()) or "-"
                                for per in sweeps["wall_s_per_backend"]],
    })
    data = sweeps.drop(columns=["wall_s_per_backend", "path"]).assign(
        **{f"wall_s_{b}": [per.get(b) for per in sweeps["wall_s_per_backend"]]
           for b in sorted({b for per in sweeps["wall_s_per_backend"] for b in per})})
    return Section("Sweeps that made these runs", display, data,
                   "run time per engine sums the wall-clock of the runs each sweep ran on that engine (runs in "
                   "parallel overlap, so it can exceed the sweep's wall-clock); records in <runs-dir>/sweeps/.")


def _header(runs: pd.DataFrame, preset: str, runs_dir, failed_transfers: list[str] = ()) -> list[str]:
    done = cross_engine.finished(runs)
    episodes = sorted({int(e) for e in done["episodes"].dropna()})
    budget = "; ".join(f"{m} {steps}" for m, steps in cross_engine.budgets(runs).items())
    counts = runs["state"].value_counts()
    lines = [f"made from: {runs_dir}, preset {preset}",
             f"seeds present: {','.join(map(str, sorted(set(done['seed'].astype(int))))) or 'none'}",
             f"evaluation episodes: {', '.join(map(str, episodes)) or 'none'}"
             + (" (mixed: runs with different counts)" if len(episodes) > 1 else ""),
             f"training env steps per method: {budget or 'none'}",
             "runs: " + ", ".join(f"{counts.get(s, 0)} {s}" for s in RUN_STATES if counts.get(s, 0))]
    gaps = cross_engine.grid_gaps(runs, TASK_ORDER) + list(failed_transfers)
    if gaps:
        lines.append("missing, failed or unfinished (not averaged):")
        lines += [f"  {gap}" for gap in gaps]
    return lines


def build_report(runs_dir, preset: str | None = None) -> list[Report]:
    """One :class:`Report` per preset present (or just ``preset``): runs of different presets are
    never averaged together. Raises ValueError for a missing or empty runs directory, or a
    preset without runs."""
    runs_dir = Path(runs_dir)
    every_run = collect_existing_runs(runs_dir)
    present = sorted({str(p) for p in every_run["preset"].dropna()})
    if preset is not None and preset not in present:
        raise ValueError(f"no runs of preset {preset!r} in {str(runs_dir)!r}; "
                         f"presets present: {', '.join(present) or 'none'}")
    chosen = [preset] if preset is not None else present
    reports = []
    for name in chosen:
        runs, configuration_notes = separate_configurations(collect_runs(runs_dir, name))
        summary = cross_engine.summarise(runs)
        failed_transfers: list[str] = []  # unreadable transfer metrics: listed with the failed runs
        transfers = collect_transfers(runs_dir, name, failed=failed_transfers)
        header = _header(runs, name, runs_dir, failed_transfers) + configuration_notes
        if preset is None and len(present) > 1:
            header.insert(0, f"several presets present ({', '.join(present)}): one report each, never averaged "
                             f"together; pick one with --preset")
        report = Report(header)
        if not summary.empty:
            report.sections += _table_1_sections(summary)
            report.sections.append(_family_section(cross_engine.summarise_families(runs)))
            controllers = _controller_section(collect_controller_evaluations(runs))
            if controllers is not None:
                report.sections.append(controllers)
            report.sections.append(_verdict_section(summary))
            report.sections.append(_rank_section(summary))
            report.sections += _timing_sections(runs, collect_phase_timings(runs_dir, name))
            report.sections += _transfer_sections(summary, transfers,
                                                  collect_image_agreement(runs_dir))
        sweeps = collect_sweeps(runs_dir, name)
        if not sweeps.empty:
            report.sections.append(_sweeps_section(sweeps))
        reports.append(report)
    return reports


# -- renderers ---------------------------------------------------------------------------------

def render(reports: list[Report], fmt: str) -> str:
    """The reports as ``md`` (pandas to_markdown), ``csv`` (see :func:`read_csv_sections`) or
    ``latex`` (pandas to_latex, booktabs rules)."""
    renderers = {"md": _render_md, "csv": _render_csv, "latex": _render_latex}
    if fmt not in renderers:
        raise ValueError(f"unknown format {fmt!r}; allowed: {', '.join(FORMATS)}")
    return "\n".join(renderers[fmt](report) for report in reports)


def _render_md(report: Report) -> str:
    parts = ["# ifig_bench cross-engine tables",
             "\n".join(f"- {line}" if not line.startswith("  ") else f"  - {line.strip()}"
                       for line in report.header)]
    for section in report.sections:
        table = (section.display.to_markdown(index=False, disable_numparse=True) if not section.display.empty
                 else "(no rows)")
        parts += [f"## {section.title}", table] + ([section.note] if section.note else [])
    return "\n\n".join(parts) + "\n"


def _render_csv(report: Report) -> str:
    """Header lines as ``# `` comments, then one block per section: a ``## title`` line and the
    section's numbers as csv, blocks separated by a blank line."""
    blocks = ["\n".join(f"# {line}" for line in report.header)]
    for section in report.sections:
        blocks.append(f"## {section.title}\n" + _csv_ready(section.data).to_csv(index=False).rstrip("\n"))
    return "\n\n".join(blocks) + "\n"


def read_csv_sections(text: str) -> dict[str, pd.DataFrame]:
    """Parse :func:`render`'s csv back: ``{section title: DataFrame}``."""
    sections = {}
    for block in text.strip().split("\n\n"):
        title, _, body = block.partition("\n")
        if title.startswith("## "):
            sections[title[3:]] = pd.read_csv(io.StringIO(body))
    return sections


def latex_escape(text: str) -> str:
    replacements = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
    return "".join(replacements.get(ch, ch) for ch in str(text))


def _render_latex(report: Report) -> str:
    parts = ["% ifig_bench cross-engine tables (needs \\usepackage{booktabs})",
             "\\noindent " + " \\\\\n".join(latex_escape(line) for line in report.header)]
    for section in report.sections:
        if section.display.empty:
            continue
        table = section.display.to_latex(index=False, escape=True, caption=latex_escape(section.title), position="htbp")
        parts.append(table.replace(" +- ", " $\\pm$ ").rstrip("\n"))
        if section.note:
            parts.append(latex_escape(section.note))
    return "\n\n".join(parts) + "\n"
