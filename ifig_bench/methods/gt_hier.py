"""GT Hierarchical (the paper's third baseline): IFIG's two-level structure on ground truth.

Phases, each resumable (ifig_bench/methods/sac.py):

1. ``controller``: a task-agnostic goal-reaching controller in state space. SB3 SAC (MLP
   256-256) with HerReplayBuffer ("future" relabelling) on :class:`StateGoalEnv`: observation the
   normalised 6-d state, goals the normalised positions of the objects that can move (hand and
   pucks; the landmark is in no goal), reward ``-|g_achieved - g|``, 25-step paths toward goals a
   path can reach (:func:`reachable_goal`), the task env reset every 10 paths (250 steps). It
   never sees the instruction or the task reward. After training it is measured alone on a fixed
   goal set (:func:`controller_goal_set`, :func:`evaluate_controller`): ``metrics.json`` ->
   ``controller_evaluation``.
2. ``high``: the high level, SB3 SAC (MLP 128-128) on IFIG's goal-choosing MDP
   (:class:`~ifig_bench.methods.goal_choosing.GoalChoosingEnv`) with the ground-truth state as its
   encoder: observation [state; L(l)], action a bounded step of the movable objects' positions
   (:class:`~ifig_bench.methods.goal_choosing.RelativeGoals`: the zero action means "stay"), one
   step = 25 frozen-controller steps toward the goal with the summed task reward, 10 goals per
   episode.

Hand-written: :class:`StateGoalEnv`, the ground-truth twin of IFIG's ``LatentGoalEnv``
(ifig_bench/methods/skewfit.py), which reads images through the VAE and keeps a Skew-Fit frame
pool. Departures from the paper and why: docs/methods.md.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC

from ifig_bench.files import atomic_write_json, read_json
from ifig_bench.methods.budgets import GTHierBudget
from ifig_bench.methods.demonstrations import DEMONSTRATION_SEED_OFFSET, DEMONSTRATIONS_FILE, store_demonstrations
from ifig_bench.methods.fast_sac import FastHerReplayBuffer, FastSAC
from ifig_bench.methods.goal_choosing import (
    CONTROLLER_PATH_LENGTH,
    GOAL_ANCHORS,
    GOALS_PER_EPISODE,
    GoalChoosingEnv,
    GoalReachingController,
    HierarchicalPolicy,
    RelativeGoals,
)
from ifig_bench.methods.instruction_relabel import DecisionRelabelBuffer, InstructionRelabelBuffer, StartLayoutInfo
from ifig_bench.methods.resume import EpisodeLog, ResumableWrapper
from ifig_bench.methods.sac import load_goal_controller, per_task, sac_counts, sac_policy, train_sac_phase, utd_schedule
from ifig_bench.methods.state_coordinates import (
    GOAL_OBJECTS,
    SCALE,
    STATE_DIM,
    denormalise,
    goal_offsets,
    movable_box,
    movable_indices,
    movable_objects,
    normalise,
    scene_objects,
)
from tasks import spec
from tasks.instructions import encoding_dim
from tasks.layout import Layout, sample_layout

PROBE_SEEDS = tuple(range(900, 908))
#: The hand stands this far behind a puck's goal in a controller goal (m): puck radius plus the
#: gripper's half-width, rounded, so the goal is a state a push ends in.
HAND_BEHIND_PUCK = 0.06
#: Seed of the fixed controller-evaluation goals (its own stream, disjoint from the training
#: streams and from the evaluation set's EVAL_SET_SEED), how many, and how far each moves its
#: entity (m).
CONTROLLER_EVAL_SEED = 424_242
CONTROLLER_EVAL_GOALS = 30
CONTROLLER_EVAL_DISTANCE = spec.GOAL_DISTANCE  # as far as an instruction moves its entity (TASK_SPEC D)


def state_reward(achieved, desired) -> np.ndarray:
    """-|g_achieved - g| (Euclidean over the goal coordinates), batched over leading axes."""
    return -np.linalg.norm(np.asarray(achieved, np.float32) - np.asarray(desired, np.float32),
                           axis=-1).astype(np.float32)


def moved_goal(state, task: str, entity: int, displacement) -> np.ndarray:
    """A goal (metres, movable objects, state_coordinates.movable_indices order) that moves movable
    object ``entity`` by ``displacement`` from ``state`` (clipped to its goal box) and keeps the
    others; when the object is a puck, the hand's goal is HAND_BEHIND_PUCK behind the puck's goal
    along the push (where a push ends)."""
    low, high = movable_box(task)
    goal = np.asarray(state, np.float64)[movable_indices(task)].copy()
    start = goal[2 * entity:2 * entity + 2].copy()
    goal[2 * entity:2 * entity + 2] = start + np.asarray(displacement, np.float64)
    goal = np.clip(goal, low, high)
    push = goal[2 * entity:2 * entity + 2] - start
    if entity > 0 and np.linalg.norm(push) > 1e-9:
        goal[0:2] = goal[2 * entity:2 * entity + 2] - HAND_BEHIND_PUCK * push / np.linalg.norm(push)
        goal = np.clip(goal, low, high)
    return goal


#: Where a "target" is measured from (TargetGoals, GTHierConfig.high_goal_anchor): the moved
#: object's start or current position (goal_choosing.GOAL_ANCHORS), or ``"reference"``: the start
#: position of a scene object the high level picks (the moved one, another puck, the landmark).
TARGET_ANCHORS = GOAL_ANCHORS + ("reference",)


class TargetGoals:
    """The high level picks one movable object and its *target*; the controller is handed a goal of
    its own training kind toward that target.

    Action ``[dx, dy, one score per movable object]`` in [-1, 1]: the object with the highest score
    is moved; its target is its position at the anchor (``"start"``: the episode's first code, so
    a SELF instruction asks for one constant action; ``"current"``: now) plus ``reach`` metres times
    (dx, dy). With ``anchor="reference"`` the action has one more score per scene object (hand,
    pucks, landmark), and the target is the start position of the highest-scoring one plus
    ``reach`` (dx, dy): every instruction of the task (TASK_SPEC "Goals": its goal is a start
    position plus an offset, x0 + D dir for SELF, x_R + D dir or x_R for a reference R) then asks
    for a constant action, which the paper's observation [state; L(l)] can learn, where "start"
    needs the moved object's start (not observed after it moved) for a relative instruction and
    "current" needs it for a SELF one. The goal (normalised, movable objects) moves that object
    from where it is now toward the target by at most ``max_step`` metres, in :func:`moved_goal`'s
    shape: the hand behind a pushed puck, the other objects where they are, which is what
    :func:`reachable_goal` trains the controller on. A target further than ``max_step`` is reached
    over several decisions. ``hand_reach`` (m), when given, replaces ``reach`` for the hand's
    targets: the task asks the hand only for SELF goals GOAL_DISTANCE from its start, and a
    smaller reach maps the same action error to a smaller error in metres (docs/methods.md).

    Why: with :class:`~ifig_bench.methods.goal_choosing.RelativeGoals` every coordinate of the goal
    is the high level's, and a goal that moves a puck with the hand anywhere else is not one the
    controller was trained on; under an oracle that knows each instruction's target this form
    reaches 2.8 cm on validation episodes where Still stays at 11.8 (docs/methods.md)."""

    def __init__(self, task: str, reach: float, max_step: float, anchor: str = "start",
                 hand_reach: float | None = None):
        if anchor not in TARGET_ANCHORS:
            raise ValueError(f"unknown goal anchor {anchor!r}; allowed: {', '.join(TARGET_ANCHORS)}")
        self.task, self.reach, self.max_step, self.anchor = task, float(reach), float(max_step), anchor
        self.hand_reach = self.reach if hand_reach is None else float(hand_reach)
        self.hand = movable_objects(task).index("hand")
        self.uses_start = anchor in ("start", "reference")
        self.movable = len(movable_objects(task))
        references = len(scene_objects(task)) if anchor == "reference" else 0
        self.action_space = spaces.Box(-1.0, 1.0, (2 + self.movable + references,), np.float32)

    def target(self, code, action, start=None) -> tuple[int, np.ndarray]:
        """(entity, target): the movable object the action picks and its target (metres)."""
        if self.uses_start and start is None:
            raise ValueError(f"a {self.anchor}-anchored target needs the episode's first code (start=...)")
        action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        entity = int(np.argmax(action[2:2 + self.movable]))
        coords = movable_indices(self.task)[2 * entity:2 * entity + 2]
        if self.anchor == "reference":
            reference = int(np.argmax(action[2 + self.movable:]))
            base = denormalise(start)[2 * reference:2 * reference + 2]
        else:
            base = denormalise(start if self.anchor == "start" else code)[coords]
        reach = self.hand_reach if entity == self.hand else self.reach
        return entity, base + reach * action[:2]

    def oracle_action(self, info: dict, start) -> np.ndarray:
        """The action (start anchor) whose target is the instructed object's true goal
        (``info["goals"]``, the instructed object first, as the env gives it): that object's score 1,
        the others' -1, (dx, dy) = (goal - start) / reach clipped to [-1, 1]. With the start anchor
        it is the same at every decision of an episode: an oracle high level in the learner's own
        action space (GTHierConfig.high_demonstrations)."""
        if self.anchor != "start":
            raise ValueError(f"an oracle action is a constant one only with the start anchor, not {self.anchor!r}")
        instructed, goal = next(iter(info["goals"].items()))
        entity = movable_objects(self.task).index(instructed)
        base = denormalise(start)[movable_indices(self.task)][2 * entity:2 * entity + 2]
        reach = self.hand_reach if entity == self.hand else self.reach
        action = -np.ones(self.action_space.shape, np.float32)
        action[:2] = np.clip((np.asarray(goal, np.float64) - base) / reach, -1.0, 1.0)
        action[2 + entity] = 1.0
        return action

    def __call__(self, code, action, start=None) -> np.ndarray:
        entity, target = self.target(code, action, start)
        now = denormalise(code)
        move = target - now[movable_indices(self.task)[2 * entity:2 * entity + 2]]
        norm = float(np.linalg.norm(move))
        if norm > self.max_step:
            move *= self.max_step / norm
        return normalise(moved_goal(now, self.task, entity, move))


#: The high level's goal forms (GTHierConfig.high_goal_form).
HIGH_GOAL_FORMS = ("step", "target")


def add_demonstrations(model: SAC, env: GoalChoosingEnv, episodes: int, seed: int | None,
                       relabel: bool = True) -> dict:
    """``episodes`` episodes of the oracle high level (:meth:`TargetGoals.oracle_action`) on
    ``env``'s layout stream from ``seed`` (training layouts; None: the stream where it stands) into
    ``model``'s replay buffer, each decision stored as SB3's off-policy loop stores one
    (demonstrations.py). With ``relabel`` False the buffer (an instruction-relabelling one) never
    relabels the demonstrated decisions: they are sampled under their own instruction only.
    Returns the decisions stored and the demonstrations' success rate (%)."""
    goals = env.goals
    if not isinstance(goals, TargetGoals):
        raise ValueError(f"demonstrations need the target form's goals (TargetGoals), got {type(goals).__name__}")
    buffer = model.replay_buffer
    if not relabel and not isinstance(buffer, InstructionRelabelBuffer):
        raise ValueError(f"relabel=False needs an instruction-relabelling replay buffer, got {type(buffer).__name__}")
    if not relabel:
        buffer.keep_new_instructions = True
    try:
        return store_demonstrations(model, env, OracleHighLevel(env, goals), episodes, seed)
    finally:
        if not relabel:
            buffer.keep_new_instructions = False


