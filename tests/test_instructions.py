"""Instruction sets, parsing and the one-hot encoding (TASK_SPEC "Instructions")."""

import numpy as np
import pytest

from tasks.instructions import (
    VOCABULARY,
    Instruction,
    decode,
    encode,
    encoding_dim,
    encoding_labels,
    instruction_set,
    parse_instruction,
    slot_tokens,
)


def test_vocabulary_has_the_twelve_tokens():
    assert len(VOCABULARY) == 12 and len(set(VOCABULARY)) == 12


@pytest.mark.parametrize("task, count, dim", [("single", 15, 11), ("multi", 22, 12)])
def test_instruction_counts_and_encoding_dims(task, count, dim):
    instructions = instruction_set(task)
    assert len(instructions) == count
    assert len(set(instructions)) == count
    assert encoding_dim(task) == dim
    assert len(encoding_labels(task)) == dim


def test_slot_tokens_follow_vocabulary_order():
    assert slot_tokens("single") == (
        ("BLUE", "ARM"), ("NORTH", "SOUTH", "EAST", "WEST", "ON", "NEAR", "AWAY"), ("LANDMARK", "SELF"))
    assert slot_tokens("multi") == (
        ("BLUE", "GREEN", "ARM"), ("NORTH", "SOUTH", "EAST", "WEST", "NEAR", "AWAY"), ("BLUE", "GREEN", "SELF"))


def test_multi_set_never_sends_a_puck_across_the_other():
    texts = {i.text for i in instruction_set("multi")}
    assert "BLUE EAST GREEN" not in texts and "GREEN WEST BLUE" not in texts
    assert not any(i.relation == "ON" for i in instruction_set("multi"))


@pytest.mark.parametrize("task", ["single", "multi"])
def test_encoding_is_one_hot_per_slot_and_decodes_back(task):
    seen = set()
    for instr in instruction_set(task):
        vector = encode(instr, task)
        assert vector.dtype == np.float32 and vector.shape == (encoding_dim(task),)
        assert vector.sum() == 3.0 and set(np.unique(vector)) <= {0.0, 1.0}
        start = 0
        for slot in slot_tokens(task):
            assert vector[start : start + len(slot)].sum() == 1.0
            start += len(slot)
        assert decode(vector, task) == instr
        seen.add(vector.tobytes())
    assert len(seen) == len(instruction_set(task))  # distinct instructions, distinct codes


def test_parse_accepts_text_any_case_and_token_triples():
    expected = Instruction("BLUE", "NORTH", "GREEN")
    assert parse_instruction("BLUE NORTH GREEN", "multi") == expected
    assert parse_instruction("  blue   north green ", "multi") == expected
    assert parse_instruction(("BLUE", "NORTH", "GREEN"), "multi") == expected
    assert expected.text == "BLUE NORTH GREEN" and str(expected) == "BLUE NORTH GREEN"
    assert expected.moved_object == "blue" and expected.reference_object == "green"
    assert Instruction("ARM", "WEST", "SELF").moved_object == "hand"
    assert Instruction("ARM", "WEST", "SELF").reference_object is None


@pytest.mark.parametrize("bad", ["BLUE NORTH", "BLUE NORTH OF GREEN", "RED NORTH SELF", "BLUE EAST GREEN", 42])
def test_unknown_instruction_names_value_and_allowed(bad):
    with pytest.raises(ValueError) as err:
        parse_instruction(bad, "multi")
    message = str(err.value)
    assert repr(bad) in message and "allowed (22)" in message and "GREEN NEAR BLUE" in message


def test_instruction_from_other_task_is_rejected():
    with pytest.raises(ValueError, match="LANDMARK"):
        parse_instruction("BLUE ON LANDMARK", "multi")


def test_unknown_task_is_rejected():
    with pytest.raises(ValueError, match="unknown task 'triple'; allowed: multi, single"):
        instruction_set("triple")
