"""Importing the robosuite backend keeps robosuite's two warnings about robots this suite does
not use (robosuite_models, mink's whole-body IK) out of the terminal, and only those two."""

from __future__ import annotations

import subprocess
import sys

#: Import the backend, then log through robosuite's own logger: that message must still show.
SCRIPT = """
import logging
import backends.robosuite_backend as backend
logging.getLogger(backend.ROBOSUITE_LOGGER).error("another robosuite message")
"""


def test_only_the_two_unused_robot_warnings_are_filtered():
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "robosuite_models" not in result.stderr and "mink" not in result.stderr
    assert "another robosuite message" in result.stderr
