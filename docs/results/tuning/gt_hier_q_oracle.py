"""Does a trained GT Hier high level's critic prefer its own action or the oracle's? A diagnosis
on validation episodes (reset seeds 500000+, never the fixed evaluation set) of a "target"-form
run with the start anchor and the paper's observation (GT Hier, GT Hier + relabel).

    python docs/results/tuning/gt_hier_q_oracle.py RUN_DIR [RUN_DIR ...]

At each episode's first decision the script reads the high level's twin critics (the smaller of
the two, as SAC's actor does) at four actions:

* ``policy``: the deterministic actor's action;
* ``oracle``: gt_hier.TargetGoals.oracle_action, the action whose target is the instructed
  object's true goal (from info["goals"]), that object's score 1 and the others' -1;
* ``policy_target_oracle_entity``: the actor's (dx, dy) with the oracle's scores;
* ``oracle_target_policy_entity``: the oracle's (dx, dy) with the actor's scores.

If Q(oracle) > Q(policy) the actor has not found what its critic already values (the actor is
stuck: an optimisation problem); if Q(oracle) <= Q(policy) the critic does not value the push (a
data or credit problem). Prints one JSON line per run: per family, the mean of each Q, the share
of episodes where Q(oracle) > Q(policy), and along the straight line from the policy's scores to
the oracle's (dx, dy fixed at the oracle's) the mean Q at 0, 1/4, ..., 1 (a valley between them
means the actor's gradient cannot cross); and the discounted returns (the run's high-level gamma)
actually got by rolling out, from the same start, the actor (``return_policy``), the oracle's first
action then the actor (``return_oracle_first``: what Q(oracle) estimates) and the oracle's action
at every decision (``return_oracle``). Output kept: gt_hier_q_oracle_multi.jsonl.
"""

import json
import sys
from pathlib import Path

import numpy as np
import torch

from ifig_bench.experiment.runner import make_env
from ifig_bench.methods import get_method
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.goal_choosing import GoalReachingController
from ifig_bench.methods.gt_hier import ground_truth
from ifig_bench.methods.sac import act_deterministic, load_goal_controller
from tasks.instructions import parse_instruction

VALIDATION_SEED = 500_000
VALIDATION_EPISODES = 60
LINE = np.linspace(0.0, 1.0, 5)


def q_values(high, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """min over the twin critics of Q(obs, a) for each row of ``actions`` (already in [-1, 1])."""
    with torch.no_grad():
        o = torch.as_tensor(np.repeat(obs[None], len(actions), 0), dtype=torch.float32)
        a = torch.as_tensor(actions, dtype=torch.float32)
        q = torch.cat(high.policy.critic(o, a), dim=1).min(dim=1).values
    return q.numpy()


def discounted_return(env, seed: int, first: np.ndarray | None, oracle: np.ndarray | None, high, gamma: float) -> float:
    """The high level's discounted return from the episode's start: ``first`` as the first action
    (None: the actor's), then ``oracle`` at every decision (None: the actor's)."""
    obs, _ = env.reset(seed=seed)
    total, discount, k, done = 0.0, 1.0, 0, False
    while not done:
        chosen = first if k == 0 else oracle
        action = np.asarray(act_deterministic(high, obs) if chosen is None else chosen, np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += discount * float(reward)
        discount *= gamma
        k += 1
        done = terminated or truncated
    return total


def diagnose(run_dir: Path) -> dict:
    config = json.loads((run_dir / "config.json").read_text())
    task, method = config["task"], config["method"]
    trainer = get_method(method).trainer()
    goals = trainer.goal_map(task)
    if goals.anchor != "start":
        raise ValueError(f"{run_dir}: anchor {goals.anchor!r}; this diagnosis reads start-anchored targets")
    high = FastSAC.load(sorted((run_dir / "checkpoints").glob("high-*"))[-1] / "high_level.zip", device="cpu")
    controller_zip = sorted((run_dir / "checkpoints").glob("controller-*"))[-1] / "controller.zip"
    controller = GoalReachingController(load_goal_controller(controller_zip), achieved=trainer.achieved(task))
    high_env = trainer.goal_choosing_env(make_env(task, config["backend"], False), controller)
    gamma = trainer.config.high_gamma
    rows: dict[str, list[dict]] = {}
    env = make_env(task, config["backend"], False)
    for k in range(VALIDATION_EPISODES):
        obs, info = env.reset(seed=VALIDATION_SEED + k)
        code = ground_truth(obs)
        high_obs = np.concatenate([code, np.asarray(obs["instruction"], np.float32)]).astype(np.float32)
        instruction = parse_instruction(info["instruction"], task)
        mine = np.asarray(act_deterministic(high, high_obs), np.float64)
        oracle = goals.oracle_action(info, code).astype(np.float64)
        mixed_a, mixed_b = oracle.copy(), oracle.copy()
        mixed_a[:2] = mine[:2]
        mixed_b[2:] = mine[2:]
        line = np.array([np.concatenate([oracle[:2], (1 - t) * mine[2:] + t * oracle[2:]]) for t in LINE])
        q = q_values(high, high_obs, np.vstack([mine, oracle, mixed_a, mixed_b, line]))
        rows.setdefault(instruction.family, []).append(
            {"policy": q[0], "oracle": q[1], "policy_target_oracle_entity": q[2],
             "oracle_target_policy_entity": q[3], "line": q[4:],
             "return_policy": discounted_return(high_env, VALIDATION_SEED + k, None, None, high, gamma),
             "return_oracle_first": discounted_return(high_env, VALIDATION_SEED + k, oracle, None, high, gamma),
             "return_oracle": discounted_return(high_env, VALIDATION_SEED + k, oracle, oracle, high, gamma)})
    env.close()
    high_env.close()
    out = {}
    for family, items in rows.items():
        keys = ("policy", "oracle", "policy_target_oracle_entity", "oracle_target_policy_entity",
                "return_policy", "return_oracle_first", "return_oracle")
        out[family] = {key: round(float(np.mean([r[key] for r in items])), 3) for key in keys}
        out[family]["oracle_preferred"] = round(float(np.mean([r["oracle"] > r["policy"] for r in items])), 3)
        out[family]["line"] = [round(float(v), 3) for v in np.mean([r["line"] for r in items], axis=0)]
        out[family]["episodes"] = len(items)
    return {"run": str(run_dir), "method": method, "backend": config["backend"], "seed": config["seed"],
            "task": task, "q_first_decision": out}


if __name__ == "__main__":
    torch.set_num_threads(1)
    for folder in sys.argv[1:]:
        print(json.dumps(diagnose(Path(folder))), flush=True)
