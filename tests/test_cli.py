"""The command line, run as a user runs it (a subprocess on the real engine)."""

from __future__ import annotations

import json
import subprocess
import sys

from PIL import Image


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ifig_bench", *args], capture_output=True, text=True, timeout=300)


def test_evaluate_json_reports_error_and_success():
    result = run_cli("evaluate", "--backend", "mujoco", "--task", "multi", "--method", "oracle",
                     "--episodes", "4", "--json", "--no-progress")
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    assert payload["episodes"] == 4 and len(payload["records"]) == 4
    assert 0.0 <= payload["success_rate"] <= 100.0 and payload["error_cm"] >= 0.0


def test_evaluate_prints_a_table():
    result = run_cli("evaluate", "--task", "single", "--method", "still", "--episodes", "2", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert "still on the fixed evaluation set" in result.stdout and "single" in result.stdout


def test_render_writes_a_png(tmp_path):
    out = tmp_path / "layout.png"
    result = run_cli("render", "--backend", "mujoco", "--task", "multi", "--seed", "2", "--out", str(out))
    assert result.returncode == 0, result.stderr
    with Image.open(out) as image:
        assert image.width > 200 and image.height > 100


def test_bad_input_gets_a_clear_error():
    result = run_cli("evaluate", "--backend", "bullet3")
    assert result.returncode == 2 and "unknown backend 'bullet3'; allowed:" in result.stderr
    result = run_cli("evaluate", "--method", "ifig")
    assert result.returncode == 2 and "invalid choice: 'ifig'" in result.stderr
    result = run_cli("evaluate", "--episodes", "0")
    assert result.returncode == 2 and "expected a number of episodes from 1 to 100" in result.stderr \
        and "got '0'" in result.stderr
    result = run_cli("render", "--out", "x.jpg")
    assert result.returncode == 2 and "must be a .png file" in result.stderr
