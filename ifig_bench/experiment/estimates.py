"""How long a run will take, from what finished runs measured (issue 14: no fudge factor for one
method). ``run`` prints it before starting; ``sweep --dry-run`` prints it per cell.

A run's wall-clock is, phase by phase (the method's ``plan(budget)`` and the evaluation):

    env steps x seconds per env step (per engine, with or without the 48x48 image)
  + work units x seconds per work unit (per method and phase)

The first term is the engine's share (``physics_s`` + ``render_s`` of timings.json); the second
is everything else the phase does (gradient updates, the policies' forward passes, VAE encodes,
relabelling, checkpoints): ``wall_s - physics_s - render_s``. A phase's work unit is its gradient
update when it makes any, else its env step (exploration, evaluation). Both rates are medians
over the finished runs they were measured in, so a run made under the same load as those runs
is predicted from its own method's history; a run on an idle machine finishes sooner.

Where they come from, the later overriding the earlier:

1. ``measured_rates.json`` beside this module, made from the committed ``quick`` runs
   (docs/results/quick/update.sh regenerates it: ``python -m ifig_bench.experiment.estimates``);
2. the finished runs in the runs directory the command writes to (this machine, today's code).

Where neither knows a method's phase (no finished run of it yet), its updates are priced by the
speed suite's isolated update rates (:data:`UPDATE_RATES`, docs/results/speed.md) and its env steps
by the rate measured at start-up, and the estimate says so.

Rates measured on one CPU are wrong on another (machine_speed.py: about 3x between sessions 19
and 20). Every run records a CPU probe in its config.json; :func:`measure_rates` brings each run's
rates to the reference CPU (``machine_speed.REFERENCE_PROBE_S``), and :func:`load_rates` scales the
table to the CPU the estimate is made on.
"""

from __future__ import annotations

import json
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ifig_bench.experiment.machine_speed import REFERENCE_PROBE_S, run_probe, this_cpu_probe
from ifig_bench.experiment.presets import preset_from_dict
from ifig_bench.experiment.run_dir import CONFIG_FILE, EVALUATE, STATUS_FILE, TIMINGS_FILE, iter_run_dirs
from ifig_bench.files import UnreadableFile, read_json
from ifig_bench.methods import get_method
from tasks import spec

#: The committed table (made from docs/results/quick/runs by :func:`main`).
RATES_FILE = Path(__file__).with_name("measured_rates.json")
#: Gradient updates per second of one update in isolation (docs/results/speed.md, "Learner side"),
#: by the plan's update kind: only for a phase no finished run has measured.
#: "bc_cnn" (Pixel BC's cloning update: the actor's CNN alone, forward and backward): 10k in 1,246 s
#: beside two other training processes (session 34's diagnostic), so about 8 per second.
UPDATE_RATES = {"sac_400_300": 67.6, "sac_128_128": 209.0, "sac_cnn": 6.5, "bc_cnn": 8.0, "vae": 60.0}


