"""What every SAC phase shares (Pixel Flat, GT Flat, both levels of GT Hierarchical, IFIG's
meta-controller): the checkpointed training loop :func:`train_sac_phase`, the update-to-data
schedule, deterministic acting, the NaN guard, probes, and parameter counts of SB3 SAC policies.

Hand-written because SB3 has no notion of the runner's checkpoints: SB3's ``learn`` is called in
chunks of ``checkpoint_every`` env steps (``reset_num_timesteps=False``, so the schedule, the
counters and the replay buffer carry on), and after each chunk the model and its replay buffer
are written as one checkpoint of the run directory (atomic, ifig_bench/files.py). A fresh process
resumes from ``ctx.resume_point()``: the model, its optimiser state and the buffer are loaded,
the curves are cut back to the checkpoint's step, and the work after it is redone once. With
``exact_resume`` (every SAC phase of the suite), each checkpoint also stores every random state,
the training env where it stands (the task episode under way, replayed on resume, and the state
of the wrappers above it: ifig_bench/methods/resume.py) and the loop's episode so far
(``rng_state.pkl``): the resumed phase redoes exactly what the uninterrupted one did, byte for
byte, wherever the checkpoint fell, a HER trajectory under way included
(tests/test_resume_identity.py). Without it (or from a checkpoint written before it existed),
SB3 truncates a HER buffer's unfinished trajectory, the env is reset (SB3 starts ``learn`` with
a reset when it has no last observation), so the episode that was running is dropped from the
curves, never logged twice, and the episodes after it are drawn afresh.

Written per phase:

* ``curves/<curve>.csv``: one row per finished episode (return, length, the fields the caller
  reads from the last ``info``, and SAC's latest losses);
* ``curves/<curve>_losses.csv``: SAC's critic loss, actor loss and entropy coefficient every
  ``loss_every`` env steps once updates have started;
* ``probes/<phase>.npz``: fixed observations and the untrained policy's deterministic actions on
  them, so anyone can check that training changed the policy (tests/test_baselines.py does).

A NaN/inf loss stops the phase (:class:`NonFiniteGuard`): the curves are
flushed, the model is saved as ``failed_<model file>`` and the error goes to the runner.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.sac.policies import SACPolicy

from ifig_bench.files import atomic_write_via
from ifig_bench.methods.fast_sac import FastSAC
from ifig_bench.methods.resume import capture_chain, restore_chain, supports_exact_resume
from ifig_bench.methods.vae import NonFiniteLoss

REPLAY_FILE = "replay_buffer.pkl"
#: The random state of a checkpoint (python, numpy, torch, the action space, the training env's
#: generator and the episode it has just started), so a resumed phase draws what an
#: uninterrupted one would.
RNG_FILE = "rng_state.pkl"


def capture_random_state(model: SAC, env) -> dict:
    """Every generator the training loop draws from, and where the training env stands: python's,
    numpy's (SB3 samples the replay buffer with it), torch's (SAC's actions), the action space's
    (the random steps before ``learning_starts``), the task env's, and the state of every wrapper
    of ``env`` that keeps one (ifig_bench/methods/resume.py: the task episode under way, replayed
    on resume, and a goal wrapper's goal, counters and generator)."""
    import random

    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "action_space": model.action_space.np_random.bit_generator.state,
            "env": env.unwrapped.np_random.bit_generator.state, "wrappers": capture_chain(env)}


def restore_random_state(model: SAC, env, saved: dict) -> None:
    """Put ``model`` and ``env`` back where :func:`capture_random_state` found them: every
    stateful wrapper restored on one reset of SB3's env (the task env replays the episode under
    way), SB3's last observation the one it held, and every generator's state the saved one. Call
    after ``SAC.load`` (which re-seeds everything with the run's seed). A checkpoint of the first
    format (the flat baselines at an episode's start: ``layout`` and ``instruction``) resets the
    env to that episode."""
    import random

    vec = model.get_env()
    if "wrappers" in saved:
        restore_chain(env, saved["wrappers"])
    else:
        vec.set_options({"layout": saved["layout"], "instruction": saved["instruction"]})
    model._last_obs = vec.reset()  # SB3's learn then goes on from here instead of resetting
    model._last_episode_starts = np.ones((vec.num_envs,), dtype=bool)
    env.unwrapped.np_random.bit_generator.state = saved["env"]
    model.action_space.np_random.bit_generator.state = saved["action_space"]
    random.setstate(saved["python"])
    np.random.set_state(saved["numpy"])
    torch.set_rng_state(saved["torch"])


def save_pickle(path, value) -> None:
    with open(path, "wb") as handle:
        pickle.dump(value, handle)


def load_random_state(path: Path) -> dict:
    """A checkpoint's ``rng_state.pkl``; an unreadable one names the file."""
    try:
        with open(path, "rb") as handle:
            return pickle.load(handle)
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
        raise RuntimeError(f"checkpoint file {str(path)!r} is unreadable ({exc}); remove the run folder "
                           f"{str(path.parents[2])!r} and run it again") from None


class NonFiniteGuard(BaseCallback):
    """Stops SAC training on a NaN/inf loss (SB3 would carry on and return garbage)."""

    def __init__(self, on_step=None):
        super().__init__()
        self._on_step_hook = on_step

    def _on_step(self) -> bool:
        values = self.model.logger.name_to_value
        for key in ("train/critic_loss", "train/actor_loss", "train/ent_coef"):
            if key in values and not np.isfinite(values[key]):
                raise NonFiniteLoss(f"SAC {key} became {values[key]} at step {self.model.num_timesteps}")
        if self._on_step_hook is not None:
            self._on_step_hook(self)
        return True


def sac_losses(model) -> dict:
    v = model.logger.name_to_value
    keys = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/bc_loss", "train/bc_kept")
    return {k.split("/")[1]: float(v[k]) for k in keys if k in v}


def load_goal_controller(path) -> SAC:
    """A goal-reaching controller (a SAC trained with a HER replay buffer) loaded for acting only:
    a one-slot plain dict buffer replaces HER's, which needs its training env to load."""
    return SAC.load(path, device="cpu", custom_objects={
        "replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}, "buffer_size": 1})


def act_deterministic(model: SAC, obs) -> np.ndarray:
    """``model.predict(obs, deterministic=True)`` for one observation without its per-call
    checks (a third of an evaluation step's time here): preprocess, actor mean, unsquash."""
    policy = model.policy
    with torch.no_grad():
        tensor, _ = policy.obs_to_tensor(obs)
        action = policy._predict(tensor, deterministic=True).cpu().numpy().reshape(model.action_space.shape)
    return policy.unscale_action(action) if policy.squash_output else action



def utd_schedule(updates_per_step: float) -> tuple[int, int]:
    """An update-to-data ratio as SB3's (train_freq, gradient_steps): 0.25 -> one update every
    4 env steps, 2 -> two updates every step. Only ratios SB3 can realise exactly are allowed."""
    utd = float(updates_per_step)
    if utd <= 0:
        raise ValueError(f"updates per env step must be positive, got {updates_per_step}")
    if utd >= 1:
        if utd != int(utd):
            raise ValueError(f"an update-to-data ratio >= 1 must be a whole number, got {utd}")
        return 1, int(utd)
    every = round(1 / utd)
    if not np.isclose(every * utd, 1.0):
        raise ValueError(f"an update-to-data ratio < 1 must be 1/k for a whole k, got {utd}")
    return every, 1


def task_episode_fields(info: dict) -> dict:
    """What a task episode's last ``info`` contributes to its curve row."""
    return {"error_cm": info.get("error_cm"), "success": int(bool(info.get("success"))),
            "instruction": info.get("instruction"), "physics_fault": int(bool(info.get("physics_fault")))}


def _stack(observations: Sequence) -> dict[str, np.ndarray]:
    if isinstance(observations[0], dict):
        return {f"obs_{k}": np.stack([o[k] for o in observations]) for k in observations[0]}
    return {"obs": np.stack(observations)}


def probe_observations(saved) -> list:
    """The fixed observations of a ``probes/<phase>.npz`` file, one per row, as the policy takes them."""
    keys = [k for k in saved.files if k.startswith("obs")]
    n = len(saved[keys[0]])
    if keys == ["obs"]:
        return [saved["obs"][i] for i in range(n)]
    return [{k[len("obs_"):]: saved[k][i] for k in keys} for i in range(n)]


def probe_actions(model: SAC, observations: Sequence) -> np.ndarray:
    return np.stack([act_deterministic(model, o) for o in observations]).astype(np.float32)


def step_logger(episodes, losses, bar, *, loss_every: int = 50, step_key: str = "env_step",
                episode_fields: Callable[[dict], dict] = task_episode_fields, return_scale: float = 1.0):
    """The per-step hook of :func:`train_sac_phase` (for :class:`NonFiniteGuard`) and its state:
    advances ``bar``, appends SAC's losses to ``losses`` every ``loss_every`` steps and one row per
    finished episode to ``episodes``. Also what benchmarks/test_speed_training.py runs as "ours"."""
    state = {"return": 0.0, "length": 0, "episode": len(episodes.rows)}

    def log(callback) -> None:
        bar.update(1)
        step = callback.model.num_timesteps
        state["return"] += float(callback.locals["rewards"][0]) / return_scale
        state["length"] += 1
        if step % loss_every == 0:
            current = sac_losses(callback.model)
            if current:
                losses.append({step_key: step, **current})
        if callback.locals["dones"][0]:
            state["episode"] += 1
            episodes.append({step_key: step, "episode": state["episode"], "episode_return": state["return"],
                             "episode_steps": state["length"], **episode_fields(callback.locals["infos"][0]),
                             **sac_losses(callback.model)})
            state["return"], state["length"] = 0.0, 0
            if state["episode"] % 10 == 0:
                bar.set_postfix(ret=f"{np.mean([float(r['episode_return']) for r in episodes.rows[-10:]]):.1f}")

    return log, state


def train_sac_phase(
    ctx,
    *,
    env,
    build: Callable[[], SAC],
    total_steps: int,
    checkpoint_every: int,
    model_file: str,
    curve: str,
    desc: str,
    episode_fields: Callable[[dict], dict] = task_episode_fields,
    probe: Sequence | None = None,
    loss_every: int = 50,
    step_key: str = "env_step",
    unit: str = "step",
    load_kwargs: dict | None = None,
    return_scale: float = 1.0,
    exact_resume: bool = False,
) -> SAC:
    """Train (or resume) ``build()``'s SAC model on ``env`` for ``total_steps`` steps of ``env``
    (``step_key`` names them in the curves), checkpointing every ``checkpoint_every``; returns the
    trained model. The final model is
    ``ctx.output(phase) / model_file``.

    ``exact_resume``: ``env``'s task env is wrapped in an
    :class:`~ifig_bench.methods.resume.EpisodeLog` (and every wrapper above it with state of its
    own is a :class:`~ifig_bench.methods.resume.ResumableWrapper`): each checkpoint stores every
    random state, the env where it stands and the loop's episode so far
    (:func:`capture_random_state`), so a resumed phase is byte-identical to an uninterrupted one,
    wherever the checkpoint fell. Without it, a resumed phase redraws its episodes from the run's
    seed."""
    if total_steps <= 0 or checkpoint_every <= 0:
        raise ValueError(f"{ctx.phase}: total_steps and checkpoint_every must be positive")
    if exact_resume and not supports_exact_resume(env):
        raise ValueError(f"{ctx.phase}: exact_resume needs the task env wrapped in EpisodeLog")
    resume = ctx.resume_point()
    restored: dict | None = None
    if resume is None:
        model = build()
        if probe is not None:
            saved = {**_stack(list(probe)), "initial_actions": probe_actions(model, probe)}
            path = ctx.run_dir.probes / f"{ctx.phase}.npz"
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_via(path, lambda tmp: np.savez(tmp, **saved))
    else:
        _, folder, _ = resume
        model = FastSAC.load(folder / model_file, env=env, device="cpu", **(load_kwargs or {}))
        if exact_resume and (folder / RNG_FILE).exists():  # older checkpoints resume with fresh draws
            restored = load_random_state(folder / RNG_FILE)
        # a checkpoint with the env's state continues the HER trajectory under way; without, it is cut
        model.load_replay_buffer(folder / REPLAY_FILE,
                                 truncate_last_traj=restored is None or "wrappers" not in restored)
        if restored is not None:
            restore_random_state(model, env, restored)
    if exact_resume:  # one logger for every learn() call (SB3 makes a new, empty one per call otherwise), so
        # the losses the curves read (sac_losses) do not vanish at the start of a call
        model.set_logger(Logger(folder=None, output_formats=[]))
    start = model.num_timesteps if resume is not None else None
    episodes, losses = ctx.curve(curve, step_key), ctx.curve(f"{curve}_losses", step_key)
    episodes.truncate(start)
    losses.truncate(start)
    bar = ctx.progress(total_steps, desc, unit=unit, initial=model.num_timesteps)
    log, state = step_logger(episodes, losses, bar, loss_every=loss_every, step_key=step_key,
                             episode_fields=episode_fields, return_scale=return_scale)
    if restored is not None and "loop" in restored:  # the episode under way at the checkpoint
        state.update(restored["loop"])

    def write(folder: Path) -> None:
        model.save(folder / model_file)
        model.save_replay_buffer(folder / REPLAY_FILE)
        if exact_resume:
            saved = {**capture_random_state(model, env),
                     "loop": {"return": state["return"], "length": state["length"]}}
            save_pickle(folder / RNG_FILE, saved)

    guard = NonFiniteGuard(log)
    try:
        while model.num_timesteps < total_steps:
            chunk = min(checkpoint_every, total_steps - model.num_timesteps)
            model.learn(chunk, reset_num_timesteps=False, callback=guard, progress_bar=False)
            episodes.flush()
            losses.flush()
            ctx.checkpoint(model.num_timesteps, write)
    except NonFiniteLoss:
        episodes.flush()
        losses.flush()
        model.save(ctx.run_dir.path(f"failed_{model_file}"))
        raise
    finally:
        bar.close()
    return model


# -- parameter counts (config.json, the paper's size comparison) -------------------------------
def count(module: torch.nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))


def sac_policy(observation_space, action_space, policy_kwargs: dict, multi_input: bool = False) -> SACPolicy:
    """An SB3 SAC policy built from spaces (no env): what ``SAC(...)`` would build."""
    from stable_baselines3.sac.policies import MlpPolicy, MultiInputPolicy

    cls = MultiInputPolicy if multi_input else MlpPolicy
    return cls(observation_space, action_space, lambda _: 1e-3, **policy_kwargs)


def sac_counts(policy: SACPolicy) -> dict[str, int]:
    """Per network: the actor (with its features extractor), the twin critics (with theirs, unless
    shared), each features extractor, the target critics (not trained), and the trained total
    (actor + critics, shared parameters once)."""
    unique = {id(p): p.numel() for m in (policy.actor, policy.critic) for p in m.parameters()}
    return {
        "actor": count(policy.actor),
        "actor_features_extractor": count(policy.actor.features_extractor),
        "critic": count(policy.critic) if not policy.share_features_extractor
        else count(policy.critic) - count(policy.critic.features_extractor),
        "critic_features_extractor": 0 if policy.share_features_extractor else count(policy.critic.features_extractor),
        "critic_target": count(policy.critic_target),
        "trained_total": int(sum(unique.values())),
    }


def per_task(build_counts) -> dict[str, dict]:
    """``build_counts(task)`` for both tasks (their instruction encodings differ: 11 and 12 dims)."""
    return {task: build_counts(task) for task in ("single", "multi")}
