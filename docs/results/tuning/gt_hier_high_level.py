"""GT Hier's high level on validation episodes (TASK_SPEC-protocol tuning, docs/methods.md): MuJoCo,
reset seeds 500000+ (never the fixed evaluation set), one frozen controller.

    python docs/results/tuning/gt_hier_high_level.py CONTROLLER_ZIP TASK FORM DECISIONS SEED [JSON_EXTRA]

FORM: "relative" (the frozen configuration's RelativeGoals), "one-object" (the tried alternative,
:class:`OneObjectGoals` below: the controller's own goal form), or "scripted" (no learning: an
upper bound of the controller under a hand-written high level that knows each instruction's
meaning; ARM/puck SELF: move that object 0.10 m in the direction once, everything else: stay), or
"oracle" (no learning: every path_length steps, a goal that moves the instructed object toward its
true goal from info["goals"] by at most high_goal_step, as moved_goal builds the controller's
training goals; the other objects stay: what a perfect high level could get from this controller,
relative instructions included), or "target" (gt_hier.TargetGoals: the learnt high level
picks one object's target, {"reach": r} metres from its start ({"anchor": "current"}: from where
it is; {"anchor": "reference"}: from the start of a scene object it also picks; {"hreach": h}:
the hand's targets h metres from its anchor instead, GTHierConfig.high_hand_reach), and the
controller gets the oracle's kind of goal toward it).
JSON_EXTRA (all optional): {"train_goals": k} trains on k-decision episodes (evaluation keeps 10);
{"utd": u}; {"ls": n} (learning starts); {"batch": b}; {"gamma": g}; {"reward_scale": k} (SAC's
rewards times k; the validation scores are the task's); {"obs": "start"} / {"obs": "goal"}: the high level
also sees the episode's start state / GT Flat + goal's goal offsets (GTHierConfig.high_context);
{"anchor": "start"}: relative goals measured from the episode's start state
(goal_choosing.RelativeGoals, as IFIG's), not the current one;
{"ent": c} a fixed entropy coefficient c, or "auto_c" (learnt, starting at c; SB3's default is
"auto", starting at 1); {"target_entropy": t} the learnt coefficient's target (SB3's default:
minus the action's dimension);
{"relabel": f}: a fraction f of the sampled decisions get another instruction feasible for their
layout (GTHierConfig.high_instruction_relabel_fraction, GT Hier + relabel); {"progress": p}: of
those, a fraction p get the feasible instruction the decision brought closest to done
(GTHierConfig.high_relabel_progress_fraction);
{"demos": n}: before learning, n episodes of the oracle high level (its action: the instructed
object's true goal as a target, gt_hier.TargetGoals.oracle_action; "target" form, start anchor only)
on training layouts (the env's stream after its seeded reset) go into the replay buffer
(gt_hier.add_demonstrations); {"demo_relabel": 0}: the relabelling buffer never relabels those
(GTHierConfig.high_demonstration_relabel False);
{"reward": "progress"}: a decision's reward is 10 x how much it reduced the summed distance to the
goals (metres; :class:`ProgressReward`) instead of the sum of its 25 step rewards.
Writes the validation scores after each quarter of DECISIONS to
docs/results/tuning/gt_hier_<task>_<form>_<decisions>_s<seed>[_extra].json.
"""

import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from ifig_bench.evaluation import family_scores
from ifig_bench.experiment.runner import make_env
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.goal_choosing import GoalReachingController, HierarchicalPolicy, RelativeGoals
from ifig_bench.methods.gt_hier import (
    HIGH_CONTEXTS,
    GTHierConfig,
    GTHierTrainer,
    TargetGoals,
    add_demonstrations,
    ground_truth,
    moved_goal,
)
from ifig_bench.methods.sac import load_goal_controller, utd_schedule
from ifig_bench.methods.state_coordinates import denormalise, movable_indices, movable_objects, normalise
from tasks import spec

VALIDATION_SEED = 500_000
VALIDATION_EPISODES = 60
DIRECTIONS = {"NORTH": (0, 1), "SOUTH": (0, -1), "EAST": (1, 0), "WEST": (-1, 0)}


