"""The fixed evaluation sets: 100 (layout, instruction) pairs per task, the same for every
backend and every method.

They are generated from EVAL_SET_SEED, balanced over the task's instructions (each appears
floor(100 / n) or one more time; the first instructions of the set get the extra one), and
stored in ``tasks/data/eval_<task>.json``. :func:`evaluation_set` reads the stored file;
:func:`generate_evaluation_set` regenerates it bit-identically (a test checks that both agree).
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from tasks import spec
from tasks.goals import check_feasible, sample_episode
from tasks.instructions import Instruction, instruction_set, parse_instruction
from tasks.layout import Layout

DATA_DIR = Path(__file__).parent / "data"


@dataclass(frozen=True)
class EvaluationEpisode:
    index: int
    layout: Layout
    instruction: Instruction

    def reset_options(self) -> dict:
        """Options for ``env.reset`` that start exactly this episode."""
        return {"layout": self.layout.to_dict(), "instruction": self.instruction.text}


def _task_rng(task: str) -> np.random.Generator:
    return np.random.default_rng([spec.EVAL_SET_SEED, zlib.crc32(task.encode())])


def generate_evaluation_set(task: str, size: int = spec.EVAL_SET_SIZE) -> list[EvaluationEpisode]:
    instructions = instruction_set(task)
    rng = _task_rng(task)
    base, extra = divmod(size, len(instructions))
    wanted = [instr for k, instr in enumerate(instructions) for _ in range(base + (1 if k < extra else 0))]
    order = rng.permutation(len(wanted))
    episodes = []
    for index, slot in enumerate(order):
        layout, instr = sample_episode(task, rng, instruction=wanted[slot])
        episodes.append(EvaluationEpisode(index, layout, instr))
    return episodes


def to_json(episodes: list[EvaluationEpisode]) -> str:
    records = [
        {"index": e.index, "instruction": e.instruction.text, "layout": e.layout.to_dict()} for e in episodes
    ]
    # repr of a Python float round-trips exactly, so the file is a bit-identical store.
    return json.dumps({"spec_version": spec.SPEC_VERSION, "episodes": records}, indent=1)


def write_evaluation_sets() -> list[Path]:
    """Regenerate the stored files (only after a spec change that is recorded in VERSION_HISTORY)."""
    DATA_DIR.mkdir(exist_ok=True)
    paths = []
    for task in spec.TASKS:
        path = DATA_DIR / f"eval_{task}.json"
        path.write_text(to_json(generate_evaluation_set(task)) + "\n")
        paths.append(path)
    return paths


@lru_cache(maxsize=None)
def _load(task: str) -> tuple[EvaluationEpisode, ...]:
    path = DATA_DIR / f"eval_{task}.json"
    data = json.loads(path.read_text())
    episodes = []
    for record in data["episodes"]:
        layout = Layout.from_positions(task, record["layout"])
        instr = check_feasible(parse_instruction(record["instruction"], task), layout)
        episodes.append(EvaluationEpisode(record["index"], layout, instr))
    return tuple(episodes)


def evaluation_set(task: str) -> list[EvaluationEpisode]:
    """The task's fixed evaluation set (100 episodes)."""
    spec.get_task(task)
    return list(_load(task))


if __name__ == "__main__":  # python -m tasks.evaluation_set
    for p in write_evaluation_sets():
        print("wrote", p)
