"""SB3's SAC and HerReplayBuffer with less per-call overhead and the same arithmetic (issue 14).

Every SAC phase of every method trains :class:`FastSAC` (with :class:`FastHerReplayBuffer` where
it relabels goals). Both are subclasses of SB3's own classes: checkpoints are SB3's (``SAC.load``
reads them; ``FastSAC.load`` reads SB3's), SB3's ``learn`` loop, callbacks and HER stay as they
are. What is hand-written, and why (SB3 has no option for any of it):

* :meth:`FastSAC.train` is SB3 2.9's ``SAC.train`` (same operations in the same order, so the same
  random draws and bit-identical parameters: tests/test_fast_sac.py) without the work that does
  not change a number:

  - no ``set_training_mode`` toggles (a walk over every module, twice per update) when no module
    of the policy behaves differently in training (no batch norm, no dropout);
  - the critic's parameters are frozen while the actor loss goes through the critic, so its
    backward pass skips the critic's weight gradients, which SB3 computes and then discards
    (``critic.optimizer.zero_grad`` clears them before they are used). The gradient reaching the
    actor is the same; for Pixel Flat this also skips the critics' CNN backward;
  - the target update is one ``torch._foreach_mul_`` and one ``torch._foreach_add_`` over all
    tensors (SB3's ``polyak_update`` loops over them in Python with the same two operations);
  - Adam runs torch's ``foreach`` implementation (torch picks the per-tensor loop on CPU); on CPU
    in torch 2.13 it gives bit-identical results (tests/test_fast_sac.py checks it on every run).
    The fused CPU Adam is *not* identical (differences ~5e-5 after 200 steps) and is not used.

* :meth:`FastSAC._sample_action` calls the actor as ``predict`` does, without ``predict``'s
  mode toggle and per-call checks (SB3's observations here are always a VecEnv's).

* :class:`FastHerReplayBuffer` keeps SB3's ``sample`` but remembers the indices of sampleable
  transitions (``flatnonzero(ep_length > 0)``, a scan of the whole buffer on every sample in SB3)
  until an episode ends or is overwritten, and assembles each batch in numpy before one tensor
  conversion per field (SB3 converts the real and the relabelled halves separately and
  concatenates). Same random draws in the same order, so the same batches.

* SB3 builds a ``torch.distributions.Normal`` per actor call, and torch validates its parameters
  and every ``log_prob`` input; FastSAC turns that validation off around its actor calls (same
  numbers; a non-finite value then reaches the losses, where sac.NonFiniteGuard stops the phase,
  instead of raising a ValueError in the check).

Anything outside the fast path (gSDE, batch norm, dropout, instance norm, a policy without
squashing) falls back to SB3's own code.

One option changes the numbers, and is off unless asked for: ``FastSAC(matmul_precision="bf16")``
runs the float32 matrix products of its gradient updates under torch's bf16 matmul mode
(``torch.backends.mkldnn.matmul.fp32_precision``), which sends them to oneDNN: on a CPU with
AVX512-BF16 and no AMX (this project's) the products stay float32-grade and are about 2x faster
than MKL's; with AMX the inputs are rounded to bfloat16 (:func:`fast_float32_matmul` tells which).
It pays where the products are large (IFIG's 400-300 controller at batch 256: docs/results/speed.md);
acting stays exact. No SB3 option does it.

Another changes the algorithm, and is off unless asked for: ``FastSAC(demonstration_bc=lambda)``
adds a behaviour-cloning term on demonstrated transitions to the actor loss, with a Q-filter (Nair
et al. 2018, "Overcoming exploration in reinforcement learning with demonstrations"; SB3 has no
such term): each update also draws ``batch_size`` transitions among the buffer's first
``demonstration_rows`` (where demonstrations.py put them) and adds lambda x the batch mean of
mask x |pi(s) - a_demo|^2, pi the actor's deterministic action, mask 1 where the critics value the
demonstrated action above pi's (min over the twin critics, no gradient).

A third also changes the algorithm, off unless asked for: ``FastSAC(image_shift=p)`` shifts every
sampled image by up to p pixels before the update sees it (DrQ's random shift, image_augmentation.py;
the observation and the next observation each by an offset of its own, and the cloning term's
observations too), for a dict observation with images (Pixel Flat's). SB3 has no augmentation hook.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from torch import nn
from torch.distributions import Distribution

from ifig_bench.methods.image_augmentation import check_shift, shift_images

#: Modules whose output depends on ``train()``/``eval()``; a policy with none of them may skip the toggles.
_MODE_SENSITIVE = (nn.modules.batchnorm._BatchNorm, nn.modules.dropout._DropoutNd,
                   nn.modules.instancenorm._InstanceNorm)


#: FastSAC(matmul_precision=...): "ieee", exact float32 (SB3's numbers), or "bf16" (module docstring).
MATMUL_PRECISIONS = ("ieee", "bf16")


class _MatmulPrecision:
    """torch's oneDNN float32 matmul precision set to ``precision`` inside the block, restored after
    (it is a process-wide setting); "ieee" leaves torch's setting as it is (exact by default)."""

    def __init__(self, precision: str):
        self.precision = precision

    def __enter__(self):
        self.previous = th.backends.mkldnn.matmul.fp32_precision
        if self.precision != "ieee":
            th.backends.mkldnn.matmul.fp32_precision = self.precision

    def __exit__(self, *exc):
        th.backends.mkldnn.matmul.fp32_precision = self.previous
        return False