@dataclass
class Rates:
    """Seconds per env step per engine, and seconds per work unit per (method, phase)."""

    #: backend -> {"image": s, "state": s} per env step (the engine's share only).
    env_step_s: dict = field(default_factory=dict)
    #: method -> phase -> {"unit": "update" | "env_step", "seconds": s, "runs": n}, and for the
    #: evaluation also "env_steps_per_episode".
    phase_s: dict = field(default_factory=dict)
    #: Where each part came from (paths of the tables and run folders read).
    sources: list = field(default_factory=list)
    #: This CPU's probe over the reference CPU's (machine_speed.py): every second above is already
    #: multiplied by it; it also prices what only the speed suite measured (:data:`UPDATE_RATES`).
    machine_factor: float = 1.0

    def to_dict(self) -> dict:
        return {"env_step_s": self.env_step_s, "phase_s": self.phase_s, "sources": self.sources}

    @classmethod
    def from_dict(cls, values: dict) -> Rates:
        return cls(dict(values.get("env_step_s", {})), {m: dict(p) for m, p in values.get("phase_s", {}).items()},
                   list(values.get("sources", [])))

    def update(self, other: Rates) -> None:
        """``other``'s measurements replace this table's where both have one."""
        for backend, kinds in other.env_step_s.items():
            self.env_step_s.setdefault(backend, {}).update(kinds)
        for method, phases in other.phase_s.items():
            self.phase_s.setdefault(method, {}).update(phases)
        self.sources += other.sources

    def scaled(self, factor: float) -> Rates:
        """The same table on a CPU ``factor`` times slower (every second multiplied by it)."""
        env = {b: {kind: s * factor for kind, s in kinds.items()} for b, kinds in self.env_step_s.items()}
        phases = {m: {name: {**row, "seconds": row["seconds"] * factor} for name, row in p.items()}
                  for m, p in self.phase_s.items()}
        return Rates(env, phases, list(self.sources), self.machine_factor * factor)


def work_units(phase: dict) -> tuple[str, float]:
    """A planned phase's work unit and how many: its gradient updates if it makes any, else its env steps."""
    updates = float(sum(phase.get("updates", {}).values()))
    return ("update", updates) if updates > 0 else ("env_step", float(phase["env_steps"]))


def run_phases(method: str, preset, eval_episodes: int | None = None, task: str | None = None) -> list[dict]:
    """The method's planned phases under ``preset`` (its budget on ``task``) and its evaluation (a
    phase ``evaluate`` whose env steps are the episodes' upper bound scaled by the method's
    ``eval_step_fraction``)."""
    record = get_method(method)
    phases = list(record.trainer().plan(preset.budget(method, task)))
    episodes = preset.eval_episodes if eval_episodes is None else eval_episodes
    phases.append({"phase": EVALUATE, "env_steps": episodes * spec.MAX_EPISODE_STEPS * record.eval_step_fraction,
                   "updates": {}})
    return phases


def finished_run(folder: Path) -> tuple[dict, dict] | None:
    """(config.json, timings.json) of a finished run folder, or None (unfinished, unreadable)."""
    try:
        if read_json(folder / STATUS_FILE, default={}).get("state") != "done":
            return None
        return read_json(folder / CONFIG_FILE), read_json(folder / TIMINGS_FILE, default={})
    except UnreadableFile:
        return None


def measure_rates(runs_dir, exclude=()) -> Rates:
    """The rates of every finished run under ``runs_dir`` but the folders in ``exclude`` (state
    done, config.json and timings.json readable; a run of a method or preset this code no longer
    knows is skipped), on the reference CPU: each run's seconds are multiplied by the reference
    probe over the probe its config.json recorded (machine_speed.run_probe)."""
    env_totals: dict = {}
    per_run: dict = {}
    folders = []
    excluded = {Path(p).resolve() for p in exclude}
    for folder in iter_run_dirs(runs_dir):
        if folder.resolve() in excluded or (found := finished_run(folder)) is None:
            continue
        config, timings = found
        try:
            preset = preset_from_dict(config["preset"])
            planned = {p["phase"]: p for p in run_phases(config["method"], preset, task=config.get("task"))}
            needs_images = get_method(config["method"]).trainer().needs_images
        except (KeyError, ValueError, TypeError):
            continue
        used = False
        to_reference = REFERENCE_PROBE_S / run_probe(config)
        for name, timing in timings.items():
            if name not in planned or not timing.get("wall_s"):
                continue
            # A copied phase (shared_phases.py) carries its source's timing: the same computation,
            # measured once, and counted for each method that has it (GT Hier's controller is
            # GT Hier + goal's). Within one method it is never counted twice: a method has one run
            # per task, engine and seed, and only a sibling of another method is a source.
            steps = float(timing.get("env_steps") or 0)
            engine_s = float(timing.get("physics_s") or 0) + float(timing.get("render_s") or 0)
            if steps > 0:
                kind = "image" if needs_images else "state"
                totals = env_totals.setdefault(config["backend"], {}).setdefault(kind, [0.0, 0.0])
                totals[0] += engine_s * to_reference
                totals[1] += steps
            unit, count = work_units({**planned[name], "env_steps": steps} if name == EVALUATE else planned[name])
            if count > 0:
                entry = per_run.setdefault(config["method"], {}).setdefault(name, {"unit": unit, "values": [],
                                                                                  "steps_per_episode": []})
                entry["values"].append(max(0.0, timing["wall_s"] - engine_s) / count * to_reference)
                if name == EVALUATE and preset.eval_episodes:
                    entry["steps_per_episode"].append(steps / preset.eval_episodes)
                used = True
        if used:
            folders.append(str(folder))
    rates = Rates(sources=[f"{runs_dir}: {len(folders)} finished runs"] if folders else [])
    for backend, kinds in env_totals.items():
        rates.env_step_s[backend] = {kind: s / n for kind, (s, n) in kinds.items() if n > 0}
    for method, phases in per_run.items():
        rates.phase_s[method] = {}
        for name, v in phases.items():
            row = {"unit": v["unit"], "seconds": statistics.median(v["values"]), "runs": len(v["values"])}
            if v["steps_per_episode"]:  # evaluation episodes end early on success
                row["env_steps_per_episode"] = statistics.median(v["steps_per_episode"])
            rates.phase_s[method][name] = row
    return rates


