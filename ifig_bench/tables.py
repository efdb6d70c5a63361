"""Table 1 of the paper, for one backend, from run directories only (metrics.json files).

Per (task, method): mean +- std over seeds of the final error (cm) and the success rate (%),
with a 95 % bootstrap interval of the mean over seeds when there are at least 3 seeds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from rich.table import Table

from ifig_bench.run_dir import iter_run_dirs

#: Row order: the paper's models first, then the reference rows.
ROW_ORDER = ("pixel-flat", "gt-flat", "gt-hier", "ifig", "oracle", "still")


def collect(runs_dir, backend: str, methods=None, preset: str | None = None) -> pd.DataFrame:
    rows = []
    for folder in iter_run_dirs(runs_dir, backend=backend):
        metrics_path = folder / "metrics.json"
        if not metrics_path.exists():
            continue
        m = json.loads(metrics_path.read_text())
        if methods is not None and m["method"] not in methods:
            continue
        if preset is not None and m.get("preset") != preset:
            continue
        rows.append({k: m.get(k) for k in ("task", "backend", "method", "seed", "preset", "episodes", "error_cm",
                                            "success_rate", "physics_faults", "total_wall_s")})
    return pd.DataFrame(rows, columns=["task", "backend", "method", "seed", "preset", "episodes", "error_cm",
                                       "success_rate", "physics_faults", "total_wall_s"])


def bootstrap_interval(values, rng_seed: int = 0, samples: int = 2000) -> tuple[float, float] | None:
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 3:
        return None
    rng = np.random.default_rng(rng_seed)
    means = rng.choice(values, size=(samples, len(values)), replace=True).mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def summarise(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (task, method): seeds, episodes, mean/std/CI of error and success."""
    out = []
    for (task, method), group in frame.groupby(["task", "method"]):
        row = {"task": task, "method": method, "seeds": len(group), "episodes": int(group["episodes"].min())}
        for column in ("error_cm", "success_rate"):
            values = group[column].astype(float).to_numpy()
            row[f"{column}_mean"] = float(values.mean())
            row[f"{column}_std"] = float(values.std(ddof=0)) if len(values) > 1 else 0.0
            row[f"{column}_ci"] = bootstrap_interval(values)
        out.append(row)
    return pd.DataFrame(out)


def _cell(row, column: str) -> str:
    if row is None:
        return "-"
    text = f"{row[f'{column}_mean']:.2f}" if column == "error_cm" else f"{row[f'{column}_mean']:.1f}"
    if row["seeds"] > 1:
        text += f" +- {row[f'{column}_std']:.2f}"
    ci = row[f"{column}_ci"]
    if ci is not None:
        text += f" [{ci[0]:.2f}, {ci[1]:.2f}]"
    return text


def table_1(runs_dir, backend: str, methods=None, preset: str | None = None) -> Table | None:
    """A rich Table in the paper's Table 1 shape for ``backend`` (None when there are no results)."""
    summary = summarise(collect(runs_dir, backend, methods, preset))
    if summary.empty:
        return None
    present = list(dict.fromkeys(summary["method"]))
    order = [m for m in ROW_ORDER if m in present] + [m for m in present if m not in ROW_ORDER]
    episodes = sorted(set(summary["episodes"]))
    caption = f"mean over seeds (+- std when >1 seed; [95% bootstrap CI] when >=3) of {', '.join(map(str, episodes))} evaluation episodes"
    if max(episodes) < 100:
        caption += " (a subset of the 100 fixed ones: not comparable to the paper)"
    table = Table(title=f"Table 1 on {backend}" + (f" (preset {preset})" if preset else ""), caption=caption)
    table.add_column("model")
    for task in ("single", "multi"):
        table.add_column(f"{task}: error cm", justify="right")
        table.add_column(f"{task}: success %", justify="right")
    table.add_column("seeds", justify="right")
    for method in order:
        cells, seeds = [], set()
        for task in ("single", "multi"):
            match = summary[(summary["task"] == task) & (summary["method"] == method)]
            row = None if match.empty else match.iloc[0]
            if row is not None:
                seeds.add(int(row["seeds"]))
            cells += [_cell(row, "error_cm"), _cell(row, "success_rate")]
        table.add_row(method, *cells, "/".join(map(str, sorted(seeds))))
    return table
