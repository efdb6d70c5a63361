"""What each instruction means: goals from the layout at reset, and which instructions are feasible."""

from __future__ import annotations

import numpy as np

from tasks import spec
from tasks.instructions import DIRECTIONS, Instruction, InstructionLike, instruction_set, parse_instruction
from tasks.layout import MAX_SAMPLING_ATTEMPTS, Layout, sample_layout


def _unit(v: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ValueError("direction undefined: the object starts on its reference")
    return v / norm


def instructed_goal(instruction: Instruction, layout: Layout) -> np.ndarray:
    """Goal xy of the instructed entity (TASK_SPEC "Goals")."""
    start = layout.position(instruction.moved_object)
    reference = instruction.reference_object
    D = spec.GOAL_DISTANCE
    if reference is None:  # dir SELF
        return start + D * np.asarray(DIRECTIONS[instruction.relation])
    x_ref = layout.position(reference)
    if instruction.relation in DIRECTIONS:
        return x_ref + D * np.asarray(DIRECTIONS[instruction.relation])
    if instruction.relation == "ON":
        return x_ref.copy()
    if instruction.relation == "NEAR":
        return x_ref + D * _unit(start - x_ref)
    if instruction.relation == "AWAY":
        offset = start - x_ref
        return x_ref + (np.linalg.norm(offset) + D) * _unit(offset)
    raise ValueError(f"unknown relation {instruction.relation!r}")


def goals(instruction: InstructionLike, layout: Layout) -> dict[str, np.ndarray]:
    """The scored set O_l with each member's goal: the instructed entity, then every other puck
    (goal: stay at its start). The arm appears only when it is the instructed entity."""
    instr = parse_instruction(instruction, layout.task)
    result = {instr.moved_object: instructed_goal(instr, layout)}
    for puck in spec.get_task(layout.task).pucks:
        if puck not in result:
            result[puck] = layout.position(puck)
    return result


def infeasibility(instruction: InstructionLike, layout: Layout) -> str | None:
    """Why ``instruction`` cannot be offered for ``layout``, or None if it can (spec 1.1)."""
    instr = parse_instruction(instruction, layout.task)
    goal_map = goals(instr, layout)
    for obj, g in goal_map.items():
        if obj == "hand":
            if not spec.HAND_WORKSPACE.contains(g):
                return f"arm goal {np.round(g, 3).tolist()} is outside the hand workspace ({spec.HAND_WORKSPACE})"
            for puck in spec.get_task(layout.task).pucks:
                gap = float(np.linalg.norm(g - goal_map[puck]))
                if gap < spec.HAND_PUCK_CLEARANCE:
                    return f"arm goal is {gap:.3f} m from the {puck} puck (needs {spec.HAND_PUCK_CLEARANCE} m)"
        elif not spec.PUCK_REGION.contains(g):
            return f"{obj} goal {np.round(g, 3).tolist()} is outside the puck region ({spec.PUCK_REGION})"
    puck_goals = [(o, g) for o, g in goal_map.items() if o in spec.PUCKS]
    for i, (a, ga) in enumerate(puck_goals):
        for b, gb in puck_goals[i + 1 :]:
            gap = float(np.linalg.norm(ga - gb))
            if gap < spec.MIN_OBJECT_SEPARATION - 1e-9:
                return f"{a} and {b} goals are {gap:.3f} m apart (needs {spec.MIN_OBJECT_SEPARATION} m)"
    if instr.relation == "NEAR":
        start = layout.position(instr.moved_object)
        gap = float(np.linalg.norm(start - layout.position(instr.reference_object)))
        if gap <= spec.GOAL_DISTANCE + spec.NEAR_MARGIN:
            return (
                f"NEAR needs the {instr.moved_object} puck to start more than "
                f"{spec.GOAL_DISTANCE + spec.NEAR_MARGIN:.2f} m from {instr.reference_object} (it is {gap:.3f} m)"
            )
    travel = float(np.linalg.norm(goal_map[instr.moved_object] - layout.position(instr.moved_object)))
    if travel <= spec.MIN_GOAL_TRAVEL:
        return (
            f"the {instr.moved_object} starts {travel:.3f} m from its goal, nearly done already "
            f"(needs more than {spec.MIN_GOAL_TRAVEL} m to travel)"
        )
    return None


def is_feasible(instruction: InstructionLike, layout: Layout) -> bool:
    return infeasibility(instruction, layout) is None


def feasible_instructions(layout: Layout) -> list[Instruction]:
    return [i for i in instruction_set(layout.task) if infeasibility(i, layout) is None]


def check_feasible(instruction: InstructionLike, layout: Layout) -> Instruction:
    """The parsed instruction, or a ValueError saying why it is infeasible for this layout."""
    instr = parse_instruction(instruction, layout.task)
    reason = infeasibility(instr, layout)
    if reason:
        feasible = ", ".join(i.text for i in feasible_instructions(layout)) or "none"
        raise ValueError(
            f"instruction {instr.text!r} is infeasible for this layout: {reason}. Feasible here: {feasible}"
        )
    return instr


def sample_episode(task: str, rng: np.random.Generator, instruction: InstructionLike | None = None):
    """(layout, instruction) as reset draws them: a layout, then an instruction uniformly among
    the feasible ones (a layout with none is redrawn). With ``instruction`` given, layouts are
    drawn until it is feasible."""
    fixed = parse_instruction(instruction, task) if instruction is not None else None
    for _ in range(MAX_SAMPLING_ATTEMPTS):
        layout = sample_layout(task, rng)
        if fixed is not None:
            if infeasibility(fixed, layout) is None:
                return layout, fixed
            continue
        options = feasible_instructions(layout)
        if options:
            return layout, options[int(rng.integers(len(options)))]
    what = f"instruction {fixed.text!r}" if fixed else "any instruction"
    raise RuntimeError(f"no layout of task {task!r} made {what} feasible in {MAX_SAMPLING_ATTEMPTS} draws")
