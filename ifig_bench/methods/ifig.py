"""IFIG (Kanu et al. 2020): imagine a visual goal, then reach it.

Phases, each resumable from its last checkpoint (see ifig_bench/experiment/runner.py for the context):

1. ``explore``: frames from uniformly random actions, a fresh seeded training layout every
   ``explore_layout_steps`` steps (so 5,000 frames show 5,000 layouts, not the 20 of one layout per
   250-step episode); the number of distinct layouts goes to ``explore_summary.json``.
2. ``vae``: the beta-VAE (:mod:`.vae`) on those frames, less the frames of some layouts it is
   measured on (held out); z = encoder mean. Its reconstruction error per object (arm, each puck,
   landmark, table) and how well its code locates each entity on the held-out layouts
   (:mod:`.latent_probe`) go to ``vae_report.json``.
3. ``skewfit``: the task-agnostic goal-reaching controller: SB3 SAC (MLP 400-300) on
   :class:`~.skewfit.LatentGoalEnv` with Skew-Fit's relabelling
   (:class:`~.skewfit.SkewFitReplayBuffer`: rollout / VAE-prior / future goals); rollout
   goals drawn from the visited frames skewed by p(z)^-1 (:mod:`.skewfit`); after each round the
   VAE is fine-tuned on skewed frames and the replay buffer and goal pool are re-encoded. At the
   end the controller is measured on fixed goal pictures (``controller_evaluation.json``: the true
   final distance in cm of the moved hand or puck, the figure GT Hier's controller reports).
4. ``meta``: the meta-controller: SB3 SAC (MLP 128-128) on
   :class:`~.goal_choosing.GoalChoosingEnv` with the VAE as its encoder (observation [z_t; L(l)],
   action a bounded latent step from the episode's first encoding (``meta_goals="relative"``:
   the zero action asks for the scene as it began) or, as the paper, an absolute latent goal in
   the VAE's latent box (``"absolute"``); 25 frozen-controller steps per goal, 10 goals per
   episode, task reward).

The phases are disjoint (TASK_SPEC): the controller is frozen in phase 4, so no off-policy
correction is needed. This module is the glue between SB3 and the hand-written parts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC

from ifig_bench.files import atomic_write_json, atomic_write_via, read_json
from ifig_bench.methods.budgets import IFIGBudget
from ifig_bench.methods.fast_sac import FastSAC, fast_float32_matmul
from ifig_bench.methods.goal_choosing import (
    CONTROLLER_PATH_LENGTH,
    GOALS_PER_EPISODE,
    AbsoluteGoals,
    GoalChoosingEnv,
    GoalReachingController,
    HierarchicalPolicy,
    RelativeGoals,
)
from ifig_bench.methods.gt_hier import (
    ControllerGoal,
    GTHierConfig,
    controller_goal_set,
    draw_reachable_goal,
    evaluate_controller,
)
from ifig_bench.methods.latent_probe import held_out_layouts, probe_entities
from ifig_bench.methods.resume import EpisodeLog
from ifig_bench.methods.sac import (
    RNG_FILE,
    NonFiniteGuard,
    act_deterministic,
    capture_random_state,
    count,
    load_goal_controller,
    load_random_state,
    restore_random_state,
    sac_counts,
    sac_losses,
    sac_policy,
    save_pickle,
    train_sac_phase,
    utd_schedule,
)
from ifig_bench.methods.skewfit import (
    SKEW_ALPHA,
    GoalPool,
    LatentGoalEnv,
    SkewFitReplayBuffer,
    reencode_replay_buffer,
)
from ifig_bench.methods.state_coordinates import movable_objects
from ifig_bench.methods.vae import (
    BetaVAE,
    NonFiniteLoss,
    VAEConfig,
    latent_bounds,
    object_reconstruction_errors,
    reconstruction_error,
    train_vae,
)
from tasks import spec
from tasks.instructions import encoding_dim
from tasks.layout import Layout

#: How the meta-controller's action becomes a latent goal (IFIGConfig.meta_goals).
META_GOALS = ("relative", "absolute")
#: Where the controller's rollout goals come from in the Skew-Fit phase (IFIGConfig.controller_goals):
#: "pool", Skew-Fit's (frames seen, drawn by p(z)^alpha), or "layout" (LayoutGoalPictures).
CONTROLLER_GOALS = ("pool", "layout")


@dataclass(frozen=True)
class IFIGConfig:
    """IFIG's hyperparameters: TASK_SPEC "Agents" (the paper's values) unless noted. Its budget
    (steps and updates per phase) is the preset's :class:`~ifig_bench.methods.budgets.IFIGBudget`."""

    #: The beta-VAE (ifig_bench/methods/vae.py documents each field): TASK_SPEC's, with 16 latents
    #: (the paper: 6) and the pixels that are not table weighted 100 times. With 6 and the plain loss
    #: the code said nothing about where the puck was on layouts it had not trained on
    #: (docs/methods.md, "IFIG's latent code").
    vae: VAEConfig = field(default_factory=lambda: VAEConfig(latent_dim=16, foreground_weight=100.0))
    #: Controller (goal reaching) SAC MLP (TASK_SPEC: 400-300).
    controller_net: tuple[int, ...] = (400, 300)
    #: Meta-controller SAC MLP (TASK_SPEC: 128-128).
    meta_net: tuple[int, ...] = (128, 128)
    #: TASK_SPEC: batch 64 (both SACs).
    batch_size: int = 64
    #: TASK_SPEC: discount 0.99.
    gamma: float = 0.99
    #: TASK_SPEC: policy lr and value lr 0.005.
    learning_rate: float = 0.005
    #: TASK_SPEC: target update rate 0.005.
    tau: float = 0.005
    #: Skew-Fit's exponent (TASK_SPEC: -1).
    skew_alpha: float = SKEW_ALPHA
    #: HER: relabelled goals per real transition, from the future of the trajectory (SB3 default 4).
    #: Unused by Skew-Fit's relabelling (the two fractions below), kept for SB3's buffer signature.
    her_goals_per_transition: int = 4
    #: Skew-Fit's relabelling (rlkit's pusher: 0.2 rollout, 0.5 VAE prior, 0.3 future): the
    #: fraction of each batch that keeps its rollout goal, and the fraction relabelled with a goal
    #: drawn from the VAE's prior; the rest get a future goal of the same trajectory. Ours: no
    #: prior goals (a draw from N(0, I) is a scene no path reaches; with reachable rollout goals the
    #: controller then took the hand to 3.3 cm of a goal picture where 0.5 left it at 4.3:
    #: docs/methods.md), so 0.2 rollout and 0.8 future, GT Hier's HER.
    relabel_rollout_fraction: float = 0.2
    relabel_prior_fraction: float = 0.0
    #: The controller's SAC learning rate and batch (the meta-controller keeps ``learning_rate``
    #: and ``batch_size``): docs/methods.md, the departures table.
    controller_learning_rate: float = 1e-3
    controller_batch_size: int = 256
    #: Exploration: frames from one layout before a fresh seeded one (the paper is silent; one
    #: layout per 250-step episode gave the VAE 20 layouts in 5,000 frames, and one per 25 frames,
    #: 200 layouts, too few for its code to locate the hand on new ones: docs/methods.md).
    explore_layout_steps: int = 1
    #: The meta-controller's goals: "relative" (anchored at the episode's first encoding, a step of
    #: at most ``meta_goal_step`` of the latent box's width per dimension) or "absolute" (the paper).
    meta_goals: str = "relative"
    meta_goal_step: float = 0.5
    #: The controller's rollout goals (CONTROLLER_GOALS): "pool" is Skew-Fit's; "layout" (ours) is
    #: a picture of the scene the path starts in with one movable object moved by at most
    #: ``controller_goal_distance`` (GT Hier's controller goals, drawn as pictures:
    #: LayoutGoalPictures). At `quick` on the fixed goal pictures: hand 7.5 cm from its goal with
    #: "pool", 3.3 with "layout" (docs/methods.md).
    controller_goals: str = "layout"
    controller_goal_distance: float = GTHierConfig.controller_goal_distance  # GT Hier's (0.15 m), one place
    #: Controller path length (TASK_SPEC: 25).
    path_length: int = CONTROLLER_PATH_LENGTH
    #: Goals per episode (TASK_SPEC: 10, so 250 steps).
    goals_per_episode: int = GOALS_PER_EPISODE

    def __post_init__(self):
        if self.meta_goals not in META_GOALS:
            raise ValueError(f"unknown meta_goals {self.meta_goals!r}; allowed: {', '.join(META_GOALS)}")
        if self.controller_goals not in CONTROLLER_GOALS:
            raise ValueError(f"unknown controller_goals {self.controller_goals!r}; "
                             f"allowed: {', '.join(CONTROLLER_GOALS)}")
        if self.explore_layout_steps < 1:
            raise ValueError(f"explore_layout_steps = {self.explore_layout_steps!r}; expected at least 1")
        if not 0.0 < self.meta_goal_step <= 1.0:
            raise ValueError(f"meta_goal_step = {self.meta_goal_step!r}; expected a fraction in (0, 1]")

    def to_dict(self) -> dict:
        return asdict(self)

    def goal_map(self, low, high):
        """The meta-controller's action -> latent goal (``meta_goals``)."""
        low, high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        if self.meta_goals == "absolute":
            return AbsoluteGoals(low, high)
        return RelativeGoals(np.arange(len(low)), self.meta_goal_step * (high - low), low, high, anchor="start")


