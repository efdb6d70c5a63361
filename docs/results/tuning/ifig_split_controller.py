"""Is IFIG's controller limited by what it sees or by what it is paid? (issue 13, session 15)

IFIG's controller sees its VAE's code and is rewarded by minus the latent distance to a goal
picture; it takes the hand to its goal and leaves the puck (docs/methods.md, "IFIG's reward").
GT Hier's controller sees the true state, is rewarded by the true distance, and pushes (4.3 cm
from 9 cm at `quick`'s 60k steps). This script trains the controller in between: it *observes*
the true state and its goal's true state, as GT Hier's does, and is *rewarded* as IFIG's is, by
minus the latent distance between the picture it is in and the goal picture, with the VAE of a
finished IFIG explore + VAE phase (``RUN``: an IFIG run directory whose ``vae`` phase has
finished, e.g. from docs/results/tuning/ifig_vae_phases.py). Everything else is GT Hier's
controller (GTHierConfig and `quick`'s budget: SAC 256-256, lr 1e-3, gamma 0.95, batch 64, HER 4
future goals, 25-step paths, 10 paths per task episode, 2,000 random steps first).

* If it pushes, the latent reward is enough and IFIG's limit is its observation (the code's puck
  precision, 3-4 cm on held-out layouts).
* If it does not, the reward itself does not teach a push within the budget, whatever the
  controller sees.

``--reward state`` trains the same controller on the true distance of the same goals (the
control: GT Hier's controller with picture goals). Goals: GT Hier's kind
(gt_hier.draw_reachable_goal: one movable object moved by at most 15 cm), drawn by IFIG's
``LayoutGoalPictures.draw`` (50 attempts, else the path's goal is to stay where it is; the
picture's layout, the hand PICTURE_HAND_BEHIND_PUCK behind a pushed puck, rendered on a second
env); the goal state is that picture's layout, so observation
and reward name the same goal. HER relabels both halves of the goal together (the achieved goal
is [true movable positions, latent code]); the policy's input is [state, goal state] only
(:class:`StateAndStateGoal`), never a latent.

Scored at every ``--eval-every`` steps on IFIG's fixed goal pictures (ifig.picture_goal_set, the
figure IFIG's ``controller_evaluation.json`` reports: true final distance of the moved hand or
puck, cm). Training layouts only (the env's seeded stream); the fixed evaluation set is not used.

    python docs/results/tuning/ifig_split_controller.py RUN OUT.json [--steps 60000]
        [--eval-every 20000] [--reward latent|state] [--reward-scale 1] [--seed 0] [--save CONTROLLER.zip]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.methods.fast_sac import FastHerReplayBuffer, FastSAC
from ifig_bench.methods.gt_hier import GTHierConfig, evaluate_controller
from ifig_bench.methods.ifig import LayoutGoalPictures, picture_goal_set
from ifig_bench.methods.state_coordinates import SCALE, movable_indices, movable_objects, normalise
from ifig_bench.methods.vae import BetaVAE
from tasks import spec

REWARDS = ("latent", "state")


class StateAndStateGoal(BaseFeaturesExtractor):
    """The policy's and critics' input: [observation; the first ``goal_dim`` entries of the desired
    goal] (the goal's true state), never the latent halves of the goals. SB3's CombinedExtractor
    would feed every key, the latents included."""

    def __init__(self, observation_space: spaces.Dict, goal_dim: int):
        state_dim = observation_space["observation"].shape[0]
        super().__init__(observation_space, features_dim=state_dim + goal_dim)
        self.goal_dim = goal_dim

    def forward(self, observations):
        return torch.cat([observations["observation"], observations["desired_goal"][:, :self.goal_dim]], dim=1)


class SplitGoalEnv(gym.Wrapper):
    """The controller's MDP: observation the normalised state; goals [normalised movable positions;
    VAE code]; reward minus the latent distance (``reward="latent"``) or minus the true normalised
    distance (``"state"``). 25-step paths, the task env reset every 10 paths (GT Hier's)."""

    def __init__(self, env, picture_env, vae: BetaVAE, *, reward: str, seed: int, max_goal_distance: float,
                 path_length: int, paths_per_reset: int, reward_scale: float = 1.0):
        super().__init__(env)
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; allowed: {', '.join(REWARDS)}")
        self.vae, self.reward_kind, self.reward_scale = vae, reward, float(reward_scale)
        self.pictures = LayoutGoalPictures(picture_env, max_goal_distance, attempts=50)
        self.task = env.unwrapped.task
        self.index = movable_indices(self.task)
        self.names = movable_objects(self.task)
        self.definition = spec.get_task(self.task)
        self.goal_dim = len(self.index)
        d = self.goal_dim + vae.config.latent_dim
        goal_box = spaces.Box(-np.inf, np.inf, (d,), np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, (len(self.definition.state_names) * 2,), np.float32),
            "achieved_goal": goal_box, "desired_goal": goal_box})
        self.rng = np.random.default_rng(seed)
        self.path_length, self.paths_per_reset = path_length, paths_per_reset
        self._needs_reset, self._paths, self._t = True, 0, 0
        self.fallbacks = 0
        self.path_rows: list[dict] = []

    def _achieved(self) -> np.ndarray:
        return np.concatenate([normalise(self._s)[self.index], self._z]).astype(np.float32)

    def _obs(self) -> dict:
        return {"observation": normalise(self._s).astype(np.float32), "achieved_goal": self._achieved(),
                "desired_goal": self._goal.copy()}

    def _take(self, obs) -> None:
        self._s = np.asarray(obs["state"], np.float64)
        self._z = self.vae.encode(obs["image"])

    def _draw_goal(self) -> None:
        drawn = self.pictures.draw(self._s, self.rng)
        if drawn is None:  # no valid picture: stay where you are
            self.fallbacks += 1
            self._goal, self._goal_entity = self._achieved(), "none"
            return
        self._goal_entity, layout, picture = drawn
        state_goal = normalise(np.concatenate([layout.position(n) for n in self.names]))
        self._goal = np.concatenate([state_goal, self.vae.encode(picture)]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        if self._needs_reset or self._paths >= self.paths_per_reset:
            obs, _ = self.env.reset(seed=int(self.rng.integers(2**31)) if seed is None else seed)
            self._take(obs)
            self._needs_reset, self._paths = False, 0
        self._draw_goal()
        self._t = 0
        self._start = self._achieved()
        return self._obs(), {}

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)  # task reward and success ignored
        self._take(obs)
        self._t += 1
        observation = self._obs()
        reward = float(self.compute_reward(observation["achieved_goal"], observation["desired_goal"], None))
        done = self._t >= self.path_length or terminated or truncated
        if terminated or truncated:
            self._needs_reset = True
        if done:
            self._paths += 1
            a, g = observation["achieved_goal"], observation["desired_goal"]
            k, s0 = self.goal_dim, self._start
            self.path_rows.append({"entity": self._goal_entity,
                                   "latent_distance": float(np.linalg.norm(a[k:] - g[k:])),
                                   "start_latent_distance": float(np.linalg.norm(s0[k:] - g[k:])),
                                   "state_distance_cm": 100 * SCALE * float(np.linalg.norm(a[:k] - g[:k])),
                                   "start_state_distance_cm": 100 * SCALE * float(np.linalg.norm(s0[:k] - g[:k]))})
        return observation, reward, False, bool(done), {"physics_fault": bool(info.get("physics_fault", False))}

    def compute_reward(self, achieved_goal, desired_goal, info):
        a, g = np.asarray(achieved_goal, np.float32), np.asarray(desired_goal, np.float32)
        part = slice(self.goal_dim, None) if self.reward_kind == "latent" else slice(0, self.goal_dim)
        return (-self.reward_scale * np.linalg.norm(a[..., part] - g[..., part], axis=-1)).astype(np.float32)


