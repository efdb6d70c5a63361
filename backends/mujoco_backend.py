"""MuJoCo reference backend: metaworld's Sawyer, a mocap-welded hand, the spec's pucks and camera.

- Scene: the arm, hand, fingers, meshes and mocap body come unchanged from the installed
  ``metaworld`` package; the table, pucks, landmark, lights and camera are generated here
  from ``tasks.spec`` (no metaworld texture, so the picture can be matched on other engines).
- Physics: dt 2 ms x 50 substeps, Newton, 50 iterations, elliptic cones, ``multiccd`` on
  (without it a flat cylinder sinks ~1.2 cm into the table box and cannot be pushed).
  Friction by MuJoCo's max-of-pair rule (``mujoco_tools.max_rule_frictions``).
- Control: the hand is welded to a mocap body, the arm gravity-compensated; the hand height
  is calibrated once at build so the closed gripper clears the table by HAND_CLEARANCE. A
  null-space posture spring (``mujoco_posture``) holds the arm's redundant joint, so the picture
  of a state does not depend on the route the hand took.
- Rendering: one ``mujoco.Renderer`` per size, shadows and MSAA off: 4-6 ms per 48x48 frame.

docs/engines/mujoco.md has every setting, what was measured and why, and the engine facts
(MuJoCo 3.3.0, metaworld 3.1.1) this module relies on.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

try:  # MUJOCO_GL is set: importing this module ran backends/__init__.py first
    import mujoco
except ImportError as exc:  # pragma: no cover - mujoco is a dependency
    from backends.base import BackendUnavailable

    raise BackendUnavailable(f"the MuJoCo backend needs the 'mujoco' package ({exc})") from exc

from backends.base import BackendUnavailable
from backends.mujoco_posture import NullSpacePosture
from backends.mujoco_tools import (
    TABLE_HALF_THICKNESS,
    MujocoFamilyBackend,
    collision_geoms_below,
    describe_max_rule_frictions,
    lowest_point,
    max_rule_frictions,
    place_objects,
    set_hand_friction,
)
from tasks import spec
from tasks.layout import Layout

TIMESTEP = 0.002
SUBSTEPS = int(round(spec.STEP_SECONDS / TIMESTEP))
SOLVER = "Newton"
ITERATIONS = 50
#: metaworld's "gripper pointing down" orientation (w, x, y, z), normalised.
HAND_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
#: Simulated seconds given to the weld to bring the arm to a new layout's hand position.
SETTLE_SECONDS = 0.6
#: Arm joint damping (N m s / rad). metaworld's 10 makes the arm lag its weld by up to 2.5 cm
#: during a 2 cm step; the spec asks for 5 mm by the end of the step. The weld (critically
#: damped, solref 0.02) supplies the damping that matters.
ARM_JOINT_DAMPING = 0.5
ARM_JOINTS = tuple(f"right_j{i}" for i in range(7))
#: metaworld's finger actuator commands that close the gripper.
FINGERS_CLOSED = np.array([1.0, -1.0])


def metaworld_assets() -> Path:
    try:
        import metaworld
    except ImportError as exc:
        raise BackendUnavailable(f"the MuJoCo backend takes the Sawyer from the 'metaworld' package ({exc})") from exc
    return Path(metaworld.__file__).parent / "assets"


def _rgba(rgb) -> str:
    return " ".join(f"{c:g}" for c in (*rgb, 1.0))


def _camera_xml() -> str:
    right, up, _ = spec.camera_axes()
    c = spec.CAMERA
    xy_axes = " ".join(f"{v:.9g}" for v in (*right, *up))
    return f'<camera name="spec_camera" pos="{" ".join(map(str, c.eye))}" xyaxes="{xy_axes}" fovy="{c.fovy_degrees}"/>'


def _puck_xml(name: str, friction: float) -> str:
    r, h, m = spec.PUCK_RADIUS, spec.PUCK_HEIGHT, spec.PUCK_MASS
    i_axis = m * r * r / 2.0
    i_side = m * (3 * r * r + h * h) / 12.0
    return f"""
    <body name="{name}" pos="0 0.6 {spec.puck_rest_height()}">
      <freejoint name="{name}_joint"/>
      <inertial pos="0 0 0" mass="{m}" diaginertia="{i_side} {i_side} {i_axis}"/>
      <geom name="{name}_geom" type="cylinder" size="{r} {h / 2}" rgba="{_rgba(spec.COLORS[name])}"
            friction="{friction} 0.005 0.0001" condim="3" contype="1" conaffinity="1"/>
    </body>"""


def scene_xml(task: str) -> str:
    """The MJCF of one task's scene; metaworld's Sawyer is included by absolute path."""
    assets = metaworld_assets()
    definition = spec.get_task(task)
    friction = max_rule_frictions()
    tx, ty = spec.TABLE_CENTER_XY
    hx, hy = spec.TABLE_HALF_SIZE_XY
    objects = []
    for obj in definition.objects:
        if obj in spec.PUCKS:
            objects.append(_puck_xml(obj, friction["puck"]))
        else:  # the landmark: a flat visual square on a mocap body, so a layout can move it
            s = spec.LANDMARK_HALF_SIZE
            objects.append(
                f"""
    <body name="{obj}" mocap="true" pos="0 0.6 {spec.TABLE_TOP_Z + spec.LANDMARK_THICKNESS / 2}">
      <geom name="{obj}_geom" type="box" size="{s} {s} {spec.LANDMARK_THICKNESS / 2}"
            rgba="{_rgba(spec.COLORS[obj])}" contype="0" conaffinity="0"/>
    </body>"""
            )
    return f"""