def latent_encoder(vae: BetaVAE):
    """The goal-choosing level's view of an observation: z = encoder mean of the image."""
    return lambda observation: vae.encode(observation["image"])


def meta_controller_env(env, vae: BetaVAE, controller, low, high, *, goal_steps: int = CONTROLLER_PATH_LENGTH,
                        goals_per_episode: int = GOALS_PER_EPISODE, goal_map=None) -> GoalChoosingEnv:
    """The meta-controller's MDP: observation [z_t; L(l)], action -> a latent goal in [low, high]
    by ``goal_map`` (IFIGConfig.goal_map; absolute goals, the paper's, when None)."""
    if "image" not in env.observation_space.spaces:
        raise ValueError("the meta-controller needs an env made with include_image=True")
    d = vae.config.latent_dim + env.observation_space["instruction"].shape[0]
    goal_map = AbsoluteGoals(low, high) if goal_map is None else goal_map
    return GoalChoosingEnv(env, latent_encoder(vae), controller, goal_map,
                           spaces.Box(-np.inf, np.inf, (d,), np.float32), goal_steps=goal_steps,
                           goals_per_episode=goals_per_episode)


#: Fixed (start, goal) pairs on which the controller is measured before training and after each round.
PROBE_PATHS = 8
#: In a goal picture where a puck has moved, the hand stands this far behind the puck along the
#: push (a layout needs spec.HAND_PUCK_CLEARANCE between hand and puck; GT Hier's state goals put
#: the hand 6 cm behind, which no picture of a valid layout can show).
PICTURE_HAND_BEHIND_PUCK = spec.HAND_PUCK_CLEARANCE + 0.005


