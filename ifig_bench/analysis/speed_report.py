"""Turn a pytest-benchmark ``--benchmark-json`` file from ``benchmarks/`` into markdown tables.

Rows are read from each benchmark's ``extra_info`` (see benchmarks/conftest.py), never from
its name, so a new backend appears without edits here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd


def load_benchmarks(path: Path) -> tuple[pd.DataFrame, dict]:
    """One row per benchmark: extra_info fields plus ``mean_s`` (seconds per call)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"benchmark file {str(path)!r} does not exist; make one with "
                         "`pytest benchmarks/ --benchmark-only --benchmark-json FILE`") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"benchmark file {str(path)!r} is not JSON ({exc})") from None
    if "benchmarks" not in data:
        raise ValueError(f"{str(path)!r} is not a pytest-benchmark JSON file (no 'benchmarks' key)")
    rows = []
    for bench in data["benchmarks"]:
        info = dict(bench.get("extra_info") or {})
        if "operation" not in info:
            continue
        info["name"] = bench["name"]
        info["mean_s"] = bench["stats"]["mean"]
        rows.append(info)
    if not rows:
        raise ValueError(f"{str(path)!r} holds no ifig_bench benchmarks (none has extra_info['operation'])")
    return pd.DataFrame(rows), {"machine": data.get("machine_info", {}), "datetime": data.get("datetime")}


def _mean(frame: pd.DataFrame, **where) -> float:
    mask = np.ones(len(frame), dtype=bool)
    for column, value in where.items():
        if column not in frame:
            return float("nan")
        mask &= (frame[column] == value).to_numpy()
    selected = frame[mask]
    return float(selected["mean_s"].mean()) if len(selected) else float("nan")


def _sim_seconds(frame: pd.DataFrame, **where) -> float:
    """Simulated seconds per call of the matching rows, as the benchmarks recorded them."""
    mask = np.ones(len(frame), dtype=bool)
    for column, value in where.items():
        mask &= (frame[column] == value).to_numpy()
    selected = frame[mask]
    return float(selected["sim_seconds_per_call"].mean()) if len(selected) else float("nan")


