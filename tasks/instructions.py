"""Instructions: the 12-token vocabulary, the two instruction sets and their one-hot encoding.

An instruction is a triple of tokens (entity to move, relation, reference). Its text form is
the three tokens separated by single spaces, upper case, e.g. ``"BLUE NORTH GREEN"`` (move the
blue puck North of the green puck) or ``"ARM WEST SELF"`` (move the arm West of where it
started). Parsing accepts any case and any whitespace, or a 3-sequence of tokens.

Encoding (TASK_SPEC): for each slot i, a one-hot vector over the tokens that occur in slot i
of the task's instruction set, concatenated. Within a slot, tokens keep vocabulary order:

- single (11): [BLUE, ARM] + [NORTH, SOUTH, EAST, WEST, ON, NEAR, AWAY] + [LANDMARK, SELF]
- multi (12):  [BLUE, GREEN, ARM] + [NORTH, SOUTH, EAST, WEST, NEAR, AWAY] + [BLUE, GREEN, SELF]
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Iterable, Sequence, Union

import numpy as np

from tasks.spec import get_task

VOCABULARY: tuple[str, ...] = (
    "BLUE", "GREEN", "LANDMARK", "ARM", "NORTH", "SOUTH", "EAST", "WEST", "ON", "NEAR", "AWAY", "SELF",
)
DIRECTIONS: dict[str, tuple[float, float]] = {
    "NORTH": (0.0, 1.0),
    "SOUTH": (0.0, -1.0),
    "EAST": (1.0, 0.0),
    "WEST": (-1.0, 0.0),
}
RELATIONS = tuple(DIRECTIONS) + ("ON", "NEAR", "AWAY")
#: Instruction families, for reporting what a method learnt (``Instruction.family``): ARM ... SELF;
#: a puck relative to its own start (BLUE NORTH SELF); a puck relative to another object (BLUE ON
#: LANDMARK, GREEN NEAR BLUE).
FAMILIES = ("arm", "puck-self", "puck-relative")
#: Token -> scene object name.
ENTITY_OBJECT = {"BLUE": "blue", "GREEN": "green", "LANDMARK": "landmark", "ARM": "hand"}


@dataclass(frozen=True, order=True)
class Instruction:
    """(entity, relation, reference), e.g. Instruction("BLUE", "NORTH", "GREEN")."""

    entity: str
    relation: str
    reference: str

    @property
    def tokens(self) -> tuple[str, str, str]:
        return (self.entity, self.relation, self.reference)

    @property
    def text(self) -> str:
        return " ".join(self.tokens)

    @property
    def moved_object(self) -> str:
        """Scene object the instruction moves ("hand" for ARM)."""
        return ENTITY_OBJECT[self.entity]

    @property
    def family(self) -> str:
        """Which of :data:`FAMILIES` the instruction belongs to: the arm's own move, a puck moved
        relative to its own start, or a puck placed relative to another object."""
        if self.entity == "ARM":
            return "arm"
        return "puck-self" if self.reference == "SELF" else "puck-relative"

    @property
    def reference_object(self) -> str | None:
        """Scene object the goal is relative to; None for SELF."""
        return None if self.reference == "SELF" else ENTITY_OBJECT[self.reference]

    def __str__(self) -> str:
        return self.text


def _build(entities: Iterable[str], relations: Iterable[str], reference: str) -> list[Instruction]:
    return [Instruction(e, r, reference) for e in entities for r in relations]


_DIRS = tuple(DIRECTIONS)
INSTRUCTION_SETS: dict[str, tuple[Instruction, ...]] = {
    "single": tuple(
        _build(["BLUE"], _DIRS, "SELF")
        + _build(["BLUE"], ["ON", "NEAR", "AWAY", *_DIRS], "LANDMARK")
        + _build(["ARM"], _DIRS, "SELF")
    ),
    "multi": tuple(
        _build(["BLUE", "GREEN"], _DIRS, "SELF")
        + _build(["BLUE"], ["NEAR", "AWAY", "NORTH", "SOUTH", "WEST"], "GREEN")
        + _build(["GREEN"], ["NEAR", "AWAY", "NORTH", "SOUTH", "EAST"], "BLUE")
        + _build(["ARM"], _DIRS, "SELF")
    ),
}

InstructionLike = Union[Instruction, str, Sequence[str]]


def instruction_set(task: str) -> tuple[Instruction, ...]:
    """The task's instructions in a fixed order."""
    get_task(task)  # validates the name
    return INSTRUCTION_SETS[task]


def parse_instruction(value: InstructionLike, task: str) -> Instruction:
    """An Instruction of ``task`` from an Instruction, a string or a token triple.

    Raises ValueError naming the bad value and the task's allowed instructions.
    """
    allowed = instruction_set(task)
    if isinstance(value, Instruction):
        candidate = value
    else:
        if isinstance(value, str):
            tokens = value.split()
        elif isinstance(value, (list, tuple)):
            tokens = list(value)
        else:
            raise ValueError(_not_allowed(value, task, allowed))
        if len(tokens) != 3 or not all(isinstance(t, str) for t in tokens):
            raise ValueError(_not_allowed(value, task, allowed))
        candidate = Instruction(*(t.upper() for t in tokens))
    if candidate not in allowed:
        raise ValueError(_not_allowed(value, task, allowed))
    return candidate


def _not_allowed(value, task: str, allowed) -> str:
    listed = "; ".join(i.text for i in allowed)
    return f"unknown instruction {value!r} for task {task!r}; allowed ({len(allowed)}): {listed}"


@lru_cache(maxsize=None)
def slot_tokens(task: str) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """For each slot, the tokens that occur there in the task's set, in vocabulary order."""
    instructions = instruction_set(task)
    return tuple(
        tuple(t for t in VOCABULARY if any(i.tokens[slot] == t for i in instructions)) for slot in range(3)
    )


def encoding_dim(task: str) -> int:
    return sum(len(s) for s in slot_tokens(task))


def encoding_labels(task: str) -> list[str]:
    """One label per encoding dimension, e.g. "slot1=BLUE"."""
    return [f"slot{k + 1}={tok}" for k, slot in enumerate(slot_tokens(task)) for tok in slot]


def encode(instruction: InstructionLike, task: str) -> np.ndarray:
    """L(l) = [h1; h2; h3] as float32 (11 dims single, 12 multi)."""
    instr = parse_instruction(instruction, task)
    parts = []
    for slot, tokens in enumerate(slot_tokens(task)):
        one_hot = np.zeros(len(tokens), dtype=np.float32)
        one_hot[tokens.index(instr.tokens[slot])] = 1.0
        parts.append(one_hot)
    return np.concatenate(parts)


def decode(vector, task: str) -> Instruction:
    """Inverse of :func:`encode` (argmax per slot)."""
    vector = np.asarray(vector)
    if vector.shape != (encoding_dim(task),):
        raise ValueError(f"encoding of shape {vector.shape} for task {task!r}; expected ({encoding_dim(task)},)")
    tokens, start = [], 0
    for slot in slot_tokens(task):
        tokens.append(slot[int(np.argmax(vector[start : start + len(slot)]))])
        start += len(slot)
    return parse_instruction(tokens, task)