<mujoco model="ifig_puck_arrangement_{task}">
  <compiler angle="radian" meshdir="{assets / 'sawyer_xyz'}" texturedir="{assets / 'sawyer_xyz'}"/>
  <include file="{assets / 'objects/assets/xyz_base_dependencies.xml'}"/>
  <option timestep="{TIMESTEP}" iterations="{ITERATIONS}" tolerance="1e-10" solver="{SOLVER}"
          jacobian="dense" cone="elliptic">
    <flag multiccd="enable"/>
  </option>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <rgba haze="0.6 0.6 0.6 1"/>
  </visual>
  <worldbody>
    <light directional="true" castshadow="false" diffuse="0.3 0.3 0.3" specular="0 0 0" pos="0 0.6 2" dir="0 0 -1"/>
    <geom name="table" type="box" pos="{tx} {ty} {spec.TABLE_TOP_Z - TABLE_HALF_THICKNESS}"
          size="{hx} {hy} {TABLE_HALF_THICKNESS}" rgba="{_rgba(spec.TABLE_RGB)}"
          friction="{friction["table"]} 0.005 0.0001" condim="3"
          contype="1" conaffinity="1"/>
    {_camera_xml()}
    <include file="{assets / 'objects/assets/xyz_base.xml'}"/>
    {''.join(objects)}
  </worldbody>
  <actuator>
    <position ctrllimited="true" ctrlrange="-1 1" joint="r_close" kp="400"/>
    <position ctrllimited="true" ctrlrange="-1 1" joint="l_close" kp="400"/>
  </actuator>
  <equality>
    <weld body1="mocap" body2="hand" solref="0.02 1" relpose="0 0 0 -1 0 0 0" torquescale="5"/>
  </equality>
