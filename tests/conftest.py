"""Shared fixtures and the cross-engine report printed at the end of a test run."""

from __future__ import annotations

import collections

import pytest
import torch

import backends  # noqa: F401  (sets MUJOCO_GL=egl before any test module imports mujoco)
from ifig_bench.experiment.runner import TORCH_THREADS

#: One torch thread per test process, as the runner trains (``run_one`` sets it for its runs; this
#: covers the tests that train or infer outside it): with ``-n 2`` each pytest-xdist worker has a core.
torch.set_num_threads(TORCH_THREADS)

#: Figures the conformance tests measure per backend, printed side by side after the run.
CONFORMANCE_REPORT: dict[str, dict[str, str]] = collections.defaultdict(dict)
#: The name of the ``user_properties`` entries that carry them (from pytest-xdist's workers too).
REPORT_PROPERTY = "conformance_figure"


@pytest.fixture
def report(request):
    """``report(backend, quantity, value)`` records a figure for the end-of-run table."""

    def record(backend: str, quantity: str, value) -> None:
        text = value if isinstance(value, str) else f"{value:.4g}"
        request.node.user_properties.append((REPORT_PROPERTY, (quantity, backend, text)))

    return record


def pytest_runtest_logreport(report):
    """Collects the figures where the summary is printed: in the test process, or in the main
    process of a pytest-xdist run (the workers' reports carry their user_properties there)."""
    if report.when != "call":
        return
    for name, value in report.user_properties:
        if name == REPORT_PROPERTY:
            quantity, backend, text = value
            CONFORMANCE_REPORT[quantity][backend] = text


def pytest_terminal_summary(terminalreporter):
    if not CONFORMANCE_REPORT:
        return
    backends = sorted({b for row in CONFORMANCE_REPORT.values() for b in row})  # noqa: F811  (local; the import is a side effect)
    terminalreporter.section("cross-engine conformance figures")
    width = max(len(q) for q in CONFORMANCE_REPORT) + 2
    terminalreporter.write_line("".ljust(width) + "".join(b.rjust(16) for b in backends))
    for quantity in sorted(CONFORMANCE_REPORT):
        row = CONFORMANCE_REPORT[quantity]
        terminalreporter.write_line(quantity.ljust(width) + "".join(row.get(b, "-").rjust(16) for b in backends))
