"""Run a policy on a task's fixed evaluation set and score it (TASK_SPEC "Evaluation protocol")."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Iterable, Protocol

import numpy as np
from tqdm.auto import tqdm

from tasks.evaluation_set import EvaluationEpisode, evaluation_set
from tasks.instructions import FAMILIES, parse_instruction
from tasks.scoring import error_cm


class Policy(Protocol):
    """What the evaluation runs: told the episode's first observation, then asked for actions."""

    def reset(self, observation, info) -> None: ...

    def act(self, observation, info) -> np.ndarray: ...


@dataclass
class EpisodeRecord:
    index: int
    instruction: str
    error_cm: float
    success: bool
    steps: int
    episode_return: float
    physics_fault: bool
    physics_fault_reason: str | None
    final_distances: dict[str, float]


def family_scores(task: str, episodes: Iterable[tuple[str, float, bool]]) -> dict[str, dict]:
    """Error (cm), success (%) and episode count per instruction family (tasks.instructions.FAMILIES)
    of ``(instruction, error_cm, success)`` episodes, for the families that occur: what a method
    learnt, not only how much."""
    episodes = list(episodes)
    out = {}
    for family in FAMILIES:
        chosen = [(e, bool(s)) for i, e, s in episodes if parse_instruction(i, task).family == family]
        if chosen:
            out[family] = {"episodes": len(chosen), "error_cm": float(np.mean([e for e, _ in chosen])),
                           "success_rate": 100.0 * float(np.mean([s for _, s in chosen]))}
    return out


@dataclass
class EvaluationResult:
    task: str
    backend: str
    method: str
    episodes: list[EpisodeRecord] = field(default_factory=list)

    @property
    def error_cm(self) -> float:
        """Mean final error over the episodes (cm)."""
        return float(np.mean([e.error_cm for e in self.episodes]))

    @property
    def success_rate(self) -> float:
        """Share of successful episodes (%)."""
        return 100.0 * float(np.mean([e.success for e in self.episodes]))

    @property
    def physics_faults(self) -> int:
        return int(sum(e.physics_fault for e in self.episodes))

    def per_family(self) -> dict[str, dict]:
        """:func:`family_scores` of the episodes."""
        return family_scores(self.task, [(e.instruction, e.error_cm, e.success) for e in self.episodes])

    def summary(self) -> dict:
        return {
            "task": self.task,
            "backend": self.backend,
            "method": self.method,
            "episodes": len(self.episodes),
            "error_cm": self.error_cm,
            "success_rate": self.success_rate,
            "physics_faults": self.physics_faults,
            "per_family": self.per_family(),
        }

    def to_dict(self) -> dict:
        return {**self.summary(), "records": [asdict(e) for e in self.episodes]}


def run_episode(env, policy, episode: EvaluationEpisode) -> EpisodeRecord:
    """One evaluation episode from its exact layout and instruction until it ends."""
    observation, info = env.reset(options=episode.reset_options())
    policy.reset(observation, info)
    total, steps = 0.0, 0
    while True:
        observation, step_reward, terminated, truncated, info = env.step(policy.act(observation, info))
        total += float(step_reward)
        steps += 1
        if terminated or truncated:
            break
    distances = {k: float(v) for k, v in info["distances"].items()}
    return EpisodeRecord(
        index=episode.index,
        instruction=episode.instruction.text,
        error_cm=error_cm(distances) if not info["physics_fault"] else float(info["error_cm"]),
        success=bool(info["success"]),
        steps=steps,
        episode_return=total,
        physics_fault=bool(info["physics_fault"]),
        physics_fault_reason=info["physics_fault_reason"],
        final_distances=distances,
    )


def evaluate(
    env,
    policy,
    *,
    task: str,
    backend: str,
    method: str,
    episodes: Iterable[EvaluationEpisode] | None = None,
    limit: int | None = None,
    progress: bool = True,
) -> EvaluationResult:
    """Score ``policy`` on the task's fixed evaluation set (or its first ``limit`` episodes)."""
    chosen = list(episodes if episodes is not None else evaluation_set(task))
    if limit is not None:
        if not 0 < limit <= len(chosen):
            raise ValueError(f"episode limit must be 1 to {len(chosen)} (the evaluation set's episodes), got {limit}")
        chosen = chosen[:limit]
    result = EvaluationResult(task=task, backend=backend, method=method)
    bar = tqdm(chosen, desc=f"evaluate {method} on {task}/{backend}", unit="ep", disable=not progress, leave=False)
    for episode in bar:
        result.episodes.append(run_episode(env, policy, episode))
        bar.set_postfix(success=f"{result.success_rate:.0f}%", error=f"{result.error_cm:.2f}cm")
    return result
