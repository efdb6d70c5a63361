"""A posture objective for MuJoCo's 7-joint arm, in the null space of its welded hand.

The hand is welded to a mocap body (position and orientation: six constraints), so one degree of
freedom of the seven joints (the elbow's swivel about the shoulder-wrist line) is held by
nothing and ends wherever the route there left it. Pictures of one state then differ by route
(docs/engines/mujoco.md, "Control"). This module adds what PyBullet's IK rest pose does there: a
joint-space spring toward the arm's calibrated rest configuration, plus a push away from the joint
limits, projected into the null space of the hand's Jacobian,

    tau = N (K (q_rest - q) + K_limit * push(q) - D qdot),   N = I - pinv(J) J,

so it moves the arm along the postures that keep the hand where it is and applies no static force
at the hand (J's pseudo-inverse transpose maps tau to zero): the weld, not this spring, sets the
hand. Without the push a joint ends on its limit where the rest posture is far (the far edge of the
workspace), and the limit's constraint force, which is not in the null space, moves the hand by
up to 5 mm. A plain joint spring (no projection) pulls the hand 5-13 mm off its command at useful
stiffness (docs/results/tuning/mujoco_posture_spring.py). MuJoCo has no null-space controller of
its own and neither does gymnasium or metaworld, hence these few lines.

The torque is recomputed every UPDATE_SUBSTEPS substeps (the posture moves on a ~0.1 s scale),
into ``data.qfrc_applied`` on the arm's dofs, which nothing else in the backend writes.
"""

from __future__ import annotations

import mujoco
import numpy as np

#: Joint-space stiffness toward the rest configuration (N m / rad) and damping in the null space
#: (N m s / rad). 20 makes two pictures of one state differ by 0.6 % of pixels on average over 40
#: layouts (7.3 % without); 50 drives a joint into its limit at the far edge (session 16,
#: docs/results/tuning/mujoco_posture_nullspace.py).
STIFFNESS = 20.0
DAMPING = 1.0
#: Within this distance of a joint limit (rad) a spring of LIMIT_STIFFNESS (N m / rad) pushes
#: the joint back, so the posture's equilibrium keeps off the limits.
LIMIT_MARGIN = 0.15
LIMIT_STIFFNESS = 300.0
#: Substeps between two computations of the torque.
UPDATE_SUBSTEPS = 10


class NullSpacePosture:
    """Holds the arm's redundant degree of freedom at a posture that depends on the hand's
    position alone (see the module docstring)."""

    def __init__(self, model: "mujoco.MjModel", hand_body: int, arm_joints: tuple[str, ...], rest_qpos: np.ndarray):
        joint_ids = [model.joint(name).id for name in arm_joints]
        self.model = model
        self.hand_body = hand_body
        self.dofs = np.array([model.jnt_dofadr[j] for j in joint_ids])
        self.qpos_index = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self.rest = np.asarray(rest_qpos, np.float64)[self.qpos_index].copy()
        self.limits = model.jnt_range[joint_ids].copy()
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def hand_jacobian(self, data: "mujoco.MjData") -> np.ndarray:
        """The hand's 6 x 7 Jacobian (position, then orientation) over the arm's joints, from
        ``data``'s kinematics (current after ``mj_forward``; after ``mj_step``, one substep old)."""
        mujoco.mj_jacBody(self.model, data, self._jacp, self._jacr, self.hand_body)
        return np.vstack([self._jacp[:, self.dofs], self._jacr[:, self.dofs]])

    def torque(self, data: "mujoco.MjData") -> np.ndarray:
        q = data.qpos[self.qpos_index]
        low, high = self.limits[:, 0], self.limits[:, 1]
        push = np.clip(LIMIT_MARGIN - (q - low), 0.0, None) - np.clip(LIMIT_MARGIN - (high - q), 0.0, None)
        desired = STIFFNESS * (self.rest - q) + LIMIT_STIFFNESS * push - DAMPING * data.qvel[self.dofs]
        # N d = d - pinv(J) J d with pinv(J) = J^T (J J^T)^-1 (J has full row rank in the
        # workspace: its smallest singular value is 0.16 or more): one 6 x 6 solve, no SVD.
        jacobian = self.hand_jacobian(data)
        return desired - jacobian.T @ np.linalg.solve(jacobian @ jacobian.T, jacobian @ desired)

    def step(self, data: "mujoco.MjData", substeps: int) -> None:
        """Run ``substeps`` physics substeps with the posture torque applied, refreshed every
        UPDATE_SUBSTEPS."""
        done = 0
        while done < substeps:
            chunk = min(UPDATE_SUBSTEPS, substeps - done)
            data.qfrc_applied[self.dofs] = self.torque(data)
            mujoco.mj_step(self.model, data, nstep=chunk)
            done += chunk

    @staticmethod
    def describe() -> dict:
        return {"stiffness": STIFFNESS, "damping": DAMPING, "limit_margin": LIMIT_MARGIN,
                "limit_stiffness": LIMIT_STIFFNESS, "update_substeps": UPDATE_SUBSTEPS}
