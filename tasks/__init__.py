"""The puck-arrangement task (TASK_SPEC) as data and pure functions. Imports no physics engine."""

from tasks import spec
from tasks.evaluation_set import EvaluationEpisode, evaluation_set
from tasks.goals import check_feasible, feasible_instructions, goals, infeasibility, sample_episode
from tasks.instructions import Instruction, encode, encoding_dim, instruction_set, parse_instruction
from tasks.layout import Layout, sample_layout
from tasks.scoring import distances, error_cm, is_success, reward

__all__ = [
    "spec", "EvaluationEpisode", "evaluation_set", "check_feasible", "feasible_instructions", "goals",
    "infeasibility", "sample_episode", "Instruction", "encode", "encoding_dim", "instruction_set",
    "parse_instruction", "Layout", "sample_layout", "distances", "error_cm", "is_success", "reward",
]
