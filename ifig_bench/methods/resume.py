"""Exact resume: what a checkpoint stores besides the model and the replay buffer, so that a
resumed training phase redoes, byte for byte, what an uninterrupted one would have done
(tests/test_resume_identity.py).

Two parts, both captured at the checkpoint and put back after the model is loaded:

* the random generators (ifig_bench/methods/sac.py: python's, numpy's global, torch's, the
  model's action space, the task env's);
* the training env where it stands, at any step, mid-episode too. :class:`EpisodeLog`, the
  wrapper right around the task env, keeps the task episode under way: its layout and
  instruction, the env's generator just after its reset, and the actions since. Restored, it
  resets the task env to that episode and replays the actions (the engines are deterministic:
  the same actions give the same states, tests/test_conformance.py). A wrapper above it that
  keeps state of its own (a current goal, step counters, a generator of its own) is a
  :class:`ResumableWrapper`: it names its fields, and they are stored and put back.

Restoring goes through the vectorised env's ``reset`` (SB3's VecEnv and whatever it wraps the
env in), so the observation SB3 then holds is the one the uninterrupted run held: every wrapper
of the chain is told beforehand what to restore (:func:`restore_chain`), and on that one reset
each puts itself back instead of starting anything new.
"""

from __future__ import annotations

import copy
import warnings

import gymnasium as gym
import numpy as np


def _as_saved(value):
    return value.bit_generator.state if isinstance(value, np.random.Generator) else copy.deepcopy(value)


class ResumableWrapper:
    """A mixin for a wrapper with state of its own: ``resume_fields`` names the attributes a
    checkpoint stores (a numpy Generator is stored as its state). The wrapper's ``reset`` starts
    with ``if self.restoring(): ...``: it then resets the env it wraps (whose own wrappers
    restore themselves), calls :meth:`apply_restore` and returns its observation as it was."""

    resume_fields: tuple[str, ...] = ()
    _pending_restore: dict | None = None

    def resume_state(self) -> dict:
        return {name: _as_saved(getattr(self, name)) for name in self.resume_fields}

    def restore_on_reset(self, saved: dict) -> None:
        missing = [name for name in self.resume_fields if name not in saved]
        if missing:
            raise RuntimeError(f"the checkpoint's state of {type(self).__name__} lacks {missing}")
        self._pending_restore = saved

    def restoring(self) -> bool:
        return self._pending_restore is not None

    def apply_restore(self) -> None:
        saved, self._pending_restore = self._pending_restore, None
        for name in self.resume_fields:
            current = getattr(self, name, None)
            if isinstance(current, np.random.Generator):
                current.bit_generator.state = saved[name]
            else:
                setattr(self, name, copy.deepcopy(saved[name]))


class EpisodeLog(gym.Wrapper):
    """Pass-through wrapper around the task env that keeps the episode under way (its reset and
    the actions since), so a checkpoint can put the env back where it stood by replaying them."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._start: dict | None = None
        self._actions: list[np.ndarray] = []
        self._state: np.ndarray | None = None  # the task env's state vector now, checked after a replay
        self._pending_restore: dict | None = None

    def reset(self, *, seed=None, options=None):
        if self._pending_restore is not None:
            saved, self._pending_restore = self._pending_restore, None
            return self._replay(saved)
        observation, info = self.env.reset(seed=seed, options=options)
        raw = self.env.unwrapped
        self._start = {"layout": raw.layout.to_dict(), "instruction": raw.instruction.text,
                       "rng": raw.np_random.bit_generator.state}
        self._actions = []
        self._state = np.array(observation["state"], copy=True)
        return observation, info

    def step(self, action):
        result = self.env.step(action)
        self._actions.append(np.array(action, copy=True))
        self._state = np.array(result[0]["state"], copy=True)
        return result

    def resume_state(self) -> dict:
        if self._start is None:
            raise RuntimeError("EpisodeLog: no episode to store (the env was never reset through it)")
        return {"start": copy.deepcopy(self._start), "actions": [a.copy() for a in self._actions],
                "rng": self.env.unwrapped.np_random.bit_generator.state, "state": self._state.copy()}

    def restore_on_reset(self, saved: dict) -> None:
        self._pending_restore = saved

    def _replay(self, saved: dict):
        raw, start = self.env.unwrapped, saved["start"]
        counted = dict(getattr(raw, "timing", {}))  # the replay is no work of the run: env steps as uninterrupted
        observation, info = self.env.reset(options={"layout": start["layout"], "instruction": start["instruction"]})
        raw.np_random.bit_generator.state = start["rng"]
        for k, action in enumerate(saved["actions"]):
            observation, _, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                raise RuntimeError(f"replaying the checkpoint's episode ended it at step {k + 1} of "
                                   f"{len(saved['actions'])}: the engine did not repeat itself")
        if "state" in saved and not np.array_equal(observation["state"], saved["state"]):
            warnings.warn(f"replaying the checkpoint's episode ({len(saved['actions'])} steps) did not end in the "
                          f"state it stored (the engine did not repeat itself): this resumed run goes on from a "
                          f"slightly different state than an uninterrupted one would", RuntimeWarning, stacklevel=2)
        raw.np_random.bit_generator.state = saved["rng"]
        if counted:
            raw.timing.update(counted)
        self._start, self._actions = copy.deepcopy(start), [np.array(a, copy=True) for a in saved["actions"]]
        self._state = np.array(observation["state"], copy=True)
        return observation, info


def wrapper_chain(env) -> list:
    """``env`` and every env it wraps, outermost first."""
    chain = [env]
    while isinstance(chain[-1], gym.Wrapper):
        chain.append(chain[-1].env)
    return chain


def supports_exact_resume(env) -> bool:
    """Whether the chain has an :class:`EpisodeLog` (the task env can be put back mid-episode)."""
    return any(isinstance(w, EpisodeLog) for w in wrapper_chain(env))


def capture_chain(env) -> list:
    """(position, class name, state) of every wrapper of ``env``'s chain that keeps state."""
    if not supports_exact_resume(env):
        raise RuntimeError("exact resume needs the task env wrapped in EpisodeLog")
    return [(k, type(w).__name__, w.resume_state()) for k, w in enumerate(wrapper_chain(env))
            if hasattr(w, "resume_state")]


def restore_chain(env, saved: list) -> None:
    """Tell every stateful wrapper of ``env``'s chain what the next reset restores (the caller
    then resets the vectorised env once)."""
    chain = wrapper_chain(env)
    here = [(k, type(w).__name__) for k, w in enumerate(chain) if hasattr(w, "resume_state")]
    stored = [(k, name) for k, name, _ in saved]
    if here != stored:
        raise RuntimeError(f"the checkpoint was made with the env wrappers {stored}, this code has {here}; "
                           f"resume it with the code that made it, or start the run afresh")
    for k, _, state in saved:
        chain[k].restore_on_reset(state)
