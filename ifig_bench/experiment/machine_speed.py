"""How fast this CPU is, as one number: the CPU time of one gradient step of a fixed small MLP.

The runner's wall-clock estimates (estimates.py) are rates measured in finished runs, and a rate
measured on one CPU is wrong on another: session 20's machine (an AMD EPYC with AVX2 only, 2.0 GHz)
ran GT Hier's PyBullet controller at 22 env steps/s where the committed runs, made on a CPU with
AVX512, had 68, so every estimate was about 3x too short. Each run therefore records this probe in
its config.json (``machine``), the rates are brought to one reference CPU when they are measured,
and an estimate is scaled by the probe of the machine it is made on.

The probe is CPU time (``time.thread_time``), not wall-clock, so it measures the CPU rather than how
busy it is: the rates themselves carry the load their runs ran under. One torch thread, about
0.6 s of CPU on session 20's machine. Even CPU time is not steady on a shared VM: on session 20-21's
machine single readings ranged 1.9-4.7 ms, slow ones coming in streaks of seconds, while 50 readings
taken with two runs going spanned 2.0-2.4 ms. Since other work only ever adds time, the probe this
machine is credited with is the fastest reading taken since it booted: every process adds its reading
to a small file (:func:`probe_memory_path`), keyed by the kernel's boot id and the CPU model, and
uses the minimum (:func:`this_cpu_probe`). No library offers
a CPU speed figure that predicts torch's small-matrix throughput (clock speed and core count do
not: vector width matters as much), hence this hand-written one.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import time
from pathlib import Path

from ifig_bench.files import atomic_write_json

#: The probe on the CPU that the committed runs without a probe (sessions 1-19) ran on. Those runs
#: recorded none, so it is inferred: session 20's two robosuite GT Flat + goal runs took 2.53x the
#: wall-clock those runs' rates predicted, and the probe logged while they ran had a median of
#: 2.295 ms (docs/results/speed.md, "The estimate on another CPU").
REFERENCE_PROBE_S = 2.295e-3 / 2.535
#: The probe's workload: one gradient step of a 256-256 MLP on a batch of 64 (GT Flat's and GT
#: Hier's networks, their batch size); the best of many short repeats, since other work sharing the
#: CPU only ever adds time (15 x 10 steps: 3.7-4.0 ms on session 20's machine under load, where 3 x 40
#: varied from 3.5 to 6.4 ms).
PROBE_ITERATIONS = 10
PROBE_REPEATS = 15


def probe_seconds(iterations: int = PROBE_ITERATIONS, repeats: int = PROBE_REPEATS) -> float:
    """CPU seconds per gradient step of the probe's MLP (best of ``repeats``), with one torch thread."""
    import torch
    from torch import nn

    # nn.Linear initialises from torch's global generator: fork it, or a run's random stream (and so
    # its results) would depend on whether the probe ran before it
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        net = nn.Sequential(nn.Linear(20, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        generator = torch.Generator().manual_seed(0)
        parameters = list(net.parameters())
        x, y = torch.randn(64, 20, generator=generator), torch.randn(64, 1, generator=generator)
        best = float("inf")
        for _ in range(repeats):
            start = time.thread_time()
            for _ in range(iterations):
                loss = ((net(x) - y) ** 2).mean()
                gradients = torch.autograd.grad(loss, parameters)
                with torch.no_grad():  # a plain gradient step: torch.optim's first step imports for seconds
                    for parameter, gradient in zip(parameters, gradients):
                        parameter.sub_(1e-3 * gradient)
            best = min(best, (time.thread_time() - start) / iterations)
        return best
    finally:
        torch.set_num_threads(threads)


#: Readings a process takes when this boot has none remembered yet (their minimum is the reading).
FIRST_READINGS = 3
#: Readings remembered per boot, newest kept.
REMEMBERED_READINGS = 64


def probe_memory_path() -> Path:
    """Where this machine's probe readings are remembered: ``$IFIG_BENCH_CACHE`` if set, else
    ``$XDG_CACHE_HOME/ifig_bench`` (``~/.cache/ifig_bench``), file ``cpu_probe.json``."""
    root = os.environ.get("IFIG_BENCH_CACHE")
    if not root:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ifig_bench"
    return Path(root) / "cpu_probe.json"


def boot_key() -> str:
    """This boot of this machine: the kernel's boot id (Linux) and the CPU model. A machine moved to
    another host reboots, so readings never outlive the hardware they were taken on."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        boot = f"{platform.node()}-no-boot-id"
    return f"{boot} {cpu_model()}"


def remembered_readings(path: Path | None = None, key: str | None = None) -> list[float]:
    """The probe readings remembered for this boot (an unreadable or foreign file counts as none)."""
    path, key = path or probe_memory_path(), key or boot_key()
    try:
        memory = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(memory, dict) or memory.get("boot") != key:
        return []
    return [float(r) for r in memory.get("readings", []) if isinstance(r, (int, float)) and r > 0]


def remember_reading(reading: float, path: Path | None = None, key: str | None = None) -> list[float]:
    """Add ``reading`` to this boot's remembered readings (another boot's are dropped) and return them
    all. Written atomically; two processes writing at once lose at most one reading, which only makes
    the minimum a little less tight. A file that cannot be written is skipped: the reading still counts."""
    path, key = path or probe_memory_path(), key or boot_key()
    readings = (remembered_readings(path, key) + [float(reading)])[-REMEMBERED_READINGS:]
    try:
        atomic_write_json(path, {"boot": key, "readings": readings})
    except OSError:
        pass
    return readings


@functools.cache
def this_cpu_probe() -> float:
    """This CPU's probe: the fastest reading remembered since boot, this process's included (it takes
    :data:`FIRST_READINGS` when the boot has none yet, else one). Measured once per process, so the
    estimates a process makes agree."""
    remembered = remembered_readings()
    reading = min(probe_seconds() for _ in range(1 if remembered else FIRST_READINGS))
    return min(remember_reading(reading))


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else platform.processor() or platform.machine())."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe_machine(probe_s: float | None = None) -> dict:
    """What a run's config.json records of its machine: the CPU and the probe."""
    return {"cpu": cpu_model(), "probe_s": this_cpu_probe() if probe_s is None else probe_s}


def run_probe(config: dict) -> float:
    """The probe a run's config.json recorded, or :data:`REFERENCE_PROBE_S` for a run made before
    runs recorded one."""
    probe = (config.get("machine") or {}).get("probe_s")
    return float(probe) if probe else REFERENCE_PROBE_S