def engine_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per engine: steps/s with and without images, ms per frame, simulated seconds per wall
    second, and ratios to the raw engine and to the stock env on the same machine and run."""
    ours = frame[frame["subject"] == "ifig_bench"]
    stock_sim_rate = {}
    for (engine, operation), group in frame[frame["subject"] == "stock"].groupby(["engine", "operation"]):
        stock_sim_rate[(engine, operation)] = float((group["sim_seconds_per_call"] / group["mean_s"]).mean())
    rows = []
    for engine in sorted(ours["engine"].unique()):
        step = _mean(ours, engine=engine, operation="step")
        step_image = _mean(ours, engine=engine, operation="step_image")
        raw = _mean(frame, subject="raw", engine=engine, operation="raw_step")
        raw_render = _mean(frame, subject="raw", engine=engine, operation="raw_render")
        sim_per_step = _sim_seconds(ours, engine=engine, operation="step")
        sim_rate = sim_per_step / step
        sim_rate_image = _sim_seconds(ours, engine=engine, operation="step_image") / step_image
        stock = stock_sim_rate.get((engine, "stock_step"), float("nan"))
        stock_image = stock_sim_rate.get((engine, "stock_step_image"), float("nan"))
        rows.append({
            "engine": engine,
            "steps/s, no image": 1.0 / step,
            "steps/s, 48x48 image": 1.0 / step_image,
            "ms per frame": 1000 * _mean(ours, engine=engine, operation="render"),
            "raw ms per frame": 1000 * raw_render,
            "sim s per wall s": sim_rate,
            "vs raw engine (no image)": raw / step,
            "vs stock env (no image)": sim_rate / stock,
            "vs stock env (image)": sim_rate_image / stock_image,
            "reset ms": 1000 * _mean(ours, engine=engine, operation="reset"),
            "oracle episode s": _mean(ours, engine=engine, operation="episode"),
        })
    return pd.DataFrame(rows)


def anchor_table(frame: pd.DataFrame) -> pd.DataFrame:
    """The raw engines and stock envs measured in the same run."""
    rows = []
    for _, row in frame[frame["subject"].isin(["raw", "stock"])].iterrows():
        what = row.get("stock_env") if row["subject"] == "stock" else f"raw {row['engine']} ({row['operation']})"
        sim = row.get("sim_seconds_per_call") or 0.0
        rows.append({
            "anchor": what,
            "ms per call": 1000 * row["mean_s"],
            "sim s per call": sim,
            "sim s per wall s": sim / row["mean_s"] if sim else float("nan"),
            "env steps per call": row.get("env_steps_per_call") or 0,
        })
    return pd.DataFrame(rows)


def vector_table(frame: pd.DataFrame) -> pd.DataFrame:
    vector = frame[frame["operation"] == "vector_step"] if "operation" in frame else frame.iloc[:0]
    rows = []
    for engine, group in vector.groupby("engine"):
        rates = {int(r["num_envs"]): r["env_steps_per_call"] / r["mean_s"] for _, r in group.iterrows()}
        rows.append({"engine": engine, **{f"{n} worker(s): env steps/s": v for n, v in sorted(rates.items())},
                     "speed-up 2 vs 1": rates.get(2, float("nan")) / rates.get(1, float("nan"))})
    return pd.DataFrame(rows)


def learner_table(frame: pd.DataFrame) -> pd.DataFrame:
    learner = frame[frame["subject"] == "learner"]
    return pd.DataFrame([{"operation": r["operation"], "network": r.get("network", ""),
                          "ms per call": 1000 * r["mean_s"], "calls/s": 1.0 / r["mean_s"]}
                         for _, r in learner.iterrows()])


#: The issue-14 targets for ours / stock SB3 (training loop, same run).
TRAINING_TARGETS = {"gt-flat": 2.0, "gt-hier": 2.0, "ifig": 2.0, "pixel-flat": 1.5}


def training_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per method and phase: env steps/s of our training loop and of stock SB3 ``SAC.learn()``
    (benchmarks/test_speed_training.py), updates per env step, and the ratio ours / stock."""
    training = frame[frame["subject"] == "training"] if "subject" in frame else frame.iloc[:0]
    rows = []
    for (method, phase), group in training.groupby(["method", "phase"], sort=False):
        rate = {impl: float((g["env_steps_per_call"] / g["mean_s"]).mean()) for impl, g in group.groupby("impl")}
        ours, stock = rate.get("ours", float("nan")), rate.get("stock-sb3", float("nan"))
        first = group.iloc[0]
        rows.append({"method": method, "phase": phase,
                     "updates per env step": first["updates_per_call"] / first["env_steps_per_call"],
                     "ours: env steps/s": ours, "stock SB3: env steps/s": stock, "ours / stock": ours / stock,
                     "target": TRAINING_TARGETS.get(method, float("nan"))})
    return pd.DataFrame(rows)


def markdown_report(path: Path) -> str:
    frame, meta = load_benchmarks(path)
    machine = meta["machine"]
    cpu = machine.get("cpu", {}).get("brand_raw", "unknown CPU")
    lines = [
        f"Measured {meta.get('datetime', '?')} on {machine.get('node', '?')}: {cpu}, "
        f"{machine.get('cpu_count', '?')} cores, MUJOCO_GL={machine.get('mujoco_gl', '?')}.",
    ]
    engines = engine_table(frame)
    if len(engines):
        lines += ["", engines.to_markdown(index=False, floatfmt=".3g")]
    for title, table in (("Anchors in the same run", anchor_table(frame)),
                         ("Vector envs (AsyncVectorEnv, forkserver)", vector_table(frame)),
                         ("Learner side", learner_table(frame)),
                         ("Training loops, ours vs stock SB3 (same run)", training_table(frame))):
        if len(table):
            lines += ["", f"**{title}**", "", table.to_markdown(index=False, floatfmt=".3g")]
    return "\n".join(lines) + "\n"