def goal_picture_layout(goal: ControllerGoal, task: str) -> Layout | None:
    """The layout whose picture shows controller goal ``goal`` (gt_hier.controller_goal_set): the
    goal's movable objects where the goal puts them, the landmark where it was; for a moved puck
    the hand PICTURE_HAND_BEHIND_PUCK behind it along the push. None where that is no valid layout
    (a goal beyond a puck's sampling region, say)."""
    names = movable_objects(task)
    moved = np.asarray(goal.goal, np.float64).reshape(-1, 2)
    positions = goal.layout.to_dict()
    for name, xy in zip(names, moved):
        positions[name] = xy.tolist()
    if goal.entity != "hand":
        puck = moved[names.index(goal.entity)]
        push = puck - goal.layout.position(goal.entity)
        if np.linalg.norm(push) < 1e-9:
            return None
        hand = puck - PICTURE_HAND_BEHIND_PUCK * push / np.linalg.norm(push)
        positions["hand"] = spec.HAND_WORKSPACE.clip(hand).tolist()
    try:
        return Layout.from_positions(task, positions)
    except ValueError:
        return None


class LayoutGoalPictures:
    """Controller goals a path can reach, as pictures (IFIGConfig.controller_goals = "layout").

    Skew-Fit draws a path's goal from the frames seen so far; with a fresh layout every episode
    nearly all of them show another layout: a landmark elsewhere, pucks elsewhere, a scene no
    25-step path reaches. This draws GT Hier's kind of goal instead (gt_hier.draw_reachable_goal:
    one movable object moved by at most ``max_distance`` from where it is now, the rest where they
    are) and renders it on a second env of the same engine (``env``, reset to that layout; the
    training env is not touched), the hand behind a pushed puck as goal_picture_layout places it.
    It reads the true state to build the goal, as the environment's own goal sampler would; the
    controller still sees pictures only. Returns None after ``attempts`` draws with no valid
    layout (a puck pushed out of its sampling region, say): the caller falls back to the pool."""

    def __init__(self, env, max_distance: float, attempts: int = 20):
        self.env, self.max_distance, self.attempts = env, float(max_distance), int(attempts)
        self.task = env.unwrapped.task
        self.names = movable_objects(self.task)
        self.definition = spec.get_task(self.task)

    def current_layout(self, state) -> Layout:
        """The scene now as a Layout, unvalidated (mid-episode a puck may sit where no layout may)."""
        xy = dict(zip(self.definition.state_names, map(tuple, np.asarray(state, np.float64).reshape(-1, 2).tolist())))
        return Layout(self.task, xy["hand"], tuple((o, xy[o]) for o in self.definition.objects))

    def __call__(self, state, rng: np.random.Generator) -> np.ndarray | None:
        drawn = self.draw(state, rng)
        return None if drawn is None else drawn[2]

    def draw(self, state, rng: np.random.Generator) -> tuple[str, Layout, np.ndarray] | None:
        """(the moved object's name, the picture's layout, the picture), or None (``__call__``)."""
        if state is None:
            raise ValueError("LayoutGoalPictures needs the env's true state (an env with a 'state' observation)")
        now = self.current_layout(state)
        for _ in range(self.attempts):
            entity, goal = draw_reachable_goal(state, self.task, rng, self.max_distance)
            layout = goal_picture_layout(ControllerGoal(now, self.names[entity], goal), self.task)
            if layout is None:
                continue
            try:
                obs, _ = self.env.reset(seed=int(rng.integers(2**31)), options={"layout": layout.to_dict()})
            except ValueError:  # no instruction is feasible there: the env refuses the layout
                continue
            return self.names[entity], layout, obs["image"]
        return None


