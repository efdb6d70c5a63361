"""Speed suite fixtures: every figure carries the facts that explain it in ``extra_info``.

Every benchmark's extra_info has: ``subject`` (ifig_bench | raw | stock | learner),
``operation``, ``engine`` and ``engine_version``, ``sim_seconds_per_call``,
``env_steps_per_call``, ``frames_per_call``, and for engine rows dt, substeps, image size and
render settings. ``python -m ifig_bench speed --json FILE`` turns a --benchmark-json file
into the README's table.
"""

from __future__ import annotations

import os
import platform

import pytest

import backends  # noqa: F401  (sets MUJOCO_GL=egl before any test module imports mujoco)
from backends.registry import available_backends


def pytest_benchmark_update_machine_info(config, machine_info):
    import mujoco
    import numpy
    import pybullet
    import torch

    machine_info["cpu_count"] = os.cpu_count()
    machine_info["platform"] = platform.platform()
    machine_info["mujoco_gl"] = os.environ.get("MUJOCO_GL", "egl (ifig_bench default)")
    machine_info["libraries"] = {
        "mujoco": mujoco.__version__,
        "pybullet": getattr(pybullet, "__version__", "3.2.7"),
        "numpy": numpy.__version__,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
    }


@pytest.fixture(autouse=True)
def runner_threads():
    """Every benchmark runs at the runner's torch thread count (1 unless IFIG_TORCH_THREADS says
    otherwise), as a run does."""
    import torch

    from ifig_bench.experiment.runner import TORCH_THREADS

    previous = torch.get_num_threads()
    torch.set_num_threads(TORCH_THREADS)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(params=available_backends())
def backend_name(request):
    return request.param