def load_rates(runs_dir=None, probe_s: float | None = None) -> Rates:
    """The committed table, overridden by what the finished runs under ``runs_dir`` measured, on
    this CPU: scaled by ``probe_s`` (machine_speed.this_cpu_probe if None) over the
    reference CPU's probe."""
    rates = Rates()
    if RATES_FILE.exists():
        rates = Rates.from_dict(json.loads(RATES_FILE.read_text()))
        rates.sources = [f"{RATES_FILE.name} ({', '.join(rates.sources) or 'no source recorded'})"]
    if runs_dir is not None and Path(runs_dir).is_dir():
        rates.update(measure_rates(runs_dir))
    probe_s = this_cpu_probe() if probe_s is None else probe_s
    factor = probe_s / REFERENCE_PROBE_S
    scaled = rates.scaled(factor)
    scaled.sources.append(f"scaled x{factor:.2f} to this CPU (machine_speed.py: probe {probe_s * 1e3:.2f} ms "
                          f"against the reference CPU's {REFERENCE_PROBE_S * 1e3:.2f} ms)")
    return scaled


@dataclass
class Estimate:
    seconds: float
    #: Phases priced by the speed suite's isolated rates or the start-up env rate (no finished run).
    unmeasured: list = field(default_factory=list)
    #: Phases left out: the run copies them from a sibling run, finished or earlier in the same
    #: sweep (shared_phases.py).
    reused: list = field(default_factory=list)

    def note(self) -> str:
        notes = [f"no finished run measured {', '.join(self.unmeasured)}"] if self.unmeasured else []
        notes += [f"{', '.join(self.reused)} copied from a sibling run (shared_phases.py)"] if self.reused else []
        return f" ({'; '.join(notes)})" if notes else ""


