"""GT Hier's "target" goal form (gt_hier.TargetGoals): the high level picks one movable object and
its target; the controller gets a goal of its own training kind (moved_goal) toward it."""

from __future__ import annotations

import numpy as np
import pytest

from ifig_bench.experiment.fingerprint import configuration_fingerprint
from ifig_bench.methods.gt_hier import HAND_BEHIND_PUCK, GTHierConfig, GTHierTrainer, TargetGoals, moved_goal
from ifig_bench.methods.state_coordinates import denormalise, normalise

# metres: hand, blue puck, landmark (the single task's scene order)
STATE = np.array([0.0, 0.45, 0.05, 0.60, -0.10, 0.65])


def _metres(goal):
    return denormalise(goal).reshape(-1, 2)  # hand, blue


def _action(dx, dy, entity, n=2):
    scores = -np.ones(n)
    scores[entity] = 1.0
    return np.array([dx, dy, *scores], np.float32)


def test_a_puck_target_within_reach_gives_the_controller_its_push_goal():
    goals = TargetGoals("single", reach=0.3, max_step=0.15, anchor="current")
    goal = _metres(goals(normalise(STATE), _action(0.0, 1 / 3, entity=1)))  # blue 10 cm North
    np.testing.assert_allclose(goal[1], [0.05, 0.70], atol=1e-6)
    np.testing.assert_allclose(goal[0], [0.05, 0.70 - HAND_BEHIND_PUCK], atol=1e-6)  # the hand behind it
    expected = moved_goal(STATE, "single", 1, np.array([0.0, 0.10]))
    np.testing.assert_allclose(denormalise(goals(normalise(STATE), _action(0.0, 1 / 3, 1))), expected, atol=1e-6)


def test_a_far_target_is_approached_by_at_most_max_step_and_the_other_objects_stay():
    goals = TargetGoals("single", reach=0.3, max_step=0.15, anchor="current")
    goal = _metres(goals(normalise(STATE), _action(1.0, 0.0, entity=0)))  # the hand 30 cm East
    np.testing.assert_allclose(goal[0], [0.15, 0.45], atol=1e-6)
    np.testing.assert_allclose(goal[1], STATE[2:4], atol=1e-6)


def test_a_start_anchored_target_is_the_same_point_wherever_the_object_is_now():
    goals = TargetGoals("single", reach=0.3, max_step=0.15, anchor="start")
    start, action = normalise(STATE), _action(-1 / 3, 0.0, entity=0)  # the hand's target: 10 cm West of its start
    moved = STATE.copy()
    moved[0] -= 0.06  # the hand already went 6 cm West
    for now in (STATE, moved):
        np.testing.assert_allclose(_metres(goals(normalise(now), action, start=start))[0], [-0.10, 0.45], atol=1e-6)
    # the zero action brings an object back to where it started
    np.testing.assert_allclose(_metres(goals(normalise(moved), _action(0.0, 0.0, 0), start=start))[0],
                               STATE[:2], atol=1e-6)


def test_the_multi_task_has_a_score_per_puck():
    goals = TargetGoals("multi", reach=0.3, max_step=0.15)
    assert goals.action_space.shape == (2 + 3,)
    state = np.array([0.0, 0.45, -0.1, 0.6, 0.1, 0.6])  # hand, blue, green
    goal = denormalise(goals(normalise(state), _action(0.0, -1 / 3, entity=2, n=3), start=normalise(state)))
    np.testing.assert_allclose(goal[4:6], [0.1, 0.5], atol=1e-6)  # green 10 cm South
    np.testing.assert_allclose(goal[2:4], state[2:4], atol=1e-6)  # blue stays


def test_bad_anchor_form_and_a_missing_start_are_refused():
    with pytest.raises(ValueError, match="'sideways'.*current, start"):
        TargetGoals("single", 0.3, 0.15, anchor="sideways")
    with pytest.raises(ValueError, match="start"):
        TargetGoals("single", 0.3, 0.15, anchor="start")(normalise(STATE), _action(0, 0, 0))
    with pytest.raises(ValueError, match="'absolute'.*'step', 'target'"):
        GTHierConfig(high_goal_form="absolute")


def test_the_step_form_keeps_its_fingerprint_and_the_target_form_records_its_reach():
    step = GTHierConfig(high_goal_anchor="start")
    assert "high_goal_form" not in step.to_dict() and "high_target_reach" not in step.to_dict()
    target = GTHierConfig(high_goal_anchor="start", high_goal_form="target")
    assert target.to_dict()["high_goal_form"] == "target" and target.to_dict()["high_target_reach"] == 0.3
    assert configuration_fingerprint("gt-hier", step.to_dict(), None) != configuration_fingerprint(
        "gt-hier", target.to_dict(), None)
    assert isinstance(GTHierTrainer(target).goal_map("single"), TargetGoals)


def test_gt_hier_goal_picks_targets_a_step_from_where_things_are_and_zero_means_stay():
    from ifig_bench.methods import get_method

    goals = get_method("gt-hier-goal").trainer().goal_map("single")
    assert isinstance(goals, TargetGoals) and goals.anchor == "current" and goals.reach == goals.max_step == 0.15
    code = normalise(STATE)
    np.testing.assert_allclose(goals(code, np.zeros(4)), code[:4], atol=1e-6)  # nothing moves
    # the paper's GT Hier (session 11): one object's target, measured from where it started
    paper = get_method("gt-hier").trainer().goal_map("single")
    assert isinstance(paper, TargetGoals) and paper.anchor == "start" and paper.reach == 0.3


