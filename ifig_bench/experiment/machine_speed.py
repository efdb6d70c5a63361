"""How fast this CPU is, as one number: the CPU time of one gradient step of a fixed small MLP.

The runner's wall-clock estimates (estimates.py) are rates measured in finished runs, and a rate
measured on one CPU is wrong on another: session 20's machine (an AMD EPYC with AVX2 only, 2.0 GHz)
ran GT Hier's PyBullet controller at 22 env steps/s where the committed runs, made on a CPU with
AVX512, had 68, so every estimate was about 3x too short. Each run therefore records this probe in
its config.json (``machine``), the rates are brought to one reference CPU when they are measured,
and an estimate is scaled by the probe of the machine it is made on.

The probe is CPU time (``time.thread_time``), not wall-clock, so it measures the CPU rather than how
busy it is: the rates themselves carry the load their runs ran under. One torch thread, about
0.6 s of CPU on session 20's machine. No library offers
a CPU speed figure that predicts torch's small-matrix throughput (clock speed and core count do
not: vector width matters as much), hence this hand-written one.
"""

from __future__ import annotations

import functools
import platform
import time
from pathlib import Path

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


@functools.cache
def this_cpu_probe() -> float:
    """:func:`probe_seconds`, measured once per process: the estimates a process makes agree."""
    return probe_seconds()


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