def picture_goal_set(env) -> tuple[list[ControllerGoal], np.ndarray]:
    """GT Hier's fixed controller goals (gt_hier.controller_goal_set) that a picture can show, as
    (goal, picture) on ``env``'s engine: each goal's state is the picture layout's (so a puck goal's
    hand is PICTURE_HAND_BEHIND_PUCK behind the puck). Fixed and reproducible: the same goals and
    pictures on every call."""
    task = env.unwrapped.task
    names = movable_objects(task)
    goals, pictures = [], []
    for k, goal in enumerate(controller_goal_set(task)):
        layout = goal_picture_layout(goal, task)
        if layout is None:
            continue
        try:
            obs, _ = env.reset(seed=k, options={"layout": layout.to_dict()})
        except ValueError:  # no instruction is feasible for that layout: no picture through the env
            continue
        goals.append(ControllerGoal(goal.layout, goal.entity,
                                    np.concatenate([layout.position(n) for n in names])))
        pictures.append(obs["image"])
    return goals, np.stack(pictures)


def evaluate_picture_controller(controller, vae: BetaVAE, env, path_length: int = CONTROLLER_PATH_LENGTH) -> dict:
    """IFIG's controller alone on :func:`picture_goal_set`: it sees its encoder's latent of each
    picture and is given the latent of each goal picture; the figures are gt_hier.evaluate_controller's
    (true distances in cm, and the number of goals per kind)."""
    goals, pictures = picture_goal_set(env)
    return evaluate_controller(controller, env, goals, path_length, code=lambda obs: vae.encode(obs["image"]),
                               goal_codes=list(vae.encode(pictures)))


def controller_probe(model: SAC, vae: BetaVAE, env, goal_images: np.ndarray, seed: int,
                     path_length: int = CONTROLLER_PATH_LENGTH) -> dict:
    """The controller's deterministic reaching on fixed pairs: start layouts from fixed seeds,
    goals from fixed exploration frames, both encoded with the current VAE. Returns the mean
    initial and final latent distance (the learning signal that does not depend on which goals
    Skew-Fit happened to sample)."""
    goals = vae.encode(goal_images)
    initial, final = [], []
    for k, goal in enumerate(goals):
        obs, _ = env.reset(seed=int(seed) * 1000 + k)
        z = vae.encode(obs["image"])
        initial.append(float(np.linalg.norm(z - goal)))
        for _ in range(path_length):
            action = act_deterministic(model, {"observation": z, "achieved_goal": z, "desired_goal": goal})
            obs, _, terminated, truncated, _ = env.step(action)
            z = vae.encode(obs["image"])
            if terminated or truncated:
                break
        final.append(float(np.linalg.norm(z - goal)))
    return {"initial_latent_distance": float(np.mean(initial)), "final_latent_distance": float(np.mean(final))}


def path_logger(wrapper: LatentGoalEnv, curve, bar):
    """The Skew-Fit phase's per-step hook (for NonFiniteGuard): advances ``bar`` and appends one
    ``curve`` row per path ``wrapper`` finished since the last call. Also what
    benchmarks/test_speed_training.py runs as "ours"."""
    logged = len(wrapper.path_distances)

    def log_paths(callback):
        nonlocal logged
        bar.update(1)
        while logged < len(wrapper.path_distances):
            logged += 1
            curve.append({"env_step": callback.model.num_timesteps, "path": logged,
                          "final_latent_distance": wrapper.path_distances[logged - 1],
                          **sac_losses(callback.model)})
            if logged % 20 == 0:
                recent = wrapper.path_distances[-20:]
                bar.set_postfix(latent_dist=f"{np.mean(recent):.2f}")
                curve.flush()

    return log_paths


