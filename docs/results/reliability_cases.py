"""Rerun issue 15's listed cases as a user would (docs/results/reliability.md): each command from
the project root, scratch runs directories under $CASES_DIR (default /tmp/h1_cases); prints one
JSON line per case and writes $CASES_DIR/results.json. About 5 minutes on 2 cores.

    MUJOCO_GL=egl .venv/bin/python docs/results/reliability_cases.py
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
BASE = Path(os.environ.get("CASES_DIR", "/tmp/h1_cases"))
RUNS = BASE / "runs"
BASE.mkdir(parents=True, exist_ok=True)
ENV = {**os.environ, "MUJOCO_GL": "egl"}
results = []


def cli(*args, cwd=REPO, timeout=600):
    started = time.monotonic()
    p = subprocess.run([PY, "-m", "ifig_bench", *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                       timeout=timeout)
    return p, time.monotonic() - started


def py(code, timeout=300):
    p = subprocess.run([PY, "-c", code], cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout)
    return p


def record(case, category, command, p=None, **extra):
    row = {"case": case, "before": category, "command": command}
    if p is not None:
        err = [line for line in p.stderr.strip().splitlines() if line.strip()]
        row.update(rc=p.returncode, stderr_lines=len(err), stderr_tail=err[-3:] if err else [],
                   traceback="Traceback" in p.stderr, stdout_tail=p.stdout.strip().splitlines()[-2:])
    row.update(extra)
    results.append(row)
    print(json.dumps(row)[:600], flush=True)


def still(runs, *extra):
    return ("run", "--method", "still", "--task", "single", "--preset", "smoke", "--eval-episodes", "2",
            "--runs-dir", str(runs), "--no-progress", *extra)


shutil.rmtree(RUNS, ignore_errors=True)
p, _ = cli(*still(RUNS))
assert p.returncode == 0, p.stderr
SEED0 = RUNS / "single" / "mujoco" / "still" / "seed0"

# -- Silently wrong --------------------------------------------------------------------------
scratch = BASE / "cwd"
shutil.rmtree(scratch, ignore_errors=True)
scratch.mkdir()
p, _ = cli(*still(""), cwd=scratch)
record("S2", "silently wrong", "run --method still --preset smoke --runs-dir ''", p,
       cwd_files=sorted(os.listdir(scratch)))
shutil.rmtree(BASE / "nonexistent", ignore_errors=True)
p, _ = cli("render", "--out", str(BASE / "nonexistent" / "dir" / "x.png"))
record("S3", "silently wrong", "render --out /tmp/h1_cases/nonexistent/dir/x.png", p,
       folder_made=(BASE / "nonexistent").exists())
p, _ = cli("evaluate", "--method", "still", "--task", "single", "--episodes", "100000", "--no-progress")
record("S4a", "silently wrong", "evaluate --method still --task single --episodes 100000", p)
p, _ = cli(*still(BASE / "runs_s4")[:-1], "--eval-episodes", "5000")
record("S4b", "silently wrong", "run --method still --preset smoke --eval-episodes 5000", p)
p = py("import gymnasium as gym, ifig_bench\n"
       "e = gym.make('ifig_bench/PuckArrangement-v0', task='single', backend='mujoco', include_image=False)\n"
       "e.reset(seed=0); e.close()\n"
       "for call in (lambda: e.step([0, 0]), lambda: e.reset(seed=1)):\n"
       "    try:\n        call(); print('NO ERROR')\n"
       "    except Exception as x: print(type(x).__name__, x)\n")
record("S5", "silently wrong", "MuJoCo env: step() and reset() after close()", p)

# -- Tracebacks ------------------------------------------------------------------------------
p, t = cli("render", "--out", "/proc/x.png")
record("T1", "traceback", "render --out /proc/x.png", p, seconds=round(t, 1))
p, _ = cli("render", "--seed", "-5", "--out", str(BASE / "x.png"))
record("T2", "traceback", "render --seed -5 --out /tmp/h1_cases/x.png", p)
p, _ = cli("table", "--runs-dir", str(RUNS), "--output", "/proc/x.md")
record("T3", "traceback", "table --runs-dir RUNS --output /proc/x.md", p)
p, _ = cli("export", "--runs-dir", str(RUNS), "--to", "/proc/x")
record("T4", "traceback", "export --runs-dir RUNS --to /proc/x", p)


# -- Vague -----------------------------------------------------------------------------------
def cut_copy(name, how, tag):
    runs = BASE / f"runs_{tag}"
    shutil.rmtree(runs, ignore_errors=True)
    shutil.copytree(RUNS, runs)
    path = runs / "single" / "mujoco" / "still" / "seed0" / name
    text = path.read_text()
    path.write_text("" if how == "empty" else text[: len(text) // 2])
    return runs


for k, name in enumerate(("metrics.json", "config.json", "status.json"), 1):
    runs = cut_copy(name, "truncated", f"v{k}")
    p, _ = cli(*still(runs, "--resume"))
    record(f"V{k}", "vague", f"run --method still ... --resume, {name} cut in half", p)
runs = cut_copy("metrics.json", "empty", "v4")
p, _ = cli(*still(runs, "--resume"))
record("V4", "vague", "run --method still ... --resume, metrics.json empty", p)
runs = BASE / "runs_v5"
shutil.rmtree(runs, ignore_errors=True)
for method in ("still", "random"):
    cli("run", "--method", method, "--task", "single", "--preset", "smoke", "--eval-episodes", "2",
        "--runs-dir", str(runs), "--no-progress")
bad = runs / "single" / "mujoco" / "random" / "seed0" / "status.json"
bad.write_text(bad.read_text()[:20])
p, _ = cli("table", "--runs-dir", str(runs))
record("V5", "vague", "table over still (readable) and random (status.json cut)", p,
       still_reported="| still " in p.stdout, failed_listed="random single mujoco: missing seed 0" in p.stdout
       and "cannot read" in p.stdout)
p = py("import gymnasium as gym, ifig_bench\n"
       "e = gym.make('ifig_bench/PuckArrangement-v0', task='single', backend='mujoco', include_image=False)\n"
       "try:\n    e.reset(options={'layout': 'abc'}); print('NO ERROR')\n"
       "except Exception as x: print(type(x).__name__, x)\n")
record("V6", "vague", "env.reset(options={'layout': 'abc'})", p)

# -- Lost data -------------------------------------------------------------------------------
tracked = subprocess.run(["git", "ls-files", "docs/results/quick/runs"], cwd=REPO, capture_output=True,
                         text=True).stdout.split()
ignored = subprocess.run(["git", "check-ignore", "-v",
                          "docs/results/quick/runs/single/mujoco/still/seed0/metrics.json"],
                         cwd=REPO, capture_output=True, text=True)
p = subprocess.run([PY, "-m", "pytest", "tests/test_docs_links.py", "-q"], cwd=REPO, env=ENV, capture_output=True,
                   text=True, timeout=300)
record("L1", "lost data", "git ls-files docs/results/quick/runs; tests/test_docs_links.py", None,
       tracked_files=len(tracked), ignored=ignored.stdout.strip() or "not ignored",
       links_test=p.stdout.strip().splitlines()[-1])

# -- Also ------------------------------------------------------------------------------------
runs = BASE / "runs_a1"
shutil.rmtree(runs, ignore_errors=True)
proc = subprocess.Popen([PY, "-m", "ifig_bench", "run", "--method", "gt-flat", "--task", "single", "--preset",
                         "smoke", "--eval-episodes", "2", "--runs-dir", str(runs), "--no-progress"], cwd=REPO,
                        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
root = runs / "single" / "mujoco" / "gt-flat" / "seed0"
deadline = time.monotonic() + 300
while not (root / "status.json").exists() and time.monotonic() < deadline:
    time.sleep(0.2)
time.sleep(3)
proc.send_signal(signal.SIGTERM)
out, err = proc.communicate(timeout=120)
status = json.loads((root / "status.json").read_text())
lock = (root / "run.lock").read_text() if (root / "run.lock").exists() else "(no lock file)"


class P:  # the Popen result in cli()'s shape
    returncode, stdout, stderr = proc.returncode, out, err


record("A1", "also", "run --method gt-flat --preset smoke, SIGTERM after 3 s", P, state=status.get("state"),
       error=status.get("error"), lock_holder=lock.strip() or "(empty: released)")
p, t = cli("run", "--method", "gt-flat", "--task", "single", "--preset", "smoke", "--eval-episodes", "2",
           "--runs-dir", str(runs), "--no-progress")
record("A2", "also", "the same run again without --resume", p, seconds=round(t, 1))
p, _ = cli("render", "--help")
record("A3", "also", "render --help", p, mentions_eval_index="--eval-index" in p.stdout)
seeds = {}
for command in ("run", "sweep"):
    runs = BASE / f"runs_a4_{command}"
    shutil.rmtree(runs, ignore_errors=True)
    args = ["--method" if command == "run" else "--methods", "still", "--task" if command == "run" else "--tasks",
            "single", "--preset", "smoke", "--seeds", "3", "--eval-episodes", "1", "--runs-dir", str(runs),
            "--no-progress"]
    p, _ = cli(command, *args)
    seeds[command] = sorted(x.name for x in runs.glob("single/mujoco/still/seed*"))
p, _ = cli("transfer", "--from", "mujoco", "--to", "pybullet", "--task", "single", "--method", "still",
           "--seeds", "3", "--runs-dir", str(BASE / "runs_a4_run"), "--eval-episodes", "1", "--no-progress")
transferred = BASE.glob("runs_a4_run/single/mujoco/still/seed*/transfer/*")
record("A4", "also", "--seeds 3 for run, sweep and transfer", p, seeds_made=seeds,
       transfer_made=sorted(str(x.relative_to(BASE)) for x in transferred))
p = py("import backends.robosuite_backend")
record("A5", "also", "import backends.robosuite_backend", p)

# -- beyond the list: this session's transfer case ------------------------------------
runs = BASE / "runs_a4_run"
target = next(runs.glob("single/mujoco/still/seed3/transfer/pybullet/metrics.json"), None)
if target is not None:
    target.write_text(target.read_text()[:30])
    p, _ = cli("table", "--runs-dir", str(runs))
    record("X1", "vague (found after the issue)", "table with a transfer metrics.json cut short", p,
           failed_listed="transfer of still single mujoco seed3 to pybullet failed: cannot read" in p.stdout)

(BASE / "results.json").write_text(json.dumps(results, indent=1))
print("done", len(results))
