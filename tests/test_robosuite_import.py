"""Importing and using the robosuite backend keeps robosuite's warnings about what this suite does
not use (robosuite_models, mink's whole-body IK, a private macro file) out of the terminal, and
only those."""

from __future__ import annotations

import subprocess
import sys

#: Import the backend, make an env on it and step it, then log through robosuite's own logger
#: (warnings included): those messages must still show.
SCRIPT = """
import logging
import gymnasium as gym
import backends.robosuite_backend as backend
from ifig_bench.env import ENV_ID
env = gym.make(ENV_ID, task="single", backend="robosuite", include_image=False)
env.reset(seed=0)
env.step([0.1, 0.0])
env.close()
log = logging.getLogger(backend.ROBOSUITE_LOGGER)
log.error("another robosuite message")
log.error("It is recommended to read the manual")
log.error("To setup, run: python somewhere.py")
"""


def test_only_the_warnings_about_unused_parts_are_filtered():
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "robosuite_models" not in result.stderr and "mink" not in result.stderr
    assert "macro" not in result.stderr, result.stderr
    assert "robosuite WARNING" not in result.stderr, result.stderr
    for kept in ("another robosuite message", "It is recommended to read the manual",
                 "To setup, run: python somewhere.py"):
        assert kept in result.stderr
