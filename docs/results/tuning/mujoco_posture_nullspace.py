"""MuJoCo's null-space posture spring: is a picture a function of the state, and is the hand still
where it is commanded? (session 16)

backends/mujoco_posture.py holds the arm's redundant joint with a spring toward the rest
configuration projected into the null space of the hand's Jacobian (plus a push off the joint
limits). This script sets its stiffness and damping (module constants, for this process only;
0 = the arm as it was before session 16, no posture objective) and measures for each:

* ``pixels_differ_*``: the conformance test's figure (ifig_bench/experiment/picture_repeatability.py)
  over ``LAYOUTS`` layouts of the seeded training stream: the share of pixels that differ between
  a layout's reset picture and the picture after the hand was driven back from 12 cm away;
* ``hand_lag_mm_*``, ``rest_error_mm_*``: the hand's distance from its command at the end of a 2 cm
  step and after 10 steps at rest, over a 4 x 4 grid of the workspace and 4 directions
  (mujoco_posture_spring.hand_tracking; the spec allows HAND_TRACKING_TOLERANCE);
* ``step_ms``: one env step of the backend without rendering (1,000 random moves; the machine's
  load makes it noisy: compare rows of one run).

    python docs/results/tuning/mujoco_posture_nullspace.py OUT.json [LAYOUTS] [STIFFNESS:DAMPING ...]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from mujoco_posture_spring import hand_tracking  # the same figures as the joint-spring experiment

import backends.mujoco_posture as mujoco_posture
import ifig_bench  # noqa: F401  (registers the env)
from backends.registry import make_backend
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.picture_repeatability import differing_pixel_share, pictures_of_one_state
from tasks import spec
from tasks.layout import sample_layout

BACKEND_LIMIT_STIFFNESS = mujoco_posture.LIMIT_STIFFNESS


def step_ms(steps: int = 1000) -> float:
    backend = make_backend("mujoco", "single", render=False)
    try:
        backend.set_layout(sample_layout("single", np.random.default_rng(1)))
        rng = np.random.default_rng(0)
        hand = backend.state().positions["hand"].copy()
        start = time.perf_counter()
        for _ in range(steps):
            hand = spec.HAND_WORKSPACE.clip(hand + spec.ACTION_SCALE * rng.uniform(-1, 1, 2))
            backend.step(hand)
        return 1000 * (time.perf_counter() - start) / steps
    finally:
        backend.close()


def main() -> None:
    out_path = Path(sys.argv[1])
    layouts = int(sys.argv[2]) if len(sys.argv) > 2 else 40
    settings = [tuple(map(float, s.split(":"))) for s in sys.argv[3:]] or [(0.0, 0.0), (10.0, 0.5), (20.0, 1.0)]
    rows = []
    for stiffness, damping in settings:
        mujoco_posture.STIFFNESS, mujoco_posture.DAMPING = stiffness, damping
        # stiffness 0: no posture objective at all (no push off the limits either)
        mujoco_posture.LIMIT_STIFFNESS = BACKEND_LIMIT_STIFFNESS if stiffness else 0.0
        env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
        try:
            shares = [differing_pixel_share(a["image"], b["image"])
                      for a, b in pictures_of_one_state(env, layouts, seed=27_182)]
        finally:
            env.close()
        row = {"stiffness": stiffness, "damping": damping, "limit_stiffness": mujoco_posture.LIMIT_STIFFNESS,
               "pixels_differ_mean": float(np.mean(shares)), "pixels_differ_median": float(np.median(shares)),
               "pixels_differ_max": float(np.max(shares)), "layouts": layouts, **hand_tracking(), "step_ms": step_ms()}
        rows.append(row)
        print(json.dumps(row), flush=True)
        out_path.write_text(json.dumps({"tolerance_mm": 1000 * spec.HAND_TRACKING_TOLERANCE,
                                        "limit_margin": mujoco_posture.LIMIT_MARGIN,
                                        "update_substeps": mujoco_posture.UPDATE_SUBSTEPS, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
