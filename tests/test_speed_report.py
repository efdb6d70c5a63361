"""The speed report's training table (benchmarks/test_speed_training.py's rows): env steps/s per
method for ours and stock SB3, and their ratio, from a pytest-benchmark JSON file."""

from __future__ import annotations

import json

from ifig_bench.analysis.speed_report import load_benchmarks, markdown_report, training_table


def _row(method, phase, impl, mean_s, steps=400, updates=400):
    return {"name": f"test_training_loop[{method}-{impl}]", "stats": {"mean": mean_s},
            "extra_info": {"subject": "training", "operation": "train_loop", "method": method, "phase": phase,
                           "impl": impl, "env_steps_per_call": steps, "updates_per_call": updates,
                           "engine": "mujoco"}}


def test_training_table_gives_rates_and_ratios(tmp_path):
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"machine_info": {"cpu_count": 2}, "datetime": "now", "benchmarks": [
        _row("gt-flat", "train", "ours", 2.0), _row("gt-flat", "train", "stock-sb3", 4.0),
        _row("pixel-flat", "train", "ours", 10.0, updates=100), _row("pixel-flat", "train", "stock-sb3", 15.0,
                                                                      updates=100)]}))
    table = training_table(load_benchmarks(path)[0]).set_index("method")
    assert table.loc["gt-flat", "ours: env steps/s"] == 200 and table.loc["gt-flat", "stock SB3: env steps/s"] == 100
    assert table.loc["gt-flat", "ours / stock"] == 2.0 and table.loc["pixel-flat", "updates per env step"] == 0.25
    assert abs(table.loc["pixel-flat", "ours / stock"] - 1.5) < 1e-12
    report = markdown_report(path)  # a file with training rows only: no engine table, no error
    assert "Training loops, ours vs stock SB3" in report and "ours / stock" in report