@functools.cache
def fast_float32_matmul() -> str:
    """The ``matmul_precision`` that multiplies float32 matrices fastest here without rounding them:
    "bf16" where torch's bf16 mode still gives float32-grade products (oneDNN's kernels on a CPU
    with AVX512-BF16 and no AMX, as this project's: a 256 x 400 by 400 x 300 product 1.9x faster
    than MKL's, 7e-7 relative error against float64 where MKL's has 5e-7), else "ieee" (a CPU
    where the mode really rounds the inputs to bfloat16, ~4e-3, or has no oneDNN)."""
    if not (th.backends.mkldnn.is_available() and th.ops.mkldnn._is_mkldnn_bf16_supported()):
        return "ieee"
    return "ieee" if bf16_mode_rounds() else "bf16"


def bf16_mode_rounds() -> bool:
    """Whether torch's bf16 float32-matmul mode rounds the inputs here (relative error against
    float64 above 1e-5 on a 256 x 400 by 400 x 300 product)."""
    generator = th.Generator().manual_seed(0)
    a = th.randn(256, 400, dtype=th.float64, generator=generator)
    b = th.randn(400, 300, dtype=th.float64, generator=generator)
    with _MatmulPrecision("bf16"):
        product = (a.float() @ b.float()).double()
    exact = a @ b
    return float((product - exact).abs().max() / exact.abs().max()) > 1e-5


class _NoArgumentChecks:
    """torch.distributions' argument validation off inside the block (SB3 builds a Normal per
    actor call and torch checks its parameters and every log_prob input against their
    constraints); the numbers are the same, a non-finite value then reaches the losses, where
    sac.NonFiniteGuard stops the phase, instead of a ValueError from the check."""

    def __enter__(self):
        self.previous = Distribution._validate_args
        Distribution.set_default_validate_args(False)

    def __exit__(self, *exc):
        Distribution.set_default_validate_args(self.previous)
        return False


def set_training_mode(self, mode: bool) -> None:
    """A policy's set_training_mode where no module depends on the mode (FastSAC._fast_path). Named
    as the method it stands in for, so a pickled policy unpickles (to SB3's own method)."""


