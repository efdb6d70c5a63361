"""Layout sampling and validation, and the fixed evaluation sets."""

import collections

import numpy as np
import pytest

from tasks import spec
from tasks.evaluation_set import evaluation_set, generate_evaluation_set
from tasks.goals import infeasibility, sample_episode
from tasks.instructions import instruction_set
from tasks.layout import Layout, layout_problem, sample_layout


@pytest.mark.parametrize("task", ["single", "multi"])
def test_sampled_layouts_obey_the_spec(task):
    rng = np.random.default_rng(0)
    definition = spec.get_task(task)
    for _ in range(300):
        layout = sample_layout(task, rng)
        assert layout_problem(layout) is None
        p = layout.positions
        a, b = definition.objects
        assert np.linalg.norm(p[a] - p[b]) >= spec.MIN_OBJECT_SEPARATION
        for obj in definition.objects:
            assert definition.sampling_regions[obj].contains(p[obj])
        for puck in definition.pucks:
            assert np.linalg.norm(p["hand"] - p[puck]) >= spec.HAND_PUCK_CLEARANCE
        assert spec.HAND_WORKSPACE.contains(p["hand"])
    if task == "multi":
        assert spec.get_task("multi").sampling_regions["blue"] is spec.WEST_HALF


def test_same_seed_same_episode_different_seed_different():
    a = sample_episode("multi", np.random.default_rng(5))
    b = sample_episode("multi", np.random.default_rng(5))
    c = sample_episode("multi", np.random.default_rng(6))
    assert a == b and a != c


def test_layout_round_trips_through_dict():
    layout = sample_layout("single", np.random.default_rng(1))
    assert Layout.from_positions("single", layout.to_dict()) == layout
    assert layout.state_vector().shape == (6,)


@pytest.mark.parametrize(
    "positions, message",
    [
        ({"hand": [0.0, 0.42], "blue": [-0.05, 0.6]}, "do not match task 'single'"),
        ({"hand": [0.0, 0.42], "blue": [-0.05, 0.6], "green": [0.1, 0.6]}, "do not match task 'single'"),
        ({"hand": [0.5, 0.42], "blue": [-0.05, 0.6], "landmark": [0.1, 0.6]},
         "hand [0.5, 0.42] is outside the hand workspace"),
        ({"hand": [0.0, 0.42], "blue": [-0.3, 0.6], "landmark": [0.1, 0.6]}, "blue [-0.3, 0.6] is outside its region"),
        ({"hand": [0.0, 0.42], "blue": [0.05, 0.6], "landmark": [0.1, 0.6]}, "at least 0.1 m apart"),
        ({"hand": [0.0, 0.58], "blue": [0.0, 0.6], "landmark": [0.15, 0.6]}, "from the blue puck"),
        ({"hand": [0.0, "x"], "blue": [0.0, 0.6], "landmark": [0.15, 0.6]}, None),
        ({"hand": [0.0, float("nan")], "blue": [0.0, 0.6], "landmark": [0.15, 0.6]}, "two finite numbers"),
    ],
)
def test_invalid_explicit_layouts_are_named(positions, message):
    with pytest.raises(ValueError) as err:
        Layout.from_positions("single", positions)
    if message:
        assert message in str(err.value)


def test_multi_layout_pucks_must_be_in_their_halves():
    with pytest.raises(ValueError, match="green .* outside its region"):
        Layout.from_positions("multi", {"hand": [0.0, 0.42], "blue": [-0.1, 0.6], "green": [-0.1, 0.72]})


@pytest.mark.parametrize("task", ["single", "multi"])
def test_evaluation_set_is_fixed_balanced_and_feasible(task):
    episodes = evaluation_set(task)
    assert len(episodes) == spec.EVAL_SET_SIZE
    counts = collections.Counter(e.instruction for e in episodes)
    assert set(counts) == set(instruction_set(task))
    assert max(counts.values()) - min(counts.values()) <= 1
    for e in episodes:
        assert layout_problem(e.layout) is None and infeasibility(e.instruction, e.layout) is None
    assert [e.index for e in episodes] == list(range(spec.EVAL_SET_SIZE))


@pytest.mark.parametrize("task", ["single", "multi"])
def test_stored_evaluation_set_regenerates_bit_identically(task):
    stored = evaluation_set(task)
    regenerated = generate_evaluation_set(task)
    assert [(e.layout, e.instruction) for e in stored] == [(e.layout, e.instruction) for e in regenerated]
