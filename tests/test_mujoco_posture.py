"""MuJoCo's null-space posture spring (backends/mujoco_posture.py), on the real engine.

The conformance suite checks what it is for (a state's picture does not depend on the route, the
hand still tracks its command); these tests pin how: the torque never acts on the hand, it holds
the rest posture where the arm was calibrated, and it brings the arm back to one posture after
a detour.
"""

from __future__ import annotations

import numpy as np
import pytest

from backends.mujoco_backend import MujocoBackend
from tasks import spec
from tasks.layout import Layout


@pytest.fixture(scope="module")
def backend():
    backend = MujocoBackend("single", render=False)
    yield backend
    backend.close()


def _layout(hand):
    return Layout.from_positions("single", {"hand": hand, "blue": [-0.15, 0.66], "landmark": [0.15, 0.5]})


def _arm_qpos(backend) -> np.ndarray:
    return backend.data.qpos[backend._posture.qpos_index].copy()


@pytest.mark.parametrize("hand", [[0.0, 0.55], [-0.2, 0.45], [0.2, 0.74]])
def test_the_torque_moves_no_part_of_the_hand(backend, hand):
    """J tau = 0: the torque lies in the null space of the hand's Jacobian, so it exerts no static
    force or moment on the hand (the weld alone sets the hand)."""
    backend.set_layout(_layout([0.0, 0.6]))
    backend.step(np.array(hand))  # mid-motion, away from the rest posture
    posture = backend._posture
    torque = posture.torque(backend.data)
    assert np.linalg.norm(torque) > 1e-3, "a posture away from rest should get a torque"
    assert np.linalg.norm(posture.hand_jacobian(backend.data) @ torque) < 1e-9 * np.linalg.norm(torque)


def test_the_rest_posture_needs_no_torque(backend):
    centre = [(spec.HAND_WORKSPACE.x_min + spec.HAND_WORKSPACE.x_max) / 2,
              (spec.HAND_WORKSPACE.y_min + spec.HAND_WORKSPACE.y_max) / 2]
    backend.set_layout(_layout(centre))
    assert np.abs(_arm_qpos(backend) - backend._posture.rest).max() < 1e-3
    assert np.linalg.norm(backend._posture.torque(backend.data)) < 0.05


def test_a_hand_position_ends_in_one_posture_whatever_the_route(backend):
    """The arm's joints after a reset at a hand position and after the hand was driven there from
    12 cm away: without the spring they differ by 0.04 rad here (the elbow's swivel; 2.5e-5 with it)."""
    target = np.array([0.05, 0.6])
    backend.set_layout(_layout(target))
    for _ in range(10):
        backend.step(target)
    direct = _arm_qpos(backend)
    backend.set_layout(_layout([-0.07, 0.6]))
    for waypoint in np.linspace([-0.07, 0.6], target, 7)[1:]:
        backend.step(waypoint)
    for _ in range(10):
        backend.step(target)
    assert np.linalg.norm(backend.state().positions["hand"] - target) < spec.HAND_TRACKING_TOLERANCE
    assert np.abs(_arm_qpos(backend) - direct).max() < 0.01


def test_the_run_records_the_spring(backend):
    posture = backend.describe()["posture"]
    assert posture["stiffness"] > 0 and posture["update_substeps"] >= 1