class FastSAC(SAC):
    """SB3 SAC, same algorithm and numbers, less Python per update and per action (module docstring)."""

    _fast: bool | None = None
    #: the float32 matmul precision of the gradient updates (MATMUL_PRECISIONS); a checkpoint saved
    #: without it (SB3's, or ours before it existed) loads as "ieee"
    matmul_precision: str = "ieee"

    #: weight of the behaviour-cloning term on demonstrations (module docstring); 0: SB3's SAC
    demonstration_bc: float = 0.0
    #: how many of the buffer's first rows are demonstrations (set by whoever stored them)
    demonstration_rows: int = 0

    #: pixels by which every sampled image is shifted at most (module docstring); 0: none
    image_shift: int = 0

    def __init__(self, *args, matmul_precision: str = "ieee", demonstration_bc: float = 0.0, image_shift: int = 0,
                 **kwargs):
        if matmul_precision not in MATMUL_PRECISIONS:
            raise ValueError(f"unknown matmul_precision {matmul_precision!r}; allowed: {', '.join(MATMUL_PRECISIONS)}")
        if not (isinstance(demonstration_bc, (int, float)) and not isinstance(demonstration_bc, bool)
                and np.isfinite(demonstration_bc) and demonstration_bc >= 0):
            raise ValueError(f"demonstration_bc {demonstration_bc!r} must be a finite number >= 0")
        self.matmul_precision = matmul_precision
        self.demonstration_bc = float(demonstration_bc)
        self.image_shift = check_shift(image_shift)
        super().__init__(*args, **kwargs)
        if self.image_shift and not self._image_keys():
            raise ValueError(f"image_shift {image_shift!r} needs a dict observation with images; this one is "
                             f"{self.observation_space}")

    def _image_keys(self) -> tuple[str, ...]:
        """The keys of the observation's images (SB3's is_image_space), none if it is not a dict."""
        space = self.observation_space
        if not isinstance(space, spaces.Dict):
            return ()
        return tuple(key for key, sub in space.spaces.items() if is_image_space(sub))

    def _fast_path(self) -> bool:
        """Whether this model's configuration is the one :meth:`train` reproduces exactly."""
        if self._fast is None:
            modules = list(self.policy.modules())
            self._fast = (not self.use_sde and not self.batch_norm_stats and self.policy.squash_output
                          and isinstance(self.action_space, spaces.Box)
                          and not any(isinstance(m, _MODE_SENSITIVE) for m in modules))
            actor_params = {id(p) for p in self.actor.parameters()}
            # critic parameters the actor loss need not differentiate (a shared extractor is the actor's)
            self._critic_only = [p for p in self.critic.parameters() if id(p) not in actor_params]
            self._critic_params = list(self.critic.parameters())
            self._target_params = list(self.critic_target.parameters())
            space = self.observation_space
            self._plain_dict = isinstance(space, spaces.Dict) and not any(
                is_image_space(sub) for sub in space.spaces.values())
            if self._fast:  # SB3's collect_rollouts toggles the mode once per call; it changes nothing here
                self.policy.set_training_mode = set_training_mode.__get__(self.policy)
        return self._fast

    def _obs_tensor(self, observation):
        """``policy.obs_to_tensor`` for a VecEnv's observation; for a dict without images the same
        tensors without its deep copy of the dict."""
        if not self._plain_dict:
            return self.policy.obs_to_tensor(observation)[0]
        spaces_ = self.observation_space.spaces
        return {key: th.as_tensor(np.array(obs).reshape((-1, *spaces_[key].shape)), device=self.device)
                for key, obs in observation.items()}

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_fast", "_critic_only", "_critic_params", "_target_params",
                "_plain_dict"]

    def _setup_model(self) -> None:
        super()._setup_model()
        self._fast = None  # parameters are new objects: recompute the lists

    def set_parameters(self, *args, **kwargs) -> None:
        super().set_parameters(*args, **kwargs)
        self._fast = None

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if not self._fast_path() or self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        # SB3: predict(self._last_obs) -> obs_to_tensor, actor, unscale; the observation is a VecEnv's (batched)
        obs_tensor = self._obs_tensor(self._last_obs)
        with th.no_grad(), _NoArgumentChecks():
            actions = self.policy._predict(obs_tensor, deterministic=False)
        unscaled_action = self.policy.unscale_action(actions.cpu().numpy().reshape((-1, *self.action_space.shape)))
        # from here SB3's _sample_action verbatim
        scaled_action = self.policy.scale_action(unscaled_action)
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        buffer_action = scaled_action
        action = self.policy.unscale_action(scaled_action)
        return action, buffer_action

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if (self.demonstration_bc or self.image_shift) and not self._fast_path():
            raise ValueError("demonstration_bc and image_shift need FastSAC's own update (no gSDE, batch norm or "
                             "dropout)")
        if not self._fast_path():
            with _MatmulPrecision(self.matmul_precision):
                return super().train(gradient_steps, batch_size)
        with _NoArgumentChecks(), _MatmulPrecision(self.matmul_precision):
            self._train(gradient_steps, batch_size)

    def _train(self, gradient_steps: int, batch_size: int) -> None:
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        for optimizer in optimizers:  # bit-identical to the per-tensor loop on CPU (module docstring)
            for group in optimizer.param_groups:
                group["foreach"] = True

        ent_coef_losses, ent_coefs = [], []
        actor_losses, critic_losses = [], []
        bc_losses, bc_kept = [], []
        actor, critic = self.actor, self.critic
        image_keys = self._image_keys() if self.image_shift else ()
        for gradient_step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            if image_keys:  # DrQ's random shift, an offset per image (module docstring)
                replay_data = replay_data._replace(
                    observations=shift_images(replay_data.observations, image_keys, self.image_shift),
                    next_observations=shift_images(replay_data.next_observations, image_keys, self.image_shift))
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma

            actions_pi, log_prob = actor.action_log_prob(replay_data.observations)
            log_prob = log_prob.reshape(-1, 1)

            ent_coef_loss = None
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                ent_coef_losses.append(ent_coef_loss.item())
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())

            if ent_coef_loss is not None and self.ent_coef_optimizer is not None:
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()

            with th.no_grad():
                next_actions, next_log_prob = actor.action_log_prob(replay_data.next_observations)
                next_q_values = th.cat(self.critic_target(replay_data.next_observations, next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
                target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values

            current_q_values = critic(replay_data.observations, replay_data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
            critic_losses.append(critic_loss.item())
            critic.optimizer.zero_grad()
            critic_loss.backward()
            critic.optimizer.step()

            for p in self._critic_only:  # the actor loss's gradient w.r.t. the critic's weights is never used
                p.requires_grad_(False)
            try:
                q_values_pi = th.cat(critic(replay_data.observations, actions_pi), dim=1)
            finally:
                for p in self._critic_only:
                    p.requires_grad_(True)
            min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
            actor_losses.append(actor_loss.item())
            if self.demonstration_bc and self.demonstration_rows:
                bc_loss, kept = self._demonstration_bc_loss(batch_size)
                bc_losses.append(bc_loss.item())
                bc_kept.append(kept)
                actor_loss = actor_loss + self.demonstration_bc * bc_loss
            actor.optimizer.zero_grad()
            actor_loss.backward()
            actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                with th.no_grad():  # SB3's polyak_update, all tensors at once
                    th._foreach_mul_(self._target_params, 1 - self.tau)
                    th._foreach_add_(self._target_params, self._critic_params, alpha=self.tau)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if len(ent_coef_losses) > 0:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))
        if bc_losses:
            self.logger.record("train/bc_loss", np.mean(bc_losses))
            self.logger.record("train/bc_kept", np.mean(bc_kept))

    def _demonstration_bc_loss(self, batch_size: int) -> tuple[th.Tensor, float]:
        """The Q-filtered behaviour-cloning loss on ``batch_size`` demonstrated transitions drawn
        uniformly among the buffer's first ``demonstration_rows``, and the share the filter kept."""
        buffer = self.replay_buffer
        # intact until the learner's rows wrap round onto them (full with pos 0: just filled, none lost)
        if (buffer.pos > 0 if buffer.full else buffer.pos < self.demonstration_rows):
            raise RuntimeError(f"the buffer no longer holds its {self.demonstration_rows} demonstrated rows "
                               f"(position {buffer.pos}, full {buffer.full}): give it room for them")
        rows = np.random.randint(0, self.demonstration_rows, size=batch_size)
        if isinstance(buffer.observations, dict):  # SB3's DictReplayBuffer (Pixel Flat: image, instruction)
            observations = {key: th.as_tensor(value[rows, 0], device=self.device)
                            for key, value in buffer.observations.items()}
            if self.image_shift:
                observations = shift_images(observations, self._image_keys(), self.image_shift)
        else:
            observations = th.as_tensor(buffer.observations[rows, 0], device=self.device)
        demonstrated = th.as_tensor(buffer.actions[rows, 0], device=self.device)
        actions = self.actor(observations, deterministic=True)
        with th.no_grad():
            q_demonstrated = th.min(th.cat(self.critic(observations, demonstrated), dim=1), dim=1).values
            q_policy = th.min(th.cat(self.critic(observations, actions.detach()), dim=1), dim=1).values
            mask = (q_demonstrated > q_policy).to(actions.dtype)
        return (mask * ((actions - demonstrated) ** 2).sum(dim=1)).mean(), float(mask.mean())


class FastHerReplayBuffer(HerReplayBuffer):
    """SB3's HerReplayBuffer, same samples, without the whole-buffer scan per sample (module docstring)."""

    _valid: np.ndarray | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state.pop("_valid", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self._valid = None

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if (self.ep_length[self.pos] > 0).any():  # SB3 zeroes the episode this overwrites
            self._valid = None
        super().add(obs, next_obs, action, reward, done, infos)

    def _compute_episode_length(self, env_idx: int) -> None:  # an episode ended (or was truncated)
        super()._compute_episode_length(env_idx)
        self._valid = None

    def valid_indices(self) -> np.ndarray:
        """SB3's ``np.flatnonzero(self.ep_length > 0)``, recomputed only after ``ep_length`` changed."""
        if self._valid is None:
            self._valid = np.flatnonzero(self.ep_length > 0)
        return self._valid

    def draw_transitions(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """(batch indices, env indices) of ``batch_size`` stored transitions, SB3's draw (the first
        draw from numpy's global generator of a sample)."""
        valid_indices = self.valid_indices()
        if valid_indices.size == 0:
            raise RuntimeError(
                "Unable to sample before the end of the first episode. We recommend choosing a value "
                "for learning_starts that is greater than the maximum number of timesteps in the environment.")
        sampled_indices = np.random.choice(valid_indices, size=batch_size, replace=True)
        return np.unravel_index(sampled_indices, self.ep_length.shape)

    def samples(self, obs: dict, next_obs: dict, rewards: np.ndarray, batch_indices, env_indices,
                env=None) -> DictReplayBufferSamples:
        """A batch from numpy arrays gathered at (batch_indices, env_indices), goals and rewards
        already relabelled: normalised as SB3 does and wrapped once per field."""
        obs = self._normalize_obs(obs, env)
        next_obs = self._normalize_obs(next_obs, env)
        # every array here is a fresh one (fancy indexing, products): wrap it instead of copying it again
        tensor = th.from_numpy if self.device.type == "cpu" else self.to_torch
        return DictReplayBufferSamples(
            observations={key: tensor(np.ascontiguousarray(o)) for key, o in obs.items()},
            actions=tensor(self.actions[batch_indices, env_indices]),
            next_observations={key: tensor(np.ascontiguousarray(o)) for key, o in next_obs.items()},
            dones=tensor(self.dones[batch_indices, env_indices]
                         * (1 - self.timeouts[batch_indices, env_indices])).reshape(-1, 1),
            rewards=tensor(np.ascontiguousarray(self._normalize_reward(rewards, env))),
        )

    def sample(self, batch_size: int, env=None) -> DictReplayBufferSamples:
        # SB3's draws, in SB3's order: the transitions, then (in _sample_goals) the future goals
        batch_indices, env_indices = self.draw_transitions(batch_size)
        nb_virtual = int(self.her_ratio * batch_size)
        # SB3 returns [real; virtual]: the first nb_virtual draws are relabelled, the rest real
        order = np.concatenate([np.arange(nb_virtual, batch_size), np.arange(nb_virtual)])
        batch_indices, env_indices = batch_indices[order], env_indices[order]
        n_real = batch_size - nb_virtual
        obs = {key: o[batch_indices, env_indices, :] for key, o in self.observations.items()}
        next_obs = {key: o[batch_indices, env_indices, :] for key, o in self.next_observations.items()}
        rewards = self.rewards[batch_indices, env_indices].reshape(-1, 1)
        if nb_virtual > 0:
            vb, ve = batch_indices[n_real:], env_indices[n_real:]
            if self.copy_info_dict:
                import copy
                infos = copy.deepcopy(self.infos[vb, ve])
            else:
                infos = [{} for _ in range(nb_virtual)]
            new_goals = self._sample_goals(vb, ve)
            obs["desired_goal"][n_real:] = new_goals
            next_obs["desired_goal"][n_real:] = new_goals
            virtual_rewards = self.env.env_method("compute_reward", next_obs["achieved_goal"][n_real:], new_goals,
                                                  infos, indices=[0])[0].astype(np.float32)
            rewards = rewards.copy()
            rewards[n_real:] = virtual_rewards.reshape(-1, 1)
        return self.samples(obs, next_obs, rewards, batch_indices, env_indices, env)