class IFIGTrainer:
    """The IFIG method for the runner: phases, the evaluation policy, pictures."""

    name = "ifig"
    phases = ("explore", "vae", "skewfit", "meta")
    needs_images = True
    explore_summary_file = "explore_summary.json"
    vae_report_file = "vae_report.json"
    controller_evaluation_file = "controller_evaluation.json"

    def run_metrics(self, run_root) -> dict:
        """What the run's metrics.json adds: exploration coverage, the VAE's per-object
        reconstruction, the controller's goal reaching on fixed goal pictures."""
        return {"exploration": read_json(run_root / self.explore_summary_file, default=None),
                "vae_reconstruction": read_json(run_root / self.vae_report_file, default=None),
                "controller_evaluation": read_json(run_root / self.controller_evaluation_file, default=None)}

    def _report_vae(self, ctx, key: str, vae, data: dict) -> None:
        """The VAE on the held-out layouts' frames (:meth:`_exploration`): reconstruction error
        per object, and how well its code locates each entity (latent_probe.py)."""
        task = spec.get_task(ctx.task)
        held_out = data["held_out"]
        report = read_json(ctx.run_dir.root / self.vae_report_file, default=None) or {}
        report[key] = object_reconstruction_errors(vae, data["images"][held_out], task.objects)
        if data["states"] is not None:
            codes = vae.encode(data["images"])
            report[f"{key}_latent_probe"] = probe_entities(codes[~held_out], data["states"][~held_out],
                                                           codes[held_out], data["states"][held_out], task.state_names)
        atomic_write_json(ctx.run_dir.root / self.vae_report_file, report)

    def __init__(self, config: IFIGConfig = IFIGConfig()):
        self.config = config

    def hyperparameters(self) -> dict:
        return self.config.to_dict()

    def parameter_counts(self, task: str) -> dict:
        return ifig_counts(task, self.config)

    def plan(self, budget: IFIGBudget) -> list[dict]:
        """What each phase costs: env steps (rendered) and gradient updates by network."""
        c = self.config
        return [
            {"phase": "explore", "env_steps": budget.explore_steps, "updates": {}},
            {"phase": "vae", "env_steps": 0, "updates": {"vae": budget.vae_updates}},
            {"phase": "skewfit", "env_steps": budget.controller.steps,
             "updates": {"sac_400_300": budget.controller.updates(),
                         "vae": budget.skewfit_rounds * budget.vae_finetune_updates}},
            {"phase": "meta", "env_steps": budget.meta.steps * c.path_length,
             "updates": {"sac_128_128": budget.meta.updates()}},
        ]

    def run_phase(self, phase: str, ctx) -> None:
        getattr(self, f"_phase_{phase}")(ctx)

    # -- phase 1 ------------------------------------------------------------------------------
    def _phase_explore(self, ctx) -> None:
        n, per_layout = ctx.budget.explore_steps, self.config.explore_layout_steps
        env = ctx.make_env(include_image=True)
        rng = np.random.default_rng([ctx.seed, 1])
        images = np.zeros((n, 48, 48, 3), np.uint8)
        # the true state and which layout each frame shows: for the VAE's report only (held-out
        # layouts, latent_probe.py); no network is trained on them
        states = np.zeros((n, *env.observation_space["state"].shape), np.float32)
        layout_ids = np.zeros(n, np.int64)
        layouts: set[tuple] = set()
        resets = 0

        def fresh_layout():  # a seeded training layout (the evaluation set is never drawn here)
            nonlocal resets
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            layouts.add(tuple(np.round(env.unwrapped.layout.state_vector(), 6)))
            resets += 1
            return obs

        obs, since_reset = fresh_layout(), 0
        bar = ctx.progress(n, "explore (random actions)", unit="step")
        for k in range(n):
            images[k], states[k], layout_ids[k] = obs["image"], obs["state"], resets
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            since_reset += 1
            if terminated or truncated or since_reset >= per_layout:
                obs, since_reset = fresh_layout(), 0
            bar.update(1)
        bar.close()
        env.close()
        summary = {"frames": n, "distinct_layouts": len(layouts), "steps_per_layout": per_layout}
        atomic_write_json(ctx.run_dir.root / self.explore_summary_file, summary)
        ctx.checkpoint(n, lambda folder: _savez(folder / "images.npz", images=images, states=states,
                                                layout_ids=layout_ids))

    def _exploration(self, ctx) -> dict:
        """The exploration frames split into the VAE's training frames and held-out frames of
        other layouts (``held_out``: a mask; the same split on every call for a seed), with their
        true states (None for an explore checkpoint written before they were saved)."""
        saved = np.load(ctx.output("explore") / "images.npz")
        images = saved["images"]
        if "layout_ids" in saved:
            layout_ids, states = saved["layout_ids"], saved["states"]
        else:  # older checkpoints: consecutive runs of explore_layout_steps frames
            layout_ids, states = np.arange(len(images)) // self.config.explore_layout_steps, None
        held_out = held_out_layouts(layout_ids, min(256, len(images) // 5), np.random.default_rng([ctx.seed, 2]))
        return {"images": images, "states": states, "held_out": held_out}

    # -- phase 2 ------------------------------------------------------------------------------
    def _phase_vae(self, ctx) -> None:
        data = self._exploration(ctx)
        images, held_out = data["images"][~data["held_out"]], data["images"][data["held_out"]]
        rng = np.random.default_rng([ctx.seed, 2])
        torch.manual_seed(ctx.seed)
        vae = BetaVAE(self.config.vae)
        vae.set_background(images)
        curve = ctx.curve("vae", "update")
        curve.truncate(None)  # the phase has one checkpoint, at its end: a restart redoes it all
        updates = ctx.budget.vae_updates
        every = max(1, updates // 100)
        bar = ctx.progress(updates, "vae (beta-VAE on exploration frames)", unit="upd")

        def on_update(k, losses):
            bar.update(1)
            if k % every == 0 or k == updates - 1:
                curve.append({"update": k + 1, **losses,
                              "held_out_reconstruction": reconstruction_error(vae, held_out)})
                vae.train()
                bar.set_postfix(recon=f"{losses['reconstruction']:.1f}")

        try:
            train_vae(vae, images, updates, rng, on_update=on_update)
        finally:
            bar.close()
            curve.flush()
        low, high = latent_bounds(vae.encode(images))
        ctx.figure_reconstructions(vae, held_out[:8], "vae_reconstructions_pretrained.png")
        self._report_vae(ctx, "pretrained", vae, data)
        ctx.checkpoint(updates, lambda folder: vae.save(folder / "vae.pt", {"low": low, "high": high}))

    # -- phase 3 ------------------------------------------------------------------------------
    def _phase_skewfit(self, ctx) -> None:
        c, p = self.config, ctx.budget
        torch.manual_seed(ctx.seed)
        data = self._exploration(ctx)
        explore = data["images"][~data["held_out"]]  # goals and fine-tuning frames: training layouts only
        steps_per_round = max(c.path_length, (p.controller.steps // p.skewfit_rounds) // c.path_length * c.path_length)
        total = steps_per_round * p.skewfit_rounds
        # every frame seen, a reset frame per path at most, and a goal picture per path
        capacity = len(explore) + total + 2 * (total // c.path_length) + 64
        pool = GoalPool(capacity, latent_dim=c.vae.latent_dim, alpha=c.skew_alpha)
        resume = ctx.resume_point()
        env = EpisodeLog(ctx.make_env(include_image=True))
        restored = None
        if resume is None:
            vae, _ = BetaVAE.load(ctx.output("vae") / "vae.pt")
            pool.add_many(explore, vae.encode(explore))
            done_rounds = 0
        else:
            step, folder, extra = resume
            vae, _ = BetaVAE.load(folder / "vae.pt")
            saved = np.load(folder / "pool.npz")
            pool.load_state({"images": saved["images"], "latents": saved["latents"]})
            done_rounds = int(extra["round"])
            if (folder / RNG_FILE).exists():  # older checkpoints resume with fresh draws
                restored = load_random_state(folder / RNG_FILE)
        pool.update_weights(np.random.default_rng([ctx.seed, 3]))
        if restored is not None:  # the weights the uninterrupted run had after its last re-encoding
            pool._weights = saved["weights"].copy()
        picture_env = ctx.make_env(include_image=True) if c.controller_goals == "layout" else None
        goal_pictures = None if picture_env is None else LayoutGoalPictures(picture_env, c.controller_goal_distance)
        wrapper = LatentGoalEnv(env, vae, pool,
                                seed=int(np.random.default_rng([ctx.seed, 4, done_rounds]).integers(2**31)),
                                path_length=c.path_length, paths_per_reset=c.goals_per_episode,
                                goal_pictures=goal_pictures)
        if resume is None:
            train_freq, gradient_steps = utd_schedule(p.controller.utd)
            model = FastSAC(
                "MultiInputPolicy", wrapper, learning_rate=c.controller_learning_rate,
                buffer_size=total + 1 if p.controller.buffer_size is None else p.controller.buffer_size,
                learning_starts=p.controller.learning_starts, batch_size=c.controller_batch_size, tau=c.tau,
                gamma=c.gamma, train_freq=train_freq, gradient_steps=gradient_steps,
                replay_buffer_class=SkewFitReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition,
                                      "goal_selection_strategy": "future",
                                      "rollout_fraction": c.relabel_rollout_fraction,
                                      "prior_fraction": c.relabel_prior_fraction},
                policy_kwargs={"net_arch": list(c.controller_net)}, seed=ctx.seed, device="cpu", verbose=0,
                matmul_precision=fast_float32_matmul(),
            )
        else:
            model = FastSAC.load(folder / "controller.zip", env=wrapper, device="cpu")
            model.matmul_precision = fast_float32_matmul()  # this machine's, whatever saved the checkpoint
            # with the env's state, the HER trajectory under way goes on; without, it is cut
            model.load_replay_buffer(folder / "replay_buffer.pkl", truncate_last_traj=restored is None)
            wrapper.transitions = [tuple(t) for t in saved["transitions"].tolist()]
            wrapper.path_distances = saved["path_distances"].tolist()
        curve = ctx.curve("controller", "env_step")
        curve.truncate(model.num_timesteps if resume is not None else None)
        bar = ctx.progress(total, "skewfit (goal-reaching controller)", unit="step", initial=model.num_timesteps)
        guard = NonFiniteGuard(path_logger(wrapper, curve, bar))
        finetune_rng = np.random.default_rng([ctx.seed, 5, done_rounds])
        probe_env = ctx.make_env(include_image=True)
        probe_goals = explore[np.random.default_rng([ctx.seed, 7]).choice(len(explore), PROBE_PATHS, replace=False)]
        probe_curve = ctx.curve("controller_probe", "env_step")
        probe_curve.truncate(model.num_timesteps if resume is not None else None)
        if resume is None:
            probe_curve.append({"env_step": 0, "round": 0,
                                **controller_probe(model, vae, probe_env, probe_goals, ctx.seed)})
            probe_curve.flush()
        if restored is not None:  # every generator and the env where the checkpoint found them
            restore_random_state(model, wrapper, restored)
            finetune_rng.bit_generator.state = restored["finetune"]
        try:
            for round_index in range(done_rounds, p.skewfit_rounds):
                model.learn(steps_per_round, reset_num_timesteps=False, callback=guard, progress_bar=False)
                # Skew-Fit: fine-tune the VAE on frames drawn by p(z)^alpha, then re-encode
                old = pool.latents[: pool.size].copy()
                pool.update_weights(finetune_rng)
                train_vae(vae, pool.images[: pool.size], p.vae_finetune_updates, finetune_rng, weights=pool.weights)
                pool.reencode(vae)
                reencode_replay_buffer(model.replay_buffer, wrapper.transition_log(), old, pool.latents[: pool.size])
                model._last_obs = {k: v[None] for k, v in wrapper.refresh_latents().items()}
                curve.flush()
                probe_curve.append({"env_step": model.num_timesteps, "round": round_index + 1,
                                    **controller_probe(model, vae, probe_env, probe_goals, ctx.seed)})
                probe_curve.flush()
                low, high = latent_bounds(pool.latents[: pool.size])
                ctx.checkpoint(model.num_timesteps,
                               lambda folder: self._save_controller(folder, model, vae, pool, wrapper, low, high,
                                                                    finetune_rng),
                               {"round": round_index + 1})
        except NonFiniteLoss:
            curve.flush()
            model.save(ctx.run_dir.path("failed_controller.zip"))
            raise
        finally:
            bar.close()
        folder = ctx.output("skewfit")
        vae, _ = BetaVAE.load(folder / "vae.pt")
        ctx.figure_reconstructions(vae, pool.images[np.random.default_rng(0).choice(pool.size, 8, replace=False)],
                                   "vae_reconstructions.png")
        self._report_vae(ctx, "final", vae, data)
        env.close()
        probe_env.close()
        if picture_env is not None:
            picture_env.close()
        evaluation_env = ctx.make_env(include_image=True)
        try:
            vae, controller, _, _ = self.load_controller(ctx)
            figures = evaluate_picture_controller(controller, vae, evaluation_env, c.path_length)
        finally:
            evaluation_env.close()
        # where this phase's rollout goals came from (after a resume: since the resume)
        figures["goal_source"] = {"controller_goals": c.controller_goals, "pictures": wrapper.picture_goals,
                                  "pool": (wrapper.fallback_goals if goal_pictures is not None
                                           else len(wrapper.path_distances))}
        atomic_write_json(ctx.run_dir.root / self.controller_evaluation_file, figures)

    @staticmethod
    def _save_controller(folder: Path, model, vae, pool, wrapper, low, high, finetune_rng) -> None:
        model.save(folder / "controller.zip")
        model.save_replay_buffer(folder / "replay_buffer.pkl")
        vae.save(folder / "vae.pt", {"low": low, "high": high})
        _savez(folder / "pool.npz", images=pool.images[: pool.size], latents=pool.latents[: pool.size],
               transitions=wrapper.transition_log(), path_distances=np.asarray(wrapper.path_distances, np.float64),
               weights=pool.weights)
        # every generator and where the env stands: a resumed phase is the uninterrupted one
        save_pickle(folder / RNG_FILE, {**capture_random_state(model, wrapper),
                                        "finetune": finetune_rng.bit_generator.state})

    # -- phase 4 ------------------------------------------------------------------------------
    def load_controller(self, ctx):
        folder = ctx.output("skewfit")
        vae, extra = BetaVAE.load(folder / "vae.pt")
        # for acting only: no HER buffer (which needs an env), a one-slot plain buffer instead
        model = load_goal_controller(folder / "controller.zip")
        controller = GoalReachingController(model)
        return vae, controller, np.asarray(extra["low"], np.float32), np.asarray(extra["high"], np.float32)

    def _phase_meta(self, ctx) -> None:
        c, p = self.config, ctx.budget.meta
        torch.manual_seed(ctx.seed)
        vae, controller, low, high = self.load_controller(ctx)
        env = meta_controller_env(EpisodeLog(ctx.make_env(include_image=True)), vae, controller, low, high,
                                  goal_steps=c.path_length, goals_per_episode=c.goals_per_episode,
                                  goal_map=c.goal_map(low, high))
        env.reset(seed=int(np.random.default_rng([ctx.seed, 6]).integers(2**31)))
        train_freq, gradient_steps = utd_schedule(p.utd)

        def build() -> SAC:
            return FastSAC(
                "MlpPolicy", env, learning_rate=c.learning_rate, buffer_size=p.replay_capacity,
                learning_starts=p.learning_starts, batch_size=c.batch_size, tau=c.tau, gamma=c.gamma,
                train_freq=train_freq, gradient_steps=gradient_steps,
                policy_kwargs={"net_arch": list(c.meta_net)}, seed=ctx.seed, device="cpu", verbose=0,
            )

        # chunks of checkpoint_every decisions, each a checkpoint; curves/meta.csv per episode
        train_sac_phase(ctx, env=env, build=build, total_steps=p.steps, checkpoint_every=p.checkpoint_every,
                        model_file="meta_controller.zip", curve="meta", step_key="meta_step", unit="goal",
                        loss_every=1, desc="meta (meta-controller, 25 env steps per goal)", exact_resume=True)
        env.close()

    # -- evaluation ---------------------------------------------------------------------------
    def make_policy(self, ctx) -> HierarchicalPolicy:
        vae, controller, low, high = self.load_controller(ctx)
        meta = SAC.load(ctx.output("meta") / "meta_controller.zip", device="cpu", custom_objects={"buffer_size": 1})
        return HierarchicalPolicy(latent_encoder(vae), controller, meta, self.config.goal_map(low, high),
                                  self.config.path_length)

    def figures(self, ctx, env, policy, episodes) -> None:
        """Paper Figures 4 and 6: per episode the initial image, the decoded latent goals in
        order, and the final image."""
        vae, _ = BetaVAE.load(ctx.output("skewfit") / "vae.pt")  # the policy's encoder, to decode its goals
        rows = []
        for episode in episodes:
            obs, info = env.reset(options=episode.reset_options())
            first = obs["image"]
            policy.reset(obs, info)
            while True:
                obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
                if terminated or truncated:
                    break
            rows.append((episode, first, vae.decode(np.stack(policy.goals)), obs["image"], info))
        ctx.figure_imagined_goals(rows, "imagined_goals.png")


def _savez(path: Path, **arrays) -> None:
    atomic_write_via(path, lambda tmp: np.savez(tmp, **arrays))


def ifig_counts(task: str, config: IFIGConfig = IFIGConfig()) -> dict:
    """IFIG's networks: beta-VAE, controller SAC, meta-controller SAC."""
    c = config
    d = c.vae.latent_dim
    box = spaces.Box(-np.inf, np.inf, (d,), np.float32)
    action = spaces.Box(-1.0, 1.0, (2,), np.float32)
    controller = sac_policy(spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box}), action,
                            {"net_arch": list(c.controller_net)}, multi_input=True)
    meta = sac_policy(spaces.Box(-np.inf, np.inf, (d + encoding_dim(task),), np.float32),
                      spaces.Box(-1.0, 1.0, (d,), np.float32), {"net_arch": list(c.meta_net)})
    vae = count(BetaVAE(c.vae))
    out = {"vae": vae, "controller": sac_counts(controller), "meta_controller": sac_counts(meta)}
    out["trained_total"] = vae + out["controller"]["trained_total"] + out["meta_controller"]["trained_total"]
    return out
