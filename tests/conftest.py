"""Shared fixtures and the cross-engine report printed at the end of a test run."""

from __future__ import annotations

import collections

import pytest

import backends  # noqa: F401  (sets MUJOCO_GL=egl before any test module imports mujoco)

#: Figures the conformance tests measure per backend, printed side by side after the run.
CONFORMANCE_REPORT: dict[str, dict[str, str]] = collections.defaultdict(dict)


@pytest.fixture
def report():
    """``report(backend, quantity, value)`` records a figure for the end-of-run table."""

    def record(backend: str, quantity: str, value) -> None:
        CONFORMANCE_REPORT[quantity][backend] = value if isinstance(value, str) else f"{value:.4g}"

    return record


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
