"""A posture for MuJoCo's arm: does a joint spring make a picture a function of the state? (session 15)

MuJoCo's 7-joint arm, its hand welded to a mocap body, ends in another posture for the same hand
position depending on the route (docs/engines/mujoco.md): 7.3 % of pixels differ between two
pictures of one state. This script gives the seven arm joints a spring toward the calibrated rest
configuration (``jnt_stiffness`` = K N m/rad, ``qpos_spring`` = the rest qpos; MuJoCo's passive
joint spring), patched into the backend for this process only, and measures for each K:

* ``pixels_differ``: the conformance test's figure (ifig_bench/experiment/picture_repeatability.py)
  over ``LAYOUTS`` layouts: the share of pixels that differ between a
  layout's reset picture and the picture after the hand was driven back from 12 cm away;
* ``hand_lag_mm``: the hand's distance from its command at the end of 2 cm steps (the spec asks
  for HAND_TRACKING_TOLERANCE), worst and mean over a 4 x 4 grid of the workspace and 4 directions;
* ``rest_error_mm``: the hand's distance from its command after 10 steps at rest there.

    python docs/results/tuning/mujoco_posture_spring.py OUT.json [LAYOUTS] [K ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import backends.mujoco_backend as mujoco_backend
import ifig_bench  # noqa: F401  (registers the env)
from ifig_bench.env import ENV_ID
from ifig_bench.experiment.picture_repeatability import differing_pixel_share, pictures_of_one_state
from tasks import spec

ARM_JOINTS = 7


def patch(stiffness: float) -> None:
    original = getattr(mujoco_backend.MujocoBackend, "_unpatched_init", mujoco_backend.MujocoBackend.__init__)
    mujoco_backend.MujocoBackend._unpatched_init = original

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        self.model.jnt_stiffness[:ARM_JOINTS] = stiffness
        self.model.qpos_spring[:ARM_JOINTS] = self._arm_rest_qpos[:ARM_JOINTS]

    mujoco_backend.MujocoBackend.__init__ = init


def hand_tracking() -> dict:
    from backends.registry import make_backend
    from tasks.layout import Layout

    backend = make_backend("mujoco", "single", render=False)
    lags, rests = [], []
    try:
        xs = np.linspace(spec.HAND_WORKSPACE.x_min + 0.03, spec.HAND_WORKSPACE.x_max - 0.03, 4)
        ys = np.linspace(spec.HAND_WORKSPACE.y_min + 0.03, spec.HAND_WORKSPACE.y_max - 0.03, 4)
        for x in xs:
            for y in ys:
                for direction in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    # the objects parked far from the hand's path (a valid layout)
                    try:
                        layout = Layout.from_positions("single", {"hand": [x, y], "blue": [-0.1 if x > 0 else 0.1, 0.6],
                                                                  "landmark": [0.1 if x > 0 else -0.1, 0.7]})
                    except ValueError:
                        continue
                    backend.set_layout(layout)
                    target = spec.HAND_WORKSPACE.clip(np.array([x, y]) + 0.02 * np.array(direction))
                    backend.step(target)
                    lags.append(float(np.linalg.norm(backend.state().positions["hand"] - target)))
                    for _ in range(10):
                        backend.step(target)
                    rests.append(float(np.linalg.norm(backend.state().positions["hand"] - target)))
    finally:
        backend.close()
    return {"hand_lag_mm_worst": 1000 * max(lags), "hand_lag_mm_mean": 1000 * float(np.mean(lags)),
            "rest_error_mm_worst": 1000 * max(rests), "rest_error_mm_mean": 1000 * float(np.mean(rests)),
            "moves": len(lags)}


def main() -> None:
    out_path = Path(sys.argv[1])
    layouts = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    stiffnesses = [float(k) for k in sys.argv[3:]] or [0.0, 1.0, 5.0, 20.0]
    rows = []
    for k in stiffnesses:
        patch(k)
        env = gym.make(ENV_ID, task="single", backend="mujoco", include_image=True)
        try:
            shares = [differing_pixel_share(a["image"], b["image"])
                      for a, b in pictures_of_one_state(env, layouts, seed=27_182)]
        finally:
            env.close()
        row = {"stiffness": k, "pixels_differ_mean": float(np.mean(shares)),
               "pixels_differ_median": float(np.median(shares)), "layouts": layouts, **hand_tracking()}
        rows.append(row)
        print(json.dumps(row), flush=True)
        out_path.write_text(json.dumps({"tolerance_mm": 1000 * spec.HAND_TRACKING_TOLERANCE, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
