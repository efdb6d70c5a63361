"""The gymnasium environment: one task (tasks/) on one physics backend (backends/)."""

from __future__ import annotations

import time
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from backends.base import Backend
from backends.registry import make_backend
from tasks import spec
from tasks.goals import check_feasible, feasible_instructions, goals, sample_episode
from tasks.instructions import encode, encoding_dim, parse_instruction
from tasks.layout import Layout
from tasks.scoring import distances, error_cm, is_success, reward

ENV_ID = "ifig_bench/PuckArrangement-v0"
RESET_OPTIONS = ("layout", "instruction")
#: Bounds of the state observation: far beyond the table, so any non-fault state lies inside.
STATE_BOUND = 2.0


class PuckArrangementEnv(gym.Env):
    """Follow an instruction by pushing pucks with a Sawyer arm (IFIG, Kanu et al. 2020).

    Made with ``gymnasium.make("ifig_bench/PuckArrangement-v0", task="single", backend="mujoco")``.
    The task contract is ``tasks.spec`` (TASK_SPEC v1.x); this docstring summarises it.

    **Action space** ``Box(-1, 1, (2,), float32)``: the hand's commanded xy moves by
    ``0.02 * a`` metres per step (a clipped to [-1, 1], then the command clipped to the hand
    workspace x in [-0.24, 0.24], y in [0.40, 0.78]). An action of the wrong shape, with a
    non-finite entry or that is not numbers (strings, booleans) raises ValueError.

    **Observation space** ``Dict``:

    ============== ============================= =====================================================
    key            space                         meaning
    ============== ============================= =====================================================
    image          Box(0, 255, (48, 48, 3), u8)  RGB from the spec's fixed top-down camera (North up);
                                                 absent when ``include_image=False``
    state          Box(-2, 2, (6,), float32)     xy of (hand, A, B); single: A = blue, B = landmark;
                                                 multi: A = blue, B = green
    instruction    Box(0, 1, (n,), float32)      one-hot L(l); n = 11 (single), 12 (multi)
    ============== ============================= =====================================================

    **Reward** ``-sum over scored objects |x_o - g_o|`` (metres, xy). Scored: the instructed
    entity (goal from the instruction) and every other puck (goal: stay where it started).

    **Start** A layout (hand, objects) is drawn from the seed, then an instruction uniformly
    among those feasible for it. ``reset(options={"layout": {...}, "instruction": "BLUE NORTH
    GREEN"})`` sets either or both explicitly: a layout is a dict of xy pairs keyed ``hand``,
    ``blue`` and ``landmark`` (single) or ``green`` (multi); an instruction is three tokens
    (see ``tasks.instructions``). An invalid layout or an infeasible instruction raises.

    **Episode end** Terminated when every scored object is within 0.025 m of its goal
    (success). Truncated after 250 steps, or at once on a physics fault (a puck off the table
    or tipped over, a non-finite state) with ``info["physics_fault"] = True``.

    **Info** ``success`` (and ``is_success``, SB3's name), ``distances`` (m, per scored object),
    ``goals`` (xy per scored object), ``error_cm`` (mean distance, cm), ``instruction`` (text),
    ``physics_fault`` (bool) and ``physics_fault_reason`` (str or None), ``step``.

    **Timing** ``env.unwrapped.timing``: cumulative seconds in the engine's physics (``physics_s``)
    and renderer (``render_s``), and counts of steps and resets, since construction.

    **Arguments**
        task: "single" (blue puck and landmark, 15 instructions) or "multi" (blue and green
            pucks, 22 instructions).
        backend: a registered backend name, see ``backends.registry.available_backends()``.
        include_image: render the 48x48 image into the observation. Agents on ground truth and
            speed runs set False, and no renderer is created unless ``render_mode`` asks.
        render_mode: None or "rgb_array" (``render()`` returns a ``render_size`` picture).
        render_size: (width, height) of ``render()`` pictures, for people.

    **Version history**
        v0: TASK_SPEC 1.1 (tasks.spec.VERSION_HISTORY).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / spec.STEP_SECONDS))}

    def __init__(
        self,
        task: str = "single",
        backend: str = "mujoco",
        include_image: bool = True,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (240, 240),
    ):
        self.task = spec.get_task(task).name
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; "
                             f"allowed: None, {', '.join(self.metadata['render_modes'])}")
        self.render_mode = render_mode
        self.render_size = tuple(int(v) for v in render_size)
        self.include_image = bool(include_image)
        self.backend_name = backend
        self.backend: Backend = make_backend(backend, self.task, render=self.include_image or render_mode is not None)

        observation = {
            "state": spaces.Box(-STATE_BOUND, STATE_BOUND, (6,), np.float32),
            "instruction": spaces.Box(0.0, 1.0, (encoding_dim(self.task),), np.float32),
        }
        if self.include_image:
            cam = spec.CAMERA
            observation = {"image": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8), **observation}
        self.observation_space = spaces.Dict(observation)
        self.action_space = spaces.Box(-1.0, 1.0, (spec.ACTION_DIM,), np.float32)

        self.layout: Layout | None = None
        self.instruction = None
        self.goals: dict[str, np.ndarray] = {}
        self._command = np.zeros(2)
        self._encoding = np.zeros(encoding_dim(self.task), np.float32)
        self._steps = 0
        #: Cumulative wall-clock seconds spent in the engine since construction, so a trainer can
        #: split its time between simulation, rendering and learning.
        self.timing = {"physics_s": 0.0, "render_s": 0.0, "steps": 0, "resets": 0}

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options {options!r} are a {type(options).__name__}; expected a dict with keys "
                             f"{', '.join(RESET_OPTIONS)} (or None)")
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown, key=repr)}; "
                             f"allowed: {', '.join(RESET_OPTIONS)}")
        layout_arg, instruction_arg = options.get("layout"), options.get("instruction")
        if layout_arg is not None:
            layout = layout_arg if isinstance(layout_arg, Layout) else Layout.from_positions(self.task, layout_arg)
            if layout.task != self.task:
                raise ValueError(f"a {layout.task!r} layout was given to a {self.task!r} env")
            if instruction_arg is not None:
                instruction = check_feasible(instruction_arg, layout)
            else:
                feasible = feasible_instructions(layout)
                if not feasible:
                    raise ValueError(f"no instruction of task {self.task!r} is feasible for layout {layout.to_dict()}")
                instruction = feasible[int(self.np_random.integers(len(feasible)))]
        else:
            if instruction_arg is not None:
                parse_instruction(instruction_arg, self.task)  # a clear error before sampling
            layout, instruction = sample_episode(self.task, self.np_random, instruction=instruction_arg)

        self.layout, self.instruction = layout, instruction
        self.goals = goals(instruction, layout)
        self._encoding = encode(instruction, self.task)
        self._command = np.array(layout.hand, dtype=np.float64)
        self._steps = 0
        started = time.perf_counter()
        self.backend.set_layout(layout)
        physical = self.backend.state()
        self.timing["physics_s"] += time.perf_counter() - started
        self.timing["resets"] += 1
        return self._observation(physical), self._info(physical, distances(physical.positions, self.goals), None)

    def step(self, action):
        if self.layout is None:
            raise RuntimeError("call reset() before step()")
        try:
            raw = np.asarray(action)
        except ValueError:  # ragged nested lists
            raw = np.asarray(None)
        if raw.dtype.kind not in "iuf":  # strings (even "0.5"), booleans, None, dicts: never converted silently
            raise ValueError(f"action {action!r} is not numbers; expected {spec.ACTION_DIM} finite numbers "
                             f"in [-1, 1]")
        a = raw.astype(np.float64)
        if a.shape != (spec.ACTION_DIM,):
            shown = f" {a.tolist()}" if a.size <= 8 else ""
            raise ValueError(f"action{shown} has shape {a.shape}; expected ({spec.ACTION_DIM},) in [-1, 1]")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action {a.tolist()} is not finite; expected {spec.ACTION_DIM} finite numbers in [-1, 1]")
        a = np.clip(a, -1.0, 1.0)
        self._command = spec.HAND_WORKSPACE.clip(self._command + spec.ACTION_SCALE * a)
        started = time.perf_counter()
        self.backend.step(self._command)
        physical = self.backend.state()
        self.timing["physics_s"] += time.perf_counter() - started
        self.timing["steps"] += 1
        self._steps += 1

        fault = physical.fault()
        if fault:  # truncate, never crash; the reward is the last finite one we can compute
            finite = all(np.all(np.isfinite(v)) for v in physical.positions.values())
            dist = distances(physical.positions, self.goals) if finite else {o: float("nan") for o in self.goals}
            step_reward = reward(dist) if finite else 0.0
            return self._observation(physical, safe=True), step_reward, False, True, self._info(physical, dist, fault)
        dist = distances(physical.positions, self.goals)
        success = is_success(dist)
        truncated = (not success) and self._steps >= spec.MAX_EPISODE_STEPS
        return self._observation(physical), reward(dist), success, truncated, self._info(physical, dist, None)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the env with render_mode='rgb_array'")
            return None
        return self.backend.render(*self.render_size)

    def close(self):
        backend = getattr(self, "backend", None)
        if backend is not None:
            backend.close()
        super().close()

    # -- helpers ------------------------------------------------------------------------------
    @property
    def command(self) -> np.ndarray:
        """The hand's commanded xy (where the hand is being driven to)."""
        return self._command.copy()

    def _observation(self, physical, safe: bool = False) -> dict[str, np.ndarray]:
        state = physical.vector(self.task)
        if safe:  # a faulted state may be non-finite or far away; keep the observation in its space
            state = np.clip(np.nan_to_num(state, nan=0.0), -STATE_BOUND, STATE_BOUND)
        obs = {"state": state.astype(np.float32), "instruction": self._encoding.copy()}
        if self.include_image:
            started = time.perf_counter()
            obs = {"image": self.backend.render(), **obs}
            self.timing["render_s"] += time.perf_counter() - started
        return obs

    def _info(self, physical, dist: dict[str, float], fault: str | None) -> dict[str, Any]:
        success = fault is None and is_success(dist)
        return {
            "success": success,
            "is_success": success,
            "distances": dist,
            "goals": {o: g.tolist() for o, g in self.goals.items()},
            "error_cm": error_cm(dist),
            "instruction": self.instruction.text,
            "physics_fault": fault is not None,
            "physics_fault_reason": fault,
            "step": self._steps,
        }