class OracleHighLevel:
    """The oracle high level (:meth:`TargetGoals.oracle_action`) as a demonstrator
    (demonstrations.py): one action per episode, from the instructed object's true goal and the
    episode's start."""

    def __init__(self, env: GoalChoosingEnv, goals: TargetGoals):
        self.env, self.goals, self.action = env, goals, None

    def reset(self, observation, info) -> None:
        self.action = self.goals.oracle_action(info, self.env.start_code)

    def act(self, observation, info) -> np.ndarray:
        return self.action


def draw_reachable_goal(state, task: str, rng: np.random.Generator, max_distance: float) -> tuple[int, np.ndarray]:
    """(entity, goal): :func:`reachable_goal` with the index of the movable object it moves."""
    entity = int(rng.integers(len(movable_objects(task))))
    radius, angle = max_distance * np.sqrt(rng.uniform()), rng.uniform(0.0, 2 * np.pi)
    return entity, moved_goal(state, task, entity, radius * np.array([np.cos(angle), np.sin(angle)]))


def reachable_goal(state, task: str, rng: np.random.Generator, max_distance: float) -> np.ndarray:
    """A controller training goal a 25-step path can reach: one movable object, drawn uniformly,
    moved by a vector uniform in the disc of radius ``max_distance`` (:func:`moved_goal`)."""
    return draw_reachable_goal(state, task, rng, max_distance)[1]


