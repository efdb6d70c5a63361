"""Goal semantics, feasibility, reward, success and error on hand-computed layouts."""

import numpy as np
import pytest

from tasks import spec
from tasks.goals import check_feasible, feasible_instructions, goals, infeasibility
from tasks.layout import Layout
from tasks.scoring import distances, error_cm, is_success, reward

D = spec.GOAL_DISTANCE

SINGLE = Layout.from_positions("single", {"hand": [0.0, 0.42], "blue": [-0.05, 0.60], "landmark": [0.10, 0.60]})
MULTI = Layout.from_positions("multi", {"hand": [0.0, 0.42], "blue": [-0.10, 0.55], "green": [0.10, 0.62]})


@pytest.mark.parametrize(
    "instruction, expected",
    [
        ("BLUE NORTH SELF", (-0.05, 0.60 + D)),
        ("BLUE SOUTH SELF", (-0.05, 0.60 - D)),
        ("BLUE EAST SELF", (-0.05 + D, 0.60)),
        ("BLUE WEST SELF", (-0.05 - D, 0.60)),
        ("BLUE ON LANDMARK", (0.10, 0.60)),
        ("BLUE NORTH LANDMARK", (0.10, 0.60 + D)),
        ("BLUE SOUTH LANDMARK", (0.10, 0.60 - D)),
        ("BLUE EAST LANDMARK", (0.10 + D, 0.60)),
        ("BLUE WEST LANDMARK", (0.10 - D, 0.60)),
        # start 0.15 West of the landmark: NEAR is D from it on the same side, AWAY is 0.15 + D.
        ("BLUE NEAR LANDMARK", (0.10 - D, 0.60)),
        ("BLUE AWAY LANDMARK", (0.10 - 0.15 - D, 0.60)),
        ("ARM NORTH SELF", (0.0, 0.42 + D)),
        ("ARM EAST SELF", (D, 0.42)),
    ],
)
def test_single_task_goals(instruction, expected):
    g = goals(instruction, SINGLE)
    moved = "hand" if instruction.startswith("ARM") else "blue"
    np.testing.assert_allclose(g[moved], expected, atol=1e-12)
    assert set(g) == ({"hand", "blue"} if moved == "hand" else {"blue"})  # the landmark is never scored
    if moved == "hand":
        np.testing.assert_allclose(g["blue"], SINGLE.position("blue"))  # other pucks stay


def test_multi_task_relative_goals_and_stay_goals():
    offset = MULTI.position("blue") - MULTI.position("green")
    u = offset / np.linalg.norm(offset)
    g = goals("BLUE NEAR GREEN", MULTI)
    np.testing.assert_allclose(g["blue"], MULTI.position("green") + D * u)
    np.testing.assert_allclose(g["green"], MULTI.position("green"))
    g = goals("GREEN AWAY BLUE", MULTI)
    np.testing.assert_allclose(g["green"], MULTI.position("blue") + (np.linalg.norm(offset) + D) * -u)
    np.testing.assert_allclose(g["blue"], MULTI.position("blue"))
    g = goals("GREEN NORTH BLUE", MULTI)
    np.testing.assert_allclose(g["green"], MULTI.position("blue") + [0.0, D])
    g = goals("ARM SOUTH SELF", MULTI)
    assert set(g) == {"hand", "blue", "green"}


def test_feasibility_rules():
    # Goal outside the puck region: blue at y 0.60 moved North of a landmark at y 0.70 -> 0.80.
    high = Layout.from_positions("single", {"hand": [0.0, 0.42], "blue": [-0.05, 0.55], "landmark": [0.10, 0.70]})
    assert "outside the puck region" in infeasibility("BLUE NORTH LANDMARK", high)
    # Arm goal outside the hand workspace.
    low = Layout.from_positions("single", {"hand": [0.0, 0.42], "blue": [-0.05, 0.60], "landmark": [0.10, 0.60]})
    assert "outside the hand workspace" in infeasibility("ARM SOUTH SELF", low)
    # NEAR needs more than D + margin between the puck and the reference.
    close = Layout.from_positions("single", {"hand": [0.0, 0.42], "blue": [0.0, 0.60], "landmark": [0.12, 0.60]})
    assert "NEAR" in infeasibility("BLUE NEAR LANDMARK", close)
    assert infeasibility("BLUE NEAR LANDMARK", SINGLE) is None  # 0.15 > 0.13
    # Nearly-done instructions are not offered (spec 1.1): blue starts 2 cm from its goal.
    done = Layout.from_positions("single", {"hand": [0.0, 0.42], "blue": [0.0, 0.60], "landmark": [0.12, 0.60]})
    assert "nearly done" in infeasibility("BLUE WEST LANDMARK", done)
    # Arm goal inside a puck.
    arm = Layout.from_positions("multi", {"hand": [-0.10, 0.45], "blue": [-0.10, 0.55], "green": [0.10, 0.62]})
    assert "from the blue puck" in infeasibility("ARM NORTH SELF", arm)
    # Two puck goals on top of each other: blue 0.10 East of itself onto where green stays.
    crowd = Layout.from_positions("multi", {"hand": [0.0, 0.42], "blue": [-0.04, 0.60], "green": [0.06, 0.60]})
    assert "goals are" in infeasibility("BLUE EAST SELF", crowd)


def test_check_feasible_error_names_reason_and_alternatives():
    with pytest.raises(ValueError) as err:
        check_feasible("ARM SOUTH SELF", SINGLE)
    assert "'ARM SOUTH SELF' is infeasible" in str(err.value) and "Feasible here:" in str(err.value)
    assert all(infeasibility(i, SINGLE) is None for i in feasible_instructions(SINGLE))


def test_reward_success_and_error():
    goal_map = {"blue": np.array([0.0, 0.6]), "green": np.array([0.1, 0.6])}
    positions = {"blue": np.array([0.03, 0.64]), "green": np.array([0.1, 0.61]), "hand": np.zeros(2)}
    dist = distances(positions, goal_map)
    assert dist == pytest.approx({"blue": 0.05, "green": 0.01})
    assert reward(dist) == pytest.approx(-0.06)
    assert error_cm(dist) == pytest.approx(3.0)
    assert not is_success(dist)
    assert is_success({"blue": 0.025, "green": 0.0})
    assert not is_success({"blue": 0.0251, "green": 0.0})