def _reference_action(dx, dy, entity, reference, movable=2, scene=3):
    moves, references = -np.ones(movable), -np.ones(scene)
    moves[entity], references[reference] = 1.0, 1.0
    return np.array([dx, dy, *moves, *references], np.float32)


def test_a_reference_anchored_target_is_a_start_position_plus_the_offset_wherever_things_are_now():
    """TASK_SPEC's goals are a start position plus an offset (x0 + D dir, x_R + D dir, x_R): with the
    reference picked by the action, each instruction asks for one constant action."""
    goals = TargetGoals("single", reach=0.3, max_step=0.15, anchor="reference")
    assert goals.action_space.shape == (2 + 2 + 3,) and goals.uses_start  # dx, dy, hand/blue, hand/blue/landmark
    start = normalise(STATE)
    # "blue EAST of the landmark": the landmark's start plus 10 cm East, wherever blue is now
    east_of_landmark = _reference_action(1 / 3, 0.0, entity=1, reference=2)
    moved = STATE.copy()
    moved[2:4] = [0.02, 0.63]
    for now in (STATE, moved):
        np.testing.assert_allclose(_metres(goals(normalise(now), east_of_landmark, start=start))[1], [0.0, 0.65],
                                   atol=1e-6)
    # the moved object as its own reference is the start anchor: "blue NORTH" (SELF)
    north = _reference_action(0.0, 1 / 3, entity=1, reference=1)
    np.testing.assert_allclose(goals(normalise(moved), north, start=start),
                               TargetGoals("single", 0.3, 0.15, anchor="start")(
                                   normalise(moved), _action(0.0, 1 / 3, 1), start=start), atol=1e-6)
    with pytest.raises(ValueError, match="reference-anchored target needs the episode's first code"):
        goals(start, north)


def test_a_reference_in_the_multi_task_can_be_the_other_puck():
    goals = TargetGoals("multi", reach=0.3, max_step=0.15, anchor="reference")
    assert goals.action_space.shape == (2 + 3 + 3,)
    state = np.array([0.0, 0.45, -0.1, 0.6, 0.1, 0.6])  # hand, blue, green
    # "green SOUTH of blue": blue's start plus 10 cm South; green, 20 cm away, gets a 15 cm step toward it
    goal = denormalise(goals(normalise(state), _reference_action(0.0, -1 / 3, 2, 1, movable=3), start=normalise(state)))
    step = np.array([-0.2, -0.1]) * 0.15 / np.hypot(0.2, 0.1)
    np.testing.assert_allclose(goal[4:6], state[4:6] + step, atol=1e-6)
    np.testing.assert_allclose(goal[2:4], state[2:4], atol=1e-6)  # blue stays


def test_the_reference_anchor_is_only_a_target_forms():
    with pytest.raises(ValueError, match="'reference' is not one of 'current', 'start' \\(high_goal_form 'step'\\)"):
        GTHierConfig(high_goal_anchor="reference")
    config = GTHierConfig(high_goal_anchor="reference", high_goal_form="target")
    assert config.to_dict()["high_goal_anchor"] == "reference"
    assert GTHierTrainer(config).goal_map("multi").action_space.shape == (8,)


def test_a_hand_reach_scales_the_hands_targets_only():
    goals = TargetGoals("single", reach=0.3, max_step=0.15, anchor="start", hand_reach=0.15)
    start = normalise(STATE)
    hand = _metres(goals(start, _action(2 / 3, 0.0, entity=0), start=start))  # the hand 10 cm East
    np.testing.assert_allclose(hand[0], STATE[0:2] + [0.10, 0.0], atol=1e-6)
    np.testing.assert_allclose(hand[1], STATE[2:4], atol=1e-6)  # the puck stays
    plain = TargetGoals("single", reach=0.3, max_step=0.15, anchor="start")
    np.testing.assert_allclose(_metres(plain(start, _action(1 / 3, 0.0, entity=0), start=start))[0], hand[0], atol=1e-6)
    # a puck's target keeps the full reach: 1/3 of 0.3 m North, as without a hand reach
    np.testing.assert_allclose(goals(start, _action(0.0, 1 / 3, entity=1), start=start),
                               plain(start, _action(0.0, 1 / 3, entity=1), start=start), atol=1e-6)


def test_a_hand_reach_is_recorded_only_when_set_and_refused_when_bad():
    target = GTHierConfig(high_goal_anchor="start", high_goal_form="target")
    assert "high_hand_reach" not in target.to_dict()  # the fingerprint of the runs made before it
    config = GTHierConfig(high_goal_anchor="start", high_goal_form="target", high_hand_reach=0.15)
    assert config.to_dict()["high_hand_reach"] == 0.15
    assert GTHierTrainer(config).goal_map("single").hand_reach == 0.15
    assert configuration_fingerprint("gt-hier", config.to_dict(), None) != configuration_fingerprint(
        "gt-hier", target.to_dict(), None)
    for bad in (0, -0.1, True, "far"):
        with pytest.raises(ValueError, match=f"high_hand_reach {bad!r} is neither None nor a positive number"):
            GTHierConfig(high_goal_anchor="start", high_goal_form="target", high_hand_reach=bad)
    with pytest.raises(ValueError, match="high_hand_reach 0.15 needs high_goal_form 'target', got 'step'"):
        GTHierConfig(high_hand_reach=0.15)