class OneObjectGoals:
    """Action [dx, dy, score per movable object] -> moved_goal of the argmax object by
    max_step * (dx, dy): the form of the controller's training goals."""

    def __init__(self, task, max_step):
        self.task, self.max_step = task, max_step
        self.action_space = spaces.Box(-1.0, 1.0, (2 + len(movable_objects(task)),), np.float32)

    def __call__(self, code, action, start=None):
        action = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        entity = int(np.argmax(action[2:]))
        return normalise(moved_goal(denormalise(code), self.task, entity, self.max_step * action[:2]))


class ProgressReward(gym.Wrapper):
    """A goal-choosing env whose reward is ``scale`` x (summed distance of the scored objects to
    their goals before the decision - after it), from the task env's ``info["distances"]``: the
    zero-effect decision earns 0, and an episode's rewards add up to how much it closed the gap."""

    def __init__(self, env, scale=10.0):
        super().__init__(env)
        self.scale, self._before = scale, None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._before = sum(info["distances"].values())
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        after = sum(info["distances"].values())
        reward, self._before = self.scale * (self._before - after), after
        return obs, reward, terminated, truncated, info


def scripted_goal(task, state, instruction, achieved):
    words = instruction.split()
    if words[2] == "SELF":
        entity = 0 if words[0] == "ARM" else movable_objects(task).index(words[0].lower())
        return normalise(moved_goal(state, task, entity, 0.10 * np.array(DIRECTIONS[words[1]], float)))
    return normalise(state)[achieved]


def oracle_goal(task, state, info, max_step):
    """The controller-shaped goal toward the instructed object's true goal (at most max_step away)."""
    instructed, target = next(iter(info["goals"].items()))  # the instructed object comes first
    entity = movable_objects(task).index(instructed)
    position = np.asarray(state, np.float64)[movable_indices(task)][2 * entity:2 * entity + 2]
    move = np.asarray(target, np.float64) - position
    norm = float(np.linalg.norm(move))
    if norm > max_step:
        move *= max_step / norm
    return normalise(moved_goal(state, task, entity, move))


def oracle_policy(task, controller, cfg):
    """validate()'s ``act`` for the "oracle" form: every path_length steps an :func:`oracle_goal`."""
    step = {"k": 0}

    def act(obs, info, reset=False):
        if reset:
            step["k"] = 0
            return None
        if step["k"] % cfg.path_length == 0:
            step["g"] = oracle_goal(task, np.asarray(obs["state"], np.float64), info, cfg.high_goal_step)
        step["k"] += 1
        return controller(ground_truth(obs), step["g"])

    return act


def validate(task, act, n=VALIDATION_EPISODES, include_image=False, first_seed=VALIDATION_SEED):
    """``act``'s score on n episodes from reset seed ``first_seed`` (the validation episodes unless told)."""
    env, episodes = make_env(task, "mujoco", include_image), []
    for k in range(n):
        obs, info = env.reset(seed=first_seed + k)
        act(obs, info, reset=True)
        for _ in range(spec.MAX_EPISODE_STEPS):
            obs, _, terminated, truncated, info = env.step(act(obs, info))
            if terminated or truncated:
                break
        episodes.append((info["instruction"], info["error_cm"], info["success"]))
    env.close()
    return {"error_cm": round(float(np.mean([e for _, e, _ in episodes])), 2),
            "success": round(100 * float(np.mean([s for *_, s in episodes])), 1),
            "per_family": {k: [round(v["error_cm"], 2), round(v["success_rate"], 1), v["episodes"]]
                           for k, v in family_scores(task, episodes).items()}}