class StateGoalEnv(ResumableWrapper, gym.Wrapper):
    """The controller's MDP on the ground-truth state (SB3's goal-env convention, for HER):
    observation the normalised 6-d state, achieved and desired goals the normalised positions of
    the movable objects (state_coordinates.py; the landmark, which nothing moves, is in no goal);
    reward -|achieved - desired| in normalised units; 25-step paths toward :func:`reachable_goal`
    goals, the task env reset every 10 paths. Resumable at any step (ifig_bench/methods/resume.py:
    its generator, counters, state and goal are stored; the task env below replays its episode)."""

    resume_fields = ("rng", "_needs_reset", "_paths", "_t", "_s", "_goal")

    def __init__(self, env: gym.Env, *, seed: int = 0, path_length: int = CONTROLLER_PATH_LENGTH,
                 paths_per_reset: int = GOALS_PER_EPISODE, max_goal_distance: float = 0.15):
        super().__init__(env)
        self.task = env.unwrapped.task
        self.index = movable_indices(self.task)
        goal_box = spaces.Box(-np.inf, np.inf, (len(self.index),), np.float32)
        self.observation_space = spaces.Dict({"observation": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
                                              "achieved_goal": goal_box, "desired_goal": goal_box})
        self.action_space = env.action_space
        self.path_length, self.paths_per_reset, self.max_goal_distance = path_length, paths_per_reset, max_goal_distance
        self.rng = np.random.default_rng(seed)
        self._needs_reset, self._paths, self._t = True, 0, 0
        self._s = self._goal = None

    def _obs(self) -> dict[str, np.ndarray]:
        code = normalise(self._s)
        return {"observation": code, "achieved_goal": code[self.index], "desired_goal": normalise(self._goal)}

    def reset(self, *, seed=None, options=None):
        if self.restoring():  # a checkpoint's path, where it stood
            self.env.reset(seed=seed, options=options)
            self.apply_restore()
            return self._obs(), {}
        if self._needs_reset or self._paths >= self.paths_per_reset:
            obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)) if seed is None else seed)
            self._s = np.asarray(obs["state"], np.float64)
            self._needs_reset, self._paths = False, 0
        self._goal = reachable_goal(self._s, self.task, self.rng, self.max_goal_distance)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)  # task reward and success ignored
        self._s = np.asarray(obs["state"], np.float64)
        self._t += 1
        observation = self._obs()
        distance = float(np.linalg.norm(observation["achieved_goal"] - observation["desired_goal"]))
        done = self._t >= self.path_length or terminated or truncated
        if terminated or truncated:
            self._needs_reset = True
        if done:
            self._paths += 1
        # no terminal state in the goal-reaching MDP: every end is a time limit
        return observation, -distance, False, bool(done), {"distance": distance,
                                                           "physics_fault": bool(info.get("physics_fault", False))}

    def compute_reward(self, achieved_goal, desired_goal, info):
        return state_reward(achieved_goal, desired_goal)