def estimate_run(method: str, backend: str, preset, rates: Rates, env_rates: dict | None = None,
                 eval_episodes: int | None = None, reused=(), task: str | None = None) -> Estimate:
    """Seconds one run of ``method`` on ``backend`` under ``preset`` should take (module docstring).
    ``env_rates`` ({"image": steps/s, "state": steps/s}, ifig_bench.experiment.runner.measure_env_rates)
    prices env steps on an engine no finished run has measured. ``reused``: phases the run will copy
    from a sibling run (shared_phases.py), which cost it nothing."""
    needs_images = get_method(method).trainer().needs_images
    kind = "image" if needs_images else "state"
    out = Estimate(0.0, reused=list(reused))
    env_step_s = rates.env_step_s.get(backend, {}).get(kind)
    if env_step_s is None:
        if not env_rates or not env_rates.get(kind):
            raise ValueError(f"no env rate for backend {backend!r} ({kind}): no finished run measured one; "
                             f"pass env_rates from measure_env_rates")
        env_step_s = 1.0 / env_rates[kind]
        out.unmeasured.append(f"{backend}'s env steps" + (" with the image" if needs_images else ""))
    episodes = preset.eval_episodes if eval_episodes is None else eval_episodes
    for phase in run_phases(method, preset, eval_episodes, task):
        if phase["phase"] in reused:
            continue
        measured = rates.phase_s.get(method, {}).get(phase["phase"])
        if measured is not None and "env_steps_per_episode" in measured:
            phase = {**phase, "env_steps": episodes * measured["env_steps_per_episode"]}
        out.seconds += phase["env_steps"] * env_step_s
        unit, count = work_units(phase)
        if measured is not None and measured["unit"] == unit:
            out.seconds += count * measured["seconds"]
        elif unit == "update":
            isolated = sum(n / UPDATE_RATES.get(k, 100.0) for k, n in phase["updates"].items())
            out.seconds += rates.machine_factor * isolated
            out.unmeasured.append(f"{method}'s {phase['phase']}")
    return out


def leave_one_out(runs_dir) -> list[dict]:
    """Each finished run under ``runs_dir`` predicted from the others only, on its own CPU (its
    recorded probe): the estimate's error on runs it has not seen (docs/results/speed.md reports it)."""
    rows = []
    for folder in iter_run_dirs(runs_dir):
        if (found := finished_run(folder)) is None:
            continue
        config, timings = found
        actual = sum(float(t.get("wall_s") or 0) for t in timings.values())
        if actual <= 0:
            continue
        try:
            preset = preset_from_dict(config["preset"])
            others = measure_rates(runs_dir, [folder]).scaled(run_probe(config) / REFERENCE_PROBE_S)
            estimate = estimate_run(config["method"], config["backend"], preset, others, task=config.get("task"))
        except (KeyError, ValueError) as exc:  # a method or engine no other run measured
            rows.append({"run": str(folder), "method": config.get("method"), "backend": config.get("backend"),
                         "actual_s": actual, "estimate_s": None, "note": str(exc)})
            continue
        rows.append({"run": str(folder), "method": config["method"], "backend": config["backend"],
                     "task": config.get("task"), "actual_s": actual, "estimate_s": estimate.seconds,
                     "ratio": estimate.seconds / actual, "note": estimate.note().strip(" ()")})
    return rows


def format_duration(seconds: float) -> str:
    """``42 s``, ``18 min``, ``2.5 h``: an estimate's precision."""
    seconds = int(round(seconds))
    if seconds < 90:
        return f"{seconds} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def main(argv=None) -> int:
    """``python -m ifig_bench.experiment.estimates RUNS_DIR [OUT.json]``: the rates of the finished
    runs under RUNS_DIR, written to OUT.json (default: this module's measured_rates.json)."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or len(argv) > 2:
        print(main.__doc__, file=sys.stderr)
        return 2
    runs_dir = Path(argv[0])
    out = Path(argv[1]) if len(argv) > 1 else RATES_FILE
    rates = measure_rates(runs_dir)
    if not rates.phase_s:
        print(f"no finished runs under {str(runs_dir)!r}", file=sys.stderr)
        return 1
    rates.sources = [f"{runs_dir.as_posix()}: {rates.sources[0].split(': ', 1)[1]}"]
    table = {**rates.to_dict(), "reference_probe_s": REFERENCE_PROBE_S}  # the CPU its seconds are on
    out.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"wrote {out}: {sum(len(p) for p in rates.phase_s.values())} method phases, "
          f"{len(rates.env_step_s)} engines")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