def main():
    controller_zip, task, form = sys.argv[1:4]
    decisions, seed = int(sys.argv[4]), int(sys.argv[5])
    extra = json.loads(sys.argv[6]) if len(sys.argv) > 6 else {}
    torch.set_num_threads(1)
    cfg = GTHierConfig(high_context=extra.get("obs", "none"),
                       high_instruction_relabel_fraction=extra.get("relabel", 0.0),
                       high_relabel_progress_fraction=extra.get("progress", 0.0))
    trainer = GTHierTrainer(cfg)
    model = load_goal_controller(controller_zip)
    controller = GoalReachingController(model, achieved=trainer.achieved(task))
    index = np.arange(6)[trainer.achieved(task)(np.arange(6))]
    out = {"controller": controller_zip, "task": task, "form": form, "decisions": decisions, "seed": seed,
           "extra": extra, "validation": f"reset seeds {VALIDATION_SEED}+, {VALIDATION_EPISODES} episodes",
           "checkpoints": []}
    if form == "scripted":
        goal = {}

        def act(obs, info, reset=False):
            if reset:
                goal["g"] = scripted_goal(task, np.asarray(obs["state"], np.float64), info["instruction"], index)
                return None
            return controller(ground_truth(obs), goal["g"])

        out["checkpoints"].append(validate(task, act))
    elif form == "oracle":
        out["checkpoints"].append(validate(task, oracle_policy(task, controller, cfg)))
    else:
        if form == "target":
            goal_map = TargetGoals(task, extra.get("reach", 0.3), cfg.high_goal_step, extra.get("anchor", "start"),
                                   hand_reach=extra.get("hreach"))
        else:
            goal_map = trainer.goal_map(task) if form == "relative" else OneObjectGoals(task, cfg.high_goal_step)
        # relative goals a step from the episode's start state, not the current one
        if extra.get("anchor") == "start" and form != "target":
            goal_map = RelativeGoals(goal_map.entries, goal_map.max_step, goal_map.low, goal_map.high, anchor="start")
        trainer.goal_map = lambda _task: goal_map
        torch.manual_seed(seed)
        env = trainer.goal_choosing_env(make_env(task, "mujoco", False), controller)
        env.goals_per_episode = extra.get("train_goals", env.goals_per_episode)
        if extra.get("reward") == "progress":
            env = ProgressReward(env)
        if "reward_scale" in extra:  # SAC sees scaled rewards; the validation scores are the task's
            env = gym.wrappers.TransformReward(env, lambda r, k=float(extra["reward_scale"]): k * r)
        env.reset(seed=seed)
        train_freq, gradient_steps = utd_schedule(extra.get("utd", 4))
        room = decisions + 10 * extra.get("demos", 0) + 1  # demonstrations: at most 10 decisions each
        high = FastSAC("MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=room,
                   learning_starts=extra.get("ls", 200), batch_size=extra.get("batch", cfg.batch_size), tau=cfg.tau,
                       gamma=extra.get("gamma", cfg.high_gamma),
                   train_freq=train_freq, gradient_steps=gradient_steps, policy_kwargs={"net_arch": list(cfg.high_net)},
                   ent_coef=extra.get("ent", "auto"), target_entropy=extra.get("target_entropy", "auto"),
                   seed=seed, device="cpu", verbose=0, **cfg.high_replay_buffer(task))
        if extra.get("demos"):
            out["demonstrations"] = add_demonstrations(high, env, int(extra["demos"]), seed=None,
                                                       relabel=bool(extra.get("demo_relabel", 1)))
            print(json.dumps(out["demonstrations"]), flush=True)
        start, done = time.time(), 0
        while done < decisions:
            high.learn(decisions // 4, reset_num_timesteps=False)
            done += decisions // 4
            policy = HierarchicalPolicy(ground_truth, controller, high, goal_map, cfg.path_length,
                                        context=HIGH_CONTEXTS[cfg.high_context])

            def act(obs, info, reset=False):
                if reset:
                    policy.reset(obs, info)
                    return None
                return policy.act(obs, info)

            row = {"decisions": done, "wall_s": round(time.time() - start), **validate(task, act)}
            out["checkpoints"].append(row)
            print(json.dumps(row), flush=True)
    suffix = "".join(f"_{k}{v}" for k, v in extra.items())
    path = Path(__file__).parent / f"gt_hier_{task}_{form}_{decisions}_s{seed}{suffix}.json"
    path.write_text(json.dumps(out, indent=1))
    print(path, json.dumps(out["checkpoints"][-1]))


if __name__ == "__main__":
    main()