@dataclass(frozen=True)
class ControllerGoal:
    """One fixed goal of the controller evaluation: a layout, the movable object it moves, and
    the goal (metres, movable objects)."""

    layout: Layout
    entity: str
    goal: np.ndarray


def controller_goal_set(task: str, size: int = CONTROLLER_EVAL_GOALS) -> list[ControllerGoal]:
    """The fixed, reproducible goals on which a goal-reaching controller is measured: layouts
    from CONTROLLER_EVAL_SEED, the moved object cycling over the movable ones, each moved by
    CONTROLLER_EVAL_DISTANCE in a random direction (:func:`moved_goal`)."""
    rng = np.random.default_rng([CONTROLLER_EVAL_SEED, zlib.crc32(task.encode())])
    objects = movable_objects(task)
    out = []
    for k in range(size):
        layout = sample_layout(task, rng)
        angle = rng.uniform(0.0, 2 * np.pi)
        entity = k % len(objects)
        goal = moved_goal(layout.state_vector(), task, entity,
                          CONTROLLER_EVAL_DISTANCE * np.array([np.cos(angle), np.sin(angle)]))
        out.append(ControllerGoal(layout, objects[entity], goal))
    return out


def evaluate_controller(controller, env: gym.Env, goals: list[ControllerGoal],
                        path_length: int = CONTROLLER_PATH_LENGTH, *, code=None, goal_codes=None) -> dict:
    """The controller alone on the fixed goals: one 25-step path from each layout (the instruction
    reset draws for it, whose success ends the path, from a fixed seed per goal). Per kind of
    moved object ("hand", "puck"): the moved object's final and start distance to its goal (cm),
    and the mean final distance of the other movable objects to theirs (cm).

    ``code(observation)`` is what the controller sees and ``goal_codes[k]`` the goal it is given
    for ``goals[k]``: by default the normalised state and goal (GT Hier); IFIG passes its VAE's
    encoding of the picture and of each goal's picture. The distances are always the true ones."""
    task = env.unwrapped.task
    index, objects = movable_indices(task), movable_objects(task)
    code = code or (lambda observation: normalise(observation["state"]))
    goal_codes = [normalise(g.goal) for g in goals] if goal_codes is None else goal_codes
    rows: dict[str, list] = {"hand": [], "puck": []}
    for k, g in enumerate(goals):
        # the seed fixes the instruction reset draws for the layout (its success may end the path early):
        # unseeded, the figures changed from one run to the next
        obs, _ = env.reset(seed=CONTROLLER_EVAL_SEED + k, options={"layout": g.layout.to_dict()})
        start = np.asarray(obs["state"], np.float64)[index].reshape(-1, 2)
        for _ in range(path_length):
            obs, _, terminated, truncated, _ = env.step(controller(code(obs), goal_codes[k]))
            if terminated or truncated:
                break
        final = np.asarray(obs["state"], np.float64)[index].reshape(-1, 2)
        goal, e = g.goal.reshape(-1, 2), objects.index(g.entity)
        others = [float(np.linalg.norm(final[j] - goal[j])) for j in range(len(objects)) if j != e]
        rows["hand" if g.entity == "hand" else "puck"].append(
            (100 * float(np.linalg.norm(final[e] - goal[e])), 100 * float(np.linalg.norm(start[e] - goal[e])),
             100 * float(np.mean(others))))
    return {kind: {"goals": len(v), "final_distance_cm": float(np.mean([r[0] for r in v])),
                   "start_distance_cm": float(np.mean([r[1] for r in v])),
                   "others_distance_cm": float(np.mean([r[2] for r in v]))} for kind, v in rows.items() if v}


def ground_truth(observation) -> np.ndarray:
    """The goal-choosing level's and the controller's view of an observation: the 6-d state in
    normalised units (state_coordinates.py)."""
    return normalise(observation["state"])


def start_context(code, info, start) -> np.ndarray:
    """The episode's start state (normalised): what a SELF instruction's goal is measured from."""
    return np.asarray(start, np.float32)


def goal_context(code, info, start) -> np.ndarray:
    """GT Flat + goal's goal offsets at the current state (state_coordinates.goal_offsets)."""
    return goal_offsets(denormalise(code), info["goals"])


#: What a GT Hier high level sees besides the paper's [state; L(l)] (GoalChoosingEnv's ``context``):
#: nothing (the paper's GT Hier), the episode's start state, or the goal offsets. Each non-paper
#: choice is a variant with its own method record (ifig_bench/methods/__init__.py).
HIGH_CONTEXTS = {"none": None, "start": start_context, "goal": goal_context}
_CONTEXT_DIM = {"none": 0, "start": STATE_DIM, "goal": 2 * len(GOAL_OBJECTS)}
#: The contexts instruction relabelling can keep as they are: those that do not depend on the
#: instruction (the start state; the goal offsets would need recomputing for the new instruction).
RELABEL_CONTEXTS = ("none", "start")