</mujoco>
"""


def compile_scene(task: str) -> "mujoco.MjModel":
    """Compile the scene with gravity compensation on the arm.

    Without it the soft weld lets the arm sag under gravity: the hand sits 3 mm from its
    command at rest and drops 7 mm at the workspace corners, which would put the fingers on
    the table. metaworld's XML cannot carry the attribute (it is included unchanged), so it is
    set through MjSpec before compiling.
    """
    scene = mujoco.MjSpec.from_string(scene_xml(task))
    pending = [scene.body("right_arm_base_link")]
    while pending:
        body = pending.pop()
        body.gravcomp = 1.0
        pending.extend(body.bodies)
    for joint in ARM_JOINTS:
        scene.joint(joint).damping = ARM_JOINT_DAMPING
    return scene.compile()


class MujocoBackend(MujocoFamilyBackend):
    """The task's scene in MuJoCo (docs/engines/mujoco.md: every setting and why)."""

    name = "mujoco"

    def __init__(self, task: str, render: bool = True):
        super().__init__(task, render)
        self.model = compile_scene(task)
        self.data = mujoco.MjData(self.model)
        self._hand_body = self.model.body("hand").id
        self._mocap = self.model.body("mocap").mocapid[0]
        self._puck_bodies = {p: self.model.body(p).id for p in self.definition.pucks}
        self._puck_qpos = {p: self.model.jnt_qposadr[self.model.joint(f"{p}_joint").id] for p in self.definition.pucks}
        self._puck_qvel = {p: self.model.jnt_dofadr[self.model.joint(f"{p}_joint").id] for p in self.definition.pucks}
        self._landmark_mocap = {o: self.model.body(o).mocapid[0] for o in self.landmark_names}
        self._hand_geoms = collision_geoms_below(self.model, self.model.body("right_hand").id)
        set_hand_friction(self.model, self._hand_geoms)
        self._posture: NullSpacePosture | None = None  # calibration runs without it
        self._arm_rest_qpos, self.hand_height = self._calibrate_hand()
        self._posture = NullSpacePosture(self.model, self._hand_body, ARM_JOINTS, self._arm_rest_qpos)
        self._open_renderers()

    # -- construction helpers ---------------------------------------------------------------
    def _lowest_hand_point(self) -> float:
        return lowest_point(self.model, self.data, self._hand_geoms)

    def _settle_hand(self, xy, z: float, seconds: float) -> None:
        self.data.mocap_pos[self._mocap] = [xy[0], xy[1], z]
        self.data.mocap_quat[self._mocap] = HAND_QUAT
        self.data.ctrl[:] = FINGERS_CLOSED
        self._run_substeps(int(round(seconds / TIMESTEP)))

    def _run_substeps(self, substeps: int) -> None:
        if self._posture is None:
            mujoco.mj_step(self.model, self.data, nstep=substeps)
        else:
            self._posture.step(self.data, substeps)

    def _calibrate_hand(self) -> tuple[np.ndarray, float]:
        """Mocap z that puts the closed gripper's lowest point HAND_CLEARANCE above the table,
        and the arm's joint configuration there (the start of every reset)."""
        centre = [(spec.HAND_WORKSPACE.x_min + spec.HAND_WORKSPACE.x_max) / 2,
                  (spec.HAND_WORKSPACE.y_min + spec.HAND_WORKSPACE.y_max) / 2]
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        z = 0.15
        mujoco.mj_resetData(self.model, self.data)
        for _ in range(3):
            self._settle_hand(centre, z, 1.5)
            z += spec.TABLE_TOP_Z + spec.HAND_CLEARANCE - self._lowest_hand_point()
        self._settle_hand(centre, z, 1.5)
        self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        return self.data.qpos.copy(), float(z)

    # -- BackendBase hooks -------------------------------------------------------------------
    def _place(self, layout: Layout) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._arm_rest_qpos
        mujoco.mj_forward(self.model, self.data)  # the posture spring's Jacobian needs current kinematics
        # Bring the arm to the layout's hand position with contacts off, so it cannot sweep
        # anything on its way; the pucks are placed afterwards.
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        try:
            self._settle_hand(layout.hand, self.hand_height, SETTLE_SECONDS)
        finally:
            self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.data.qvel[:] = 0.0
        self.data.qacc_warmstart[:] = 0.0
        place_objects(self.data, layout, self._puck_qpos, self._landmark_mocap)
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    def _step(self, hand_target_xy) -> None:
        self.data.mocap_pos[self._mocap] = [hand_target_xy[0], hand_target_xy[1], self.hand_height]
        self._run_substeps(SUBSTEPS)

    def _hand_point(self) -> np.ndarray:
        return self.data.xpos[self._hand_body]

    def _release(self) -> None:
        self._renderers.close()

    def describe(self) -> dict:
        return {
            "engine": "mujoco",
            "version": mujoco.__version__,
            "robot": "Rethink Sawyer, metaworld assets (xyz_base.xml)",
            "metaworld_assets": str(metaworld_assets()),
            "dt": TIMESTEP,
            "substeps": SUBSTEPS,
            "step_seconds": TIMESTEP * SUBSTEPS,
            "solver": SOLVER,
            "iterations": ITERATIONS,
            "cone": "elliptic",
            "multiccd": True,
            "control": "mocap weld (solref 0.02 1, torquescale 5), arm gravity-compensated, "
                       "null-space posture spring toward the rest configuration",
            "posture": NullSpacePosture.describe(),
            "arm_joint_damping": ARM_JOINT_DAMPING,
            "hand_height": self.hand_height,
            **describe_max_rule_frictions("hand"),
            "render": {"shadowsize": 0, "offsamples": 0, "shadows": False, "reflections": False,
                       "gl": os.environ.get("MUJOCO_GL")},
        }

    def anchors(self) -> dict:
        """The engine's own calls for the same work, for the speed suite to measure beside ours."""

        def raw_step(hand_target_xy):
            self.data.mocap_pos[self._mocap, :2] = hand_target_xy
            mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)

        anchors = {"raw_step": raw_step}
        if self.render_enabled:
            renderer = self._renderers.get(spec.CAMERA.width, spec.CAMERA.height)

            def raw_render():
                renderer.update_scene(self.data, camera="spec_camera")
                return renderer.render()

            anchors["raw_render"] = raw_render
        return anchors
