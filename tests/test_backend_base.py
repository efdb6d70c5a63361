"""BackendBase's template methods, on a backend with no engine: a hand that is wherever it is
commanded and pucks that never move. The real engines run the same guards in the conformance
suite (test_conformance.py); this checks what a fourth engine gets for free and what it must write."""

from __future__ import annotations

import numpy as np
import pytest

from backends.base import Backend, BackendBase
from tasks import spec
from tasks.layout import Layout

LAYOUT = {"hand": [0.0, 0.42], "blue": [-0.1, 0.6], "landmark": [0.1, 0.6]}


class Kinematic(BackendBase):
    name = "kinematic"

    def __init__(self, task: str, render: bool = True):
        super().__init__(task, render)
        self.positions = {}
        self.placed = self.released = 0

    def _place(self, layout):
        self.placed += 1
        self.positions = {name: np.array(layout.position(name), dtype=float) for name in layout.positions}

    def _step(self, hand_target_xy):
        self.positions["hand"] = np.array(hand_target_xy, dtype=float)

    def _hand_point(self):
        return np.array([*self.positions["hand"], 0.1])

    def _puck_pose(self, puck):
        return np.array([*self.positions[puck], spec.puck_rest_height()]), 1.0

    def _landmark_xy(self, landmark):
        return self.positions[landmark]

    def _draw(self, width, height):
        return np.zeros((height, width, 3), np.uint8)

    def _release(self):
        self.released += 1

    def describe(self):
        return {"engine": "none"}


def test_a_subclass_missing_hooks_fails_at_construction_naming_them():
    class Incomplete(BackendBase):
        name = "incomplete"

        def _step(self, hand_target_xy):
            pass

    with pytest.raises(TypeError, match=r"Incomplete does not implement _draw, _hand_point, _landmark_xy, _place, "
                                        r"_puck_pose, _release, describe"):
        Incomplete("single")

    class Nameless(Kinematic):
        name = None

    with pytest.raises(TypeError, match=r"Nameless does not implement name"):
        Nameless("single")


def test_templates_check_then_call_the_hook():
    backend = Kinematic("single", render=True)
    assert isinstance(backend, Backend)
    with pytest.raises(ValueError, match="'multi' layout cannot be set on a 'single' backend"):
        backend.set_layout(Layout.from_positions("multi", {"hand": [0, 0.42], "blue": [-0.1, 0.6],
                                                           "green": [0.1, 0.6]}))
    assert backend.placed == 0
    backend.set_layout(Layout.from_positions("single", LAYOUT))
    backend.step(np.array([0.05, 0.5]))
    state = backend.state()
    np.testing.assert_array_equal(state.vector("single"), [0.05, 0.5, -0.1, 0.6, 0.1, 0.6])
    assert state.puck_tilts == {"blue": 0.0} and state.hand_height == 0.1 and state.fault() is None
    assert backend.render().shape == (spec.CAMERA.height, spec.CAMERA.width, 3)
    assert backend.render(32, 16).shape == (16, 32, 3)
    with pytest.raises(ValueError, match="render size must be positive"):
        backend.render(0, 16)


def test_render_false_refuses_to_render():
    with pytest.raises(RuntimeError, match="kinematic backend was built with render=False"):
        Kinematic("single", render=False).render()


def test_close_releases_once_and_then_every_call_fails():
    backend = Kinematic("single")
    backend.set_layout(Layout.from_positions("single", LAYOUT))
    backend.close()
    backend.close()
    backend.__del__()
    assert backend.released == 1
    for call in (lambda: backend.set_layout(Layout.from_positions("single", LAYOUT)),
                 lambda: backend.step(np.zeros(2)), backend.state, backend.render):
        with pytest.raises(RuntimeError, match=r"the kinematic backend is closed: \w+\(\) after close\(\)"):
            call()


def test_an_unknown_task_fails_before_anything_is_built():
    with pytest.raises(ValueError):
        Kinematic("triple")