def high_level_observation_space(task: str, context: str = "none") -> spaces.Box:
    """[normalised state (6); L(l)], then the context's entries (unbounded)."""
    n, extra = encoding_dim(task), _CONTEXT_DIM[context]
    low = np.concatenate([np.full(STATE_DIM, -np.inf), np.zeros(n), np.full(extra, -np.inf)]).astype(np.float32)
    high = np.concatenate([np.full(STATE_DIM, np.inf), np.ones(n), np.full(extra, np.inf)]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


@dataclass(frozen=True)
class GTHierConfig:
    """GT Hierarchical's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted;
    every departure is in docs/methods.md with the run that shows it."""

    #: TASK_SPEC: low level "2-layer MLP with 256 hidden units": two hidden layers of 256.
    controller_net: tuple[int, ...] = (256, 256)
    #: TASK_SPEC: high level "2-layer MLP with 128 hidden units": two hidden layers of 128.
    high_net: tuple[int, ...] = (128, 128)
    #: SAC learning rate of both levels (policy, critics and entropy coefficient). TASK_SPEC: 5e-3;
    #: 1e-3 here (rlkit's, docs/methods.md).
    learning_rate: float = 1e-3
    #: TASK_SPEC: batch 64 (both levels).
    batch_size: int = 64
    #: The controller's discount: its paths are 25 steps, a horizon of about 20 (docs/methods.md);
    #: the TASK_SPEC gives IFIG's 0.99.
    controller_gamma: float = 0.95
    #: The high level's discount over its 10 decisions per episode (docs/methods.md); TASK_SPEC 0.99.
    high_gamma: float = 0.9
    #: Target network update rate. Not in the TASK_SPEC for the baselines; IFIG's value.
    tau: float = 0.005
    #: HER: relabelled goals per real transition, from the trajectory's future (as IFIG).
    her_goals_per_transition: int = 4
    #: The controller's training goals move one movable object by at most this (m), a puck's with
    #: the hand behind it (:func:`reachable_goal`); the paper's goals are not described.
    controller_goal_distance: float = 0.15
    #: The high level's goal: the movable objects' current positions plus at most this (m) per
    #: coordinate (the zero action: stay where you are); the paper's goals are absolute states.
    high_goal_step: float = 0.15
    #: TASK_SPEC: 25 controller steps per goal.
    path_length: int = CONTROLLER_PATH_LENGTH
    #: TASK_SPEC: 10 goals per episode.
    goals_per_episode: int = GOALS_PER_EPISODE
    #: What the high level sees besides [state; L(l)] (:data:`HIGH_CONTEXTS`): "none" is the paper's.
    high_context: str = "none"
    #: Where the high level's step is measured from (goal_choosing.GOAL_ANCHORS): the current state
    #: ("current": zero means stay) or the episode's start state ("start": zero means leave the scene
    #: as it began, and a SELF instruction asks for the same action at every decision, which the
    #: paper's observation, without the start, can learn; docs/methods.md). GT Hier uses "start",
    #: GT Hier + goal, whose goal offsets are measured from the current state, "current".
    high_goal_anchor: str = "current"
    #: What the high level's action is (:data:`HIGH_GOAL_FORMS`): "step", a bounded step of every
    #: movable object's position (goal_choosing.RelativeGoals), or "target", one object's target at
    #: most ``high_target_reach`` metres from its anchored position, pursued with controller-shaped
    #: goals of at most ``high_goal_step`` (:class:`TargetGoals`; docs/methods.md).
    high_goal_form: str = "step"
    #: How far from its anchored position a "target" may lie (m): the puck region's span.
    high_target_reach: float = 0.3
    #: The reach of the hand's targets (m), or None: ``high_target_reach``. The task's only hand
    #: goals are SELF ones, GOAL_DISTANCE from the start (TASK_SPEC "Instructions"). Not in the
    #: paper (whose goals are absolute states); None is GT Hier's.
    high_hand_reach: float | None = None
    #: The fraction of the high level's sampled decisions given another instruction feasible for
    #: their episode's start layout, with the reward and termination that instruction gives along
    #: the decision's path (instruction_relabel.DecisionRelabelBuffer; hindsight instruction
    #: relabelling). Not in the paper: 0 is the paper's GT Hier; GT Hier + relabel sets it. Only
    #: with a context the instruction does not change (:data:`RELABEL_CONTEXTS`: none, the start).
    high_instruction_relabel_fraction: float = 0.0
    #: Of the relabelled decisions, the fraction given the feasible instruction the decision brought
    #: closest to done instead of a uniform one (DecisionRelabelBuffer's ``progress_fraction``: HER's
    #: achieved-goal idea for instructions). Not in the paper; 0 (uniform) is GT Hier + relabel's.
    high_relabel_progress_fraction: float = 0.0
    #: The high level's SAC entropy coefficient: "auto" (SB3's: learnt, starting at 1, toward minus
    #: the action's dimension) or a fixed number. Not in the paper; GT Hier keeps "auto".
    high_ent_coef: str | float = "auto"
    #: Episodes of the oracle high level (the instructed object's true goal as its target,
    #: TargetGoals.oracle_action) on training layouts stored in the high level's replay buffer
    #: before it learns (add_demonstrations), at most the phase's own episodes (its decisions /
    #: goals_per_episode: a smoke budget shows few). Not in the paper: 0 is GT Hier's; GT Hier +
    #: relabel + demos sets it (docs/methods.md, session 30: the critic undervalued unseen pushes).
    high_demonstrations: int = 0
    #: Whether instruction relabelling (``high_instruction_relabel_fraction``) also relabels the
    #: demonstrated decisions. False: they are sampled under their own instruction only (session
    #: 31). Not in the paper; True is GT Hier + relabel + demos' session-30 configuration.
    high_demonstration_relabel: bool = True

    def __post_init__(self):
        if self.high_context not in HIGH_CONTEXTS:
            raise ValueError(f"high_context {self.high_context!r} is not one of {', '.join(map(repr, HIGH_CONTEXTS))}")
        anchors = TARGET_ANCHORS if self.high_goal_form == "target" else GOAL_ANCHORS
        if self.high_goal_anchor not in anchors:
            raise ValueError(f"high_goal_anchor {self.high_goal_anchor!r} is not one of "
                             f"{', '.join(map(repr, anchors))} (high_goal_form {self.high_goal_form!r})")
        if self.high_goal_form not in HIGH_GOAL_FORMS:
            raise ValueError(f"high_goal_form {self.high_goal_form!r} is not one of "
                             f"{', '.join(map(repr, HIGH_GOAL_FORMS))}")
        if not 0.0 <= self.high_instruction_relabel_fraction <= 1.0:
            raise ValueError(f"high_instruction_relabel_fraction {self.high_instruction_relabel_fraction!r} "
                             f"is outside [0, 1]")
        if not 0.0 <= self.high_relabel_progress_fraction <= 1.0:
            raise ValueError(f"high_relabel_progress_fraction {self.high_relabel_progress_fraction!r} "
                             f"is outside [0, 1]")
        if self.high_relabel_progress_fraction > 0.0 and self.high_instruction_relabel_fraction == 0.0:
            raise ValueError(f"high_relabel_progress_fraction {self.high_relabel_progress_fraction!r} needs "
                             f"high_instruction_relabel_fraction > 0 (it chooses among the relabelled decisions)")
        if self.high_instruction_relabel_fraction > 0.0 and self.high_context not in RELABEL_CONTEXTS:
            raise ValueError(f"high_instruction_relabel_fraction > 0 needs high_context one of "
                             f"{', '.join(map(repr, RELABEL_CONTEXTS))} (contexts that do not depend on the "
                             f"instruction), got {self.high_context!r}: a context is not relabelled")
        if self.high_ent_coef != "auto" and not (isinstance(self.high_ent_coef, (int, float))
                                                 and not isinstance(self.high_ent_coef, bool)
                                                 and self.high_ent_coef > 0):
            raise ValueError(f"high_ent_coef {self.high_ent_coef!r} is neither 'auto' nor a positive number")
        if (isinstance(self.high_demonstrations, bool) or not isinstance(self.high_demonstrations, int)
                or self.high_demonstrations < 0):
            raise ValueError(f"high_demonstrations {self.high_demonstrations!r} must be a whole number >= 0")
        if self.high_demonstrations and (self.high_goal_form, self.high_goal_anchor) != ("target", "start"):
            raise ValueError(f"high_demonstrations needs high_goal_form 'target' and high_goal_anchor 'start' "
                             f"(an oracle action constant over the episode), got {self.high_goal_form!r} and "
                             f"{self.high_goal_anchor!r}")
        if not isinstance(self.high_demonstration_relabel, bool):
            raise ValueError(f"high_demonstration_relabel {self.high_demonstration_relabel!r} must be True or False")
        if not self.high_demonstration_relabel and not (self.high_demonstrations
                                                        and self.high_instruction_relabel_fraction > 0.0):
            raise ValueError(f"high_demonstration_relabel False needs high_demonstrations > 0 and "
                             f"high_instruction_relabel_fraction > 0, got {self.high_demonstrations!r} and "
                             f"{self.high_instruction_relabel_fraction!r}")
        if self.high_hand_reach is not None:
            if self.high_goal_form != "target":
                raise ValueError(f"high_hand_reach {self.high_hand_reach!r} needs high_goal_form 'target', "
                                 f"got {self.high_goal_form!r}")
            if (isinstance(self.high_hand_reach, bool) or not isinstance(self.high_hand_reach, (int, float))
                    or not self.high_hand_reach > 0):
                raise ValueError(f"high_hand_reach {self.high_hand_reach!r} is neither None nor a positive number")

    def to_dict(self) -> dict:
        out = asdict(self)
        # fields at the value they had before they existed are left out, so the fingerprint of a
        # configuration is the one of the runs made before the field (the same configuration)
        if out["high_context"] == "none":
            del out["high_context"]
        if out["high_goal_anchor"] == "current":
            del out["high_goal_anchor"]
        if out["high_goal_form"] == "step":  # the reach means nothing then
            del out["high_goal_form"], out["high_target_reach"]
        if out["high_instruction_relabel_fraction"] == 0.0:
            del out["high_instruction_relabel_fraction"]
        if out["high_ent_coef"] == "auto":
            del out["high_ent_coef"]
        if out["high_hand_reach"] is None:
            del out["high_hand_reach"]
        if out["high_relabel_progress_fraction"] == 0.0:
            del out["high_relabel_progress_fraction"]
        if out["high_demonstrations"] == 0:
            del out["high_demonstrations"]
        if out["high_demonstration_relabel"]:
            del out["high_demonstration_relabel"]
        return out

    def high_replay_buffer(self, task: str) -> dict:
        """The high level's ``replay_buffer_class`` and ``replay_buffer_kwargs``: SB3's default
        buffer, or with ``high_instruction_relabel_fraction`` the decision-relabelling one (its
        env records each decision's path and the start layout: GTHierTrainer.goal_choosing_env)."""
        if self.high_instruction_relabel_fraction == 0.0:
            return {}
        return {"replay_buffer_class": DecisionRelabelBuffer,
                "replay_buffer_kwargs": {"task": task, "relabel_fraction": self.high_instruction_relabel_fraction,
                                         "path_length": self.path_length,
                                         "progress_fraction": self.high_relabel_progress_fraction,
                                         "context_width": _CONTEXT_DIM[self.high_context]}}


class GTHierTrainer:
    name = "gt-hier"
    phases = ("controller", "high")
    needs_images = False
    controller_file, high_file = "controller.zip", "high_level.zip"
    #: The controller's goal-reaching figures (:func:`evaluate_controller`), written after its phase.
    controller_evaluation_file = "controller_evaluation.json"

    def __init__(self, config: GTHierConfig = GTHierConfig(), name: str = "gt-hier"):
        self.config, self.name = config, name

    def goal_map(self, task: str) -> RelativeGoals | TargetGoals:
        """The high level's action -> goal. Form "step": the movable objects' normalised positions
        (now, or at the episode's start: ``high_goal_anchor``) plus at most ``high_goal_step`` metres
        per coordinate, clipped to their goal boxes. Form "target": :class:`TargetGoals`."""
        c = self.config
        if c.high_goal_form == "target":
            return TargetGoals(task, c.high_target_reach, c.high_goal_step, anchor=c.high_goal_anchor,
                               hand_reach=c.high_hand_reach)
        low, high = movable_box(task)
        return RelativeGoals(movable_indices(task), self.config.high_goal_step / SCALE, normalise(low), normalise(high),
                             anchor=self.config.high_goal_anchor)

    def parameter_counts(self, task: str) -> dict:
        goal = spaces.Box(-np.inf, np.inf, (len(movable_indices(task)),), np.float32)
        controller = sac_policy(spaces.Dict({"observation": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
                                             "achieved_goal": goal, "desired_goal": goal}),
                                spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), np.float32),
                                {"net_arch": list(self.config.controller_net)}, multi_input=True)
        high_level = sac_policy(high_level_observation_space(task, self.config.high_context),
                                self.goal_map(task).action_space,
                                {"net_arch": list(self.config.high_net)})
        out = {"controller": sac_counts(controller), "high_level": sac_counts(high_level)}
        out["trained_total"] = out["controller"]["trained_total"] + out["high_level"]["trained_total"]
        return out

    def hyperparameters(self) -> dict:
        return {**self.config.to_dict(), "parameter_counts": per_task(self.parameter_counts)}

    def plan(self, budget: GTHierBudget) -> list[dict]:
        c = self.config
        return [
            {"phase": "controller", "env_steps": budget.controller.steps,
             "updates": {"sac_128_128": budget.controller.updates()}},
            {"phase": "high", "env_steps": budget.high.steps * c.path_length,
             "updates": {"sac_128_128": budget.high.updates()}},
        ]

    def run_phase(self, phase: str, ctx) -> None:
        getattr(self, f"_phase_{phase}")(ctx)

    def shared_phase_key(self, phase: str, budget: GTHierBudget) -> dict | None:
        """What the controller phase computes from besides task, engine and seed (experiment/
        shared_phases.py): every setting but the high level's (``high_*``) and its budget. So GT Hier
        and GT Hier + goal, whose high levels differ, train it once. The high phase is not shared."""
        if phase != "controller":
            return None
        settings = {k: v for k, v in asdict(self.config).items() if not k.startswith("high_")}
        return {"trainer": "gt-hier", "settings": settings, "budget": asdict(budget.controller)}

    def shared_phase_files(self, phase: str) -> list[str]:
        """The files the controller phase writes besides its checkpoint."""
        return [f"curves/{phase}.csv", f"curves/{phase}_losses.csv", f"probes/{phase}.npz",
                self.controller_evaluation_file]

    def _phase_controller(self, ctx) -> None:
        c, p = self.config, ctx.budget.controller
        torch.manual_seed(ctx.seed)
        base = ctx.make_env(include_image=False)
        rng = np.random.default_rng([ctx.seed, 11])
        probe = []
        for s in PROBE_SEEDS:
            state = np.asarray(base.reset(seed=s)[0]["state"], np.float64)
            code = normalise(state)
            probe.append({"observation": code, "achieved_goal": code[movable_indices(ctx.task)],
                          "desired_goal": normalise(reachable_goal(state, ctx.task, rng, c.controller_goal_distance))})
        resume = ctx.resume_point()
        env = StateGoalEnv(EpisodeLog(base),
                           seed=int(np.random.default_rng([ctx.seed, 12, 0 if resume is None else resume[0]])
                                    .integers(2**31)),
                           path_length=c.path_length, paths_per_reset=c.goals_per_episode,
                           max_goal_distance=c.controller_goal_distance)
        train_freq, gradient_steps = utd_schedule(p.utd)

        def build() -> SAC:
            return FastSAC("MultiInputPolicy", env, learning_rate=c.learning_rate, buffer_size=p.replay_capacity,
                       learning_starts=p.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.controller_gamma,
                       train_freq=train_freq, gradient_steps=gradient_steps, replay_buffer_class=FastHerReplayBuffer,
                       replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition,
                                             "goal_selection_strategy": "future"},
                       policy_kwargs={"net_arch": list(c.controller_net)}, seed=ctx.seed, device="cpu", verbose=0)

        model = train_sac_phase(ctx, env=env, build=build, total_steps=p.steps,
                                checkpoint_every=p.checkpoint_every, model_file=self.controller_file,
                                curve="controller", desc="gt-hier controller (goal reaching, HER)",
                                episode_fields=lambda info: {"final_distance": info.get("distance")}, probe=probe,
                                exact_resume=True)
        env.close()
        evaluation_env = ctx.make_env(include_image=False)
        try:
            figures = evaluate_controller(GoalReachingController(model, achieved=self.achieved(ctx.task)),
                                          evaluation_env, controller_goal_set(ctx.task), c.path_length)
        finally:
            evaluation_env.close()
        atomic_write_json(ctx.run_dir.root / self.controller_evaluation_file, figures)

    def run_metrics(self, run_root) -> dict:
        """What the run's metrics.json adds for this method: the controller's goal reaching."""
        return {"controller_evaluation": read_json(run_root / self.controller_evaluation_file, default=None)}

    def load_controller(self, ctx) -> GoalReachingController:
        # for acting only: no HER buffer (which needs an env), a one-slot plain buffer instead
        model = load_goal_controller(ctx.output("controller") / self.controller_file)
        return GoalReachingController(model, achieved=self.achieved(ctx.task))

    def achieved(self, task: str):
        """The part of the normalised state a goal names: the movable objects' positions."""
        index = movable_indices(task)
        return lambda code: np.asarray(code)[index]

    def goal_choosing_env(self, env: gym.Env, controller) -> GoalChoosingEnv:
        """The high level's MDP: observation [normalised state; L(l)], action a bounded step of the
        movable objects' positions (:meth:`goal_map`). With instruction relabelling, each step's info
        also has the decision's path of states and the start layout (DecisionRelabelBuffer)."""
        task = env.unwrapped.task
        goal_map = self.goal_map(task)
        context = self.config.high_context
        relabel = self.config.high_instruction_relabel_fraction > 0.0
        return GoalChoosingEnv(StartLayoutInfo(env) if relabel else env, ground_truth, controller, goal_map,
                               high_level_observation_space(task, context),
                               goal_steps=self.config.path_length, goals_per_episode=self.config.goals_per_episode,
                               achieved=self.achieved(task), context=HIGH_CONTEXTS[context], record_path=relabel)

    def _phase_high(self, ctx) -> None:
        c, p = self.config, ctx.budget.high
        torch.manual_seed(ctx.seed)
        env = self.goal_choosing_env(EpisodeLog(ctx.make_env(include_image=False)), self.load_controller(ctx))
        probe = [env.reset(seed=s)[0] for s in PROBE_SEEDS]
        train_freq, gradient_steps = utd_schedule(p.utd)
        # never more demonstrated episodes than the phase's own (a smoke budget's few decisions)
        demonstrations = min(c.high_demonstrations, p.steps // c.goals_per_episode)

        def build() -> SAC:
            # room for the demonstrations too: at most goals_per_episode decisions each
            capacity = p.replay_capacity + demonstrations * c.goals_per_episode
            model = FastSAC("MlpPolicy", env, learning_rate=c.learning_rate, buffer_size=capacity,
                            learning_starts=p.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.high_gamma,
                            train_freq=train_freq, gradient_steps=gradient_steps,
                            policy_kwargs={"net_arch": list(c.high_net)}, ent_coef=c.high_ent_coef, seed=ctx.seed,
                            device="cpu", verbose=0, **c.high_replay_buffer(ctx.task))
            if demonstrations:  # once, before learning: a resumed phase has them in its saved buffer
                shown = add_demonstrations(model, env, demonstrations, ctx.seed + DEMONSTRATION_SEED_OFFSET,
                                           relabel=c.high_demonstration_relabel)
                atomic_write_json(ctx.run_dir.root / DEMONSTRATIONS_FILE, {"episodes": demonstrations, **shown})
            return model

        train_sac_phase(ctx, env=env, build=build, total_steps=p.steps,
                        checkpoint_every=p.checkpoint_every, model_file=self.high_file,
                        curve="high_level", desc="gt-hier high level (25 env steps per goal)", loss_every=1,
                        step_key="decision", unit="goal", probe=probe, exact_resume=True)
        env.close()

    def make_policy(self, ctx) -> HierarchicalPolicy:
        high = SAC.load(ctx.output("high") / self.high_file, device="cpu", custom_objects={"buffer_size": 1})
        return HierarchicalPolicy(ground_truth, self.load_controller(ctx), high, self.goal_map(ctx.task),
                                  self.config.path_length, context=HIGH_CONTEXTS[self.config.high_context])