def path_summary(rows: list[dict]) -> dict:
    """Mean of each path figure per moved entity."""
    out = {}
    for kind in ("hand", "blue", "green"):
        mine = [r for r in rows if r["entity"] == kind]
        if mine:
            out[kind] = {"paths": len(mine), **{key: float(np.mean([r[key] for r in mine]))
                                                for key in mine[0] if key != "entity"}}
    return out


def vae_of(run: Path) -> BetaVAE:
    pointer = run / "checkpoints" / "vae.json"
    if not pointer.exists():
        sys.exit(f"{run} has no finished vae phase ({pointer} missing)")
    vae, _ = BetaVAE.load(run / "checkpoints" / json.loads(pointer.read_text())["folder"] / "vae.pt")
    return vae


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--eval-every", type=int, default=20_000)
    parser.add_argument("--reward", choices=REWARDS, default="latent")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path, default=None, help="where to save the trained controller (SB3 zip)")
    parser.add_argument("--reward-scale", type=float, default=1.0,
                        help="multiplies the reward (both kinds); 1: a latent distance, or a normalised state distance")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    config = json.loads((args.run / "config.json").read_text())
    task, backend = config["task"], config["backend"]
    vae = vae_of(args.run)
    c = GTHierConfig()
    env = SplitGoalEnv(gym.make(ENV_ID, task=task, backend=backend, include_image=True),
                       gym.make(ENV_ID, task=task, backend=backend, include_image=True), vae,
                       reward=args.reward, seed=args.seed, max_goal_distance=c.controller_goal_distance,
                       path_length=c.path_length, paths_per_reset=c.goals_per_episode,
                       reward_scale=args.reward_scale)
    model = FastSAC("MultiInputPolicy", env, learning_rate=c.learning_rate, buffer_size=args.steps,
                    learning_starts=2_000, batch_size=c.batch_size, tau=c.tau, gamma=c.controller_gamma,
                    train_freq=1, gradient_steps=1, replay_buffer_class=FastHerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": c.her_goals_per_transition,
                                          "goal_selection_strategy": "future"},
                    policy_kwargs={"net_arch": list(c.controller_net), "features_extractor_class": StateAndStateGoal,
                                   "features_extractor_kwargs": {"goal_dim": env.goal_dim},
                                   "share_features_extractor": False},
                    seed=args.seed, device="cpu", verbose=0)
    evaluation_env = gym.make(ENV_ID, task=task, backend=backend, include_image=True)
    goals, pictures = picture_goal_set(evaluation_env)
    goal_codes = [np.concatenate([normalise(g.goal), z]).astype(np.float32)
                  for g, z in zip(goals, vae.encode(pictures))]

    def controller(code, goal):  # the achieved goal is not an input (StateAndStateGoal)
        obs = {"observation": code[None], "achieved_goal": np.zeros((1, len(goal)), np.float32),
               "desired_goal": goal[None]}
        return model.predict(obs, deterministic=True)[0][0]

    out = {"run": str(args.run), "task": task, "backend": backend, "reward": args.reward, "seed": args.seed,
           "reward_scale": args.reward_scale,
           "vae": {"latent_dim": vae.config.latent_dim, "object_weight": getattr(vae.config, "object_weight", 1.0),
                   "foreground_weight": vae.config.foreground_weight},
           "controller": {"net": list(c.controller_net), "lr": c.learning_rate, "gamma": c.controller_gamma,
                          "batch": c.batch_size, "her": c.her_goals_per_transition, "learning_starts": 2_000},
           "evaluations": []}
    started, done = time.time(), 0
    while done < args.steps:
        chunk = min(args.eval_every, args.steps - done)
        model.learn(chunk, reset_num_timesteps=False)
        done += chunk
        figures = evaluate_controller(controller, evaluation_env, goals,
                                      code=lambda observation: normalise(observation["state"]).astype(np.float32),
                                      goal_codes=goal_codes)
        out["evaluations"].append({"steps": done, "wall_s": time.time() - started, "fixed_goal_pictures": figures,
                                   "last_400_training_paths": path_summary(env.path_rows[-400:]),
                                   "goal_fallbacks": env.fallbacks})
        args.out.write_text(json.dumps(out, indent=1))
        print(json.dumps({"steps": done, "wall_s": round(time.time() - started), **figures}), flush=True)
        if args.save is not None:
            model.save(args.save)


if __name__ == "__main__":
    main()
