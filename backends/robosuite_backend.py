"""robosuite backend: robosuite's own Sawyer, driven by its OSC position controller, in a scene
built from the spec.

- Scene: robosuite's ``Sawyer`` (meshes, torque actuators, pedestal, RethinkGripper); arena,
  table, pucks, landmark, lights and camera from ``tasks.spec``. The arm base stands where
  metaworld's does (origin, table-top height, facing North), so the reach matches MuJoCo's.
- Physics: robosuite's 2 ms timestep, control_freq 10 Hz (50 substeps per step), with
  ``multiccd`` on, no air density/viscosity and MuJoCo's default puck contacts; friction by
  MuJoCo's max-of-pair rule (``mujoco_tools.max_rule_frictions``).
- Control: robosuite's OSC_POSITION, absolute world-frame goals, kp 2000, damping 0.8, full
  operational-space inertia; the gripper held closed. Our step is robosuite's control loop
  without observables, reward and horizon (bit-identical, tested).
- Layouts: no hard reset; a layout is set directly (IK from the rest posture), independent of history.
- Rendering: only the visual group, cheaper arm meshes (robosuite's Sawyer STLs) and a
  decimated gripper: 29k triangles, ~2 ms per 48x48 frame instead of ~11 ms.

docs/engines/robosuite.md has every setting, what was measured and why, and the engine facts
(robosuite 1.5.2 on MuJoCo 3.3.0) this module relies on.
"""

from __future__ import annotations

import functools
import logging
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

from backends.base import BackendUnavailable
from backends.mujoco_tools import (
    TABLE_HALF_THICKNESS,
    MujocoFamilyBackend,
    collision_geoms_below,
    decimate,
    describe_max_rule_frictions,
    lowest_point,
    max_rule_frictions,
    place_objects,
    set_hand_friction,
)
from tasks import spec
from tasks.layout import Layout


class _UnusedRobotWarnings(logging.Filter):
    """robosuite warns on every import that it could not load robosuite_models and mink's
    whole-body IK (optional extras for robots, GR1 and others, this suite never uses), and, in three
    lines, that it found no private macro file (its own settings file, which this suite does not
    need: it reads only robosuite's default SIMULATION_TIMESTEP). Those messages only are dropped;
    every other robosuite message passes."""

    MESSAGES = ("Could not import robosuite_models.", "Could not load the mink-based whole-body IK.",
                "No private macro file found!", "It is recommended to use a private macro file")
    #: The macro warning's third line: "To setup, run: python <robosuite>/scripts/setup_macros.py".
    MACRO_SETUP = ("To setup, run: python ", "setup_macros.py")

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if message.startswith(self.MACRO_SETUP[0]) and message.endswith(self.MACRO_SETUP[1]):
            return False
        return not message.startswith(self.MESSAGES)


#: robosuite's logger (robosuite.utils.log_utils.DefaultLogger), filtered before robosuite is imported.
ROBOSUITE_LOGGER = "robosuite_logs"
logging.getLogger(ROBOSUITE_LOGGER).addFilter(_UnusedRobotWarnings())

try:
    import mujoco
    import robosuite
    import robosuite.macros as robosuite_macros
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
    from robosuite.models.arenas import Arena
    from robosuite.models.objects import CylinderObject
    from robosuite.models.tasks import ManipulationTask
    from robosuite.utils.mjcf_utils import array_to_string, new_body, new_element, new_geom, xml_path_completion
except ImportError as exc:  # pragma: no cover - robosuite is a dependency
    raise BackendUnavailable(f"the robosuite backend needs the 'robosuite' and 'mujoco' packages ({exc})") from exc

logging.getLogger(ROBOSUITE_LOGGER).setLevel(logging.ERROR)  # robosuite logs every controller config it loads

ROBOT = "Sawyer"
TIMESTEP = float(robosuite_macros.SIMULATION_TIMESTEP)
CONTROL_FREQ = int(round(1.0 / spec.STEP_SECONDS))
SUBSTEPS = int(round(spec.STEP_SECONDS / TIMESTEP))
#: OSC stiffness and damping ratio (robosuite: 150 and 1) and full operational-space
#: decoupling (robosuite: uncoupled); measured in docs/engines/robosuite.md, "Control".
OSC_KP = 2000.0
OSC_DAMPING_RATIO = 0.8
UNCOUPLE_POS_ORI = False
#: Where the arm base (right_arm_base_link) stands: metaworld's place for the same arm.
ARM_BASE_POS = np.array([0.0, 0.0, spec.TABLE_TOP_Z])
#: Yaw of the robot base: robosuite's Sawyer faces +x, the spec's robot faces +y.
ARM_BASE_YAW = np.pi / 2
#: Gripper orientation: z-axis pointing down, the fingers closing along North-South as
#: metaworld's claws do. The closed RethinkGripper is then, at puck height, a flat bar 39 mm
#: wide (North-South) and 10 mm deep (East-West): a push along an axis meets a flat face and
#: goes straight (turned 45 degrees the bar ploughs a pushed puck 5 cm sideways in 10 steps).
#: Columns are the gripper base's axes in the world; of the two such orientations (the
#: gripper is symmetric) this one keeps right_j6 near the middle of its range.
GRIPPER_YAW = 0.0
_c, _s = np.cos(GRIPPER_YAW), np.sin(GRIPPER_YAW)
GRIPPER_BASE_AXES = np.array([[_c, -_s, 0.0], [_s, _c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
#: robosuite's gripper command that closes the RethinkGripper (-1 opens).
GRIPPER_CLOSE = 1.0
#: Bodies the spec camera can never see, whose visual meshes are not drawn (geom group 3): the
#: pedestal (under the table top, behind the table's South edge), the arm base, links l0 and l1
#: and the head, all within 0.35 m of the base axis at the origin, while the camera's view at
#: their heights lies North of y = 0.34 (checked in tests/test_robosuite_backend.py; l1 stays
#: at least 16 cm outside the view over an 11 x 11 grid of hand positions). They are a third of
#: the Sawyer's 290k visual triangles, and llvmpipe pays for every one it is given.
NEVER_VISIBLE_BODIES = ("fixed_mount0_", "robot0_base", "robot0_right_arm_base_link", "robot0_right_l0",
                        "robot0_right_l1", "robot0_head", "robot0_screen", "robot0_head_camera",
                        "robot0_right_torso_itb")
HIDDEN_GROUP = 3
#: The visible arm links, drawn with one mesh each: the Sawyer's STL meshes that robosuite ships
#: with its bullet_data URDF (``sawyer_description/meshes``), in the same link frames as
#: robosuite's MJCF bodies. l2..l5 are byte-identical to metaworld's STLs that the MuJoCo and
#: PyBullet backends draw; l6 is robosuite's own version (metaworld's l6 sits 7 mm higher, into
#: robosuite's gripper mount). 19k triangles instead of the 117k of robosuite's OBJ parts.
ARM_LINK_MESHES = {f"robot0_right_l{k}": f"l{k}.stl" for k in range(2, 7)}
#: The arm's colour, as metaworld's Sawyer in the MuJoCo backend.
ARM_RGBA = (0.5, 0.1, 0.1, 1.0)
#: Body-name prefix of the gripper, whose visual meshes are drawn decimated by vertex clustering
#: on a grid of GRIPPER_MESH_CELL (metres): robosuite's RethinkGripper visuals are 65k triangles.
GRIPPER_BODY_PREFIX = "gripper0_"
#: Geom group (not drawn) of robosuite's visual geoms that ARM_LINK_MESHES replace; they stay in
#: the model because robosuite's environment looks its robot's visual geoms up by name.
REPLACED_GROUP = 4
GRIPPER_MESH_CELL = 0.003
#: Damped-least-squares IK: iterations, damping and the nullspace gain toward the rest posture.
IK_ITERATIONS = 100
IK_DAMPING = 1e-4
IK_NULLSPACE_GAIN = 0.2
IK_TOLERANCE = 1e-7


def _rgba(rgb) -> str:
    return array_to_string([*rgb, 1.0])


def sawyer_stl_dir() -> Path:
    """robosuite's copy of the Rethink Sawyer's STL meshes (its bullet_data URDF's)."""
    return Path(robosuite.__file__).parent / "models/assets/bullet_data/sawyer_description/meshes"


def _is_visual(geom) -> bool:
    """A visual-only geom of robosuite's flattened XML (every attribute is explicit there)."""
    return geom.get("group") == "1" and geom.get("contype") == "0" and geom.get("conaffinity") == "0"


@functools.lru_cache(maxsize=None)
def _decimated_mesh(file: str, scale: str | None, cell: float) -> tuple[str, str]:
    """A mesh file decimated, as the ``vertex`` and ``face`` attributes of an inline MJCF mesh.

    MuJoCo reads the file (OBJ or STL) in a one-mesh model; its compiler moves the vertices to the
    mesh's inertial frame and records that frame in the geom, which maps them back to the file's
    frame here, so the inline mesh goes exactly where the file's would.
    """
    scale_attr = f' scale="{scale}"' if scale else ""
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><asset><mesh name="m" file="{file}"{scale_attr}/></asset>'
        '<worldbody><geom type="mesh" mesh="m" contype="0" conaffinity="0"/></worldbody></mujoco>'
    )
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[0])
    vertices = model.mesh_vert.astype(np.float64) @ rot.reshape(3, 3).T + model.geom_pos[0]
    vertices, faces = decimate(vertices, model.mesh_face.astype(np.int64), cell)
    return " ".join(f"{v:.6g}" for v in vertices.ravel()), " ".join(str(int(i)) for i in faces.ravel())


def _controller_config() -> dict:
    """robosuite's Sawyer composite config with the arm on OSC_POSITION, changed as the module
    docstring says."""
    config = robosuite.load_composite_controller_config(robot=ROBOT)
    arm = robosuite.load_part_controller_config(default_controller="OSC_POSITION")
    arm.update(
        input_type="absolute",
        input_ref_frame="world",
        kp=OSC_KP,
        damping_ratio=OSC_DAMPING_RATIO,
        gripper={"type": "GRIP"}, uncouple_pos_ori=UNCOUPLE_POS_ORI,
    )
    config["body_parts"] = {"right": arm}
    return config


class SpecArena(Arena):
    """robosuite's empty arena stripped to its floor, plus the spec's table, landmark, lights and camera."""

    def __init__(self, task: str, floor_z: float):
        super().__init__(xml_path_completion("arenas/empty_arena.xml"))
        for element in list(self.asset):  # skybox, floor and wall textures
            self.asset.remove(element)
        for element in list(self.worldbody):
            if element.get("name") not in ("floor", "left_eef_target", "right_eef_target"):
                self.worldbody.remove(element)  # walls, robosuite's light and cameras
        self.floor.attrib.pop("material", None)
        self.floor.set("rgba", "0.5 0.5 0.5 1")
        self.floor.set("pos", array_to_string([0.0, 0.0, floor_z]))

        tx, ty = spec.TABLE_CENTER_XY
        hx, hy = spec.TABLE_HALF_SIZE_XY
        table = new_body(name="table", pos=array_to_string([tx, ty, spec.TABLE_TOP_Z - TABLE_HALF_THICKNESS]))
        table.append(
            new_geom(
                name="table_geom", type="box", size=[hx, hy, TABLE_HALF_THICKNESS], rgba=_rgba(spec.TABLE_RGB),
                friction=[max_rule_frictions()["table"], 0.005, 0.0001], condim=3, contype=1, conaffinity=1, group=1,
            )
        )
        self.worldbody.append(table)
        for obj in spec.get_task(task).objects:
            if obj in spec.PUCKS:
                continue
            s, t = spec.LANDMARK_HALF_SIZE, spec.LANDMARK_THICKNESS
            landmark = new_body(name=obj, pos=array_to_string([tx, ty, spec.TABLE_TOP_Z + t / 2]), mocap=True)
            landmark.append(
                new_geom(name=f"{obj}_geom", type="box", size=[s, s, t / 2], rgba=_rgba(spec.COLORS[obj]),
                         contype=0, conaffinity=0, group=1)
            )
            self.worldbody.append(landmark)
        # Lights as in the MuJoCo backend, so the same layout gives nearly the same picture.
        self.worldbody.append(
            new_element("light", name="top_light", directional="true", castshadow="false", diffuse="0.3 0.3 0.3",
                        specular="0 0 0", pos=array_to_string([tx, ty, 2.0]), dir="0 0 -1")
        )
        right, up, _ = spec.camera_axes()
        camera = spec.CAMERA
        self.worldbody.append(
            new_element("camera", name="spec_camera", mode="fixed", pos=array_to_string(camera.eye),
                        xyaxes=" ".join(f"{v:.9g}" for v in (*right, *up)), fovy=f"{camera.fovy_degrees:g}")
        )


class PuckArrangementScene(ManipulationEnv):
    """The task's scene as a robosuite environment: robosuite's Sawyer plus :class:`SpecArena` and pucks.

    It defines no observables and no reward: the gymnasium env (ifig_bench.env) reads ground
    truth from the backend and scores it with tasks/.
    """

    def __init__(self, task: str):
        self.task_definition = spec.get_task(task)
        super().__init__(
            robots=ROBOT,
            controller_configs=_controller_config(),
            gripper_types="default",
            initialization_noise=None,
            use_camera_obs=False,
            has_renderer=False,
            has_offscreen_renderer=False,
            control_freq=CONTROL_FREQ,
            lite_physics=True,
            horizon=spec.MAX_EPISODE_STEPS,
            ignore_done=True,
            hard_reset=False,
            renderer="mujoco",
        )

    def _load_model(self):
        super()._load_model()  # loads the robot model
        robot_model = self.robots[0].robot_model
        robot_model.set_base_ori(np.array([0.0, 0.0, ARM_BASE_YAW]))
        # set_base_xpos places the mount's bottom; the arm base link sits this far above it.
        mount_height = -robot_model.bottom_offset[2]
        floor_z = ARM_BASE_POS[2] - mount_height
        robot_model.set_base_xpos(np.array([ARM_BASE_POS[0], ARM_BASE_POS[1], floor_z]))
        arena = SpecArena(self.task_definition.name, floor_z)

        r, h, m = spec.PUCK_RADIUS, spec.PUCK_HEIGHT, spec.PUCK_MASS
        puck_friction = max_rule_frictions()["puck"]
        self.pucks = {
            name: CylinderObject(
                name=name, size=[r, h / 2], density=m / (np.pi * r * r * h), rgba=[*spec.COLORS[name], 1.0],
                friction=[puck_friction, 0.005, 0.0001], solref=[0.02, 1.0], solimp=[0.9, 0.95, 0.001],
                joints=[{"type": "free"}], obj_type="all", duplicate_collision_geoms=True,
            )
            for name in self.task_definition.pucks
        }
        for puck in self.pucks.values():  # robosuite's primitives carry a 1 mm contact margin: pucks would float on it
            for geom in puck.get_obj().iter("geom"):
                if geom.get("margin") is not None:
                    geom.set("margin", "0")
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot_model],
                                      mujoco_objects=list(self.pucks.values()))
        self._edit_options()

    def _edit_options(self) -> None:
        """Physics and render settings written into the XML, so they exist before the sim does."""
        root = self.model.root
        option = root.find("option")
        option.set("timestep", f"{TIMESTEP:g}")
        option.set("density", "0")
        option.set("viscosity", "0")
        flag = option.find("flag")
        if flag is None:
            flag = new_element("flag", None)
            option.append(flag)
        flag.set("multiccd", "enable")
        visual = root.find("visual")
        if visual is None:
            visual = new_element("visual", None)
            root.append(visual)
        for tag in ("quality", "headlight", "rgba"):
            for element in visual.findall(tag):
                visual.remove(element)
        visual.append(new_element("quality", None, shadowsize="0", offsamples="0"))
        visual.append(new_element("headlight", None, ambient="0.5 0.5 0.5", diffuse="0.4 0.4 0.4", specular="0 0 0"))
        visual.append(new_element("rgba", None, haze="0.6 0.6 0.6 1"))

        for body in root.iter("body"):
            name = body.get("name", "")
            if name.startswith(NEVER_VISIBLE_BODIES) and not name.startswith("robot0_right_l0_"):
                for geom in body.findall("geom"):  # the body's own geoms, not its children's
                    if _is_visual(geom):
                        geom.set("group", str(HIDDEN_GROUP))
        self._edit_visual_meshes()

    def _edit_visual_meshes(self) -> None:
        """Cheaper visual meshes (docs/engines/robosuite.md, "Rendering"): each visible arm link drawn with
        the Sawyer's STL of that link instead of robosuite's OBJ parts, the gripper's meshes
        decimated. Only visual-only geoms change; their bodies carry explicit inertials, so
        masses, inertias and every collision geom stay as robosuite made them."""
        root = self.model.root
        asset = root.find("asset")
        meshes = {m.get("name"): m for m in asset.findall("mesh")}
        stl_dir = sawyer_stl_dir()
        for body in root.iter("body"):
            name = body.get("name", "")
            if name in ARM_LINK_MESHES:
                for geom in body.findall("geom"):
                    if _is_visual(geom):  # kept, as robosuite's bookkeeping names them, but not drawn
                        geom.set("group", str(REPLACED_GROUP))
                mesh_name = f"{name}_stl"
                asset.append(new_element("mesh", mesh_name, file=str(stl_dir / ARM_LINK_MESHES[name])))
                body.append(new_element("geom", f"{name}_vis", type="mesh", mesh=mesh_name,
                                        rgba=array_to_string(ARM_RGBA),
                                        contype="0", conaffinity="0", group="1"))
            elif name.startswith(GRIPPER_BODY_PREFIX):
                for geom in body.findall("geom"):
                    if _is_visual(geom) and geom.get("type") == "mesh":
                        source = meshes[geom.get("mesh")]
                        decimated = f"{source.get('name')}_decimated"
                        if decimated not in meshes:
                            vertex, face = _decimated_mesh(source.get("file"), source.get("scale"), GRIPPER_MESH_CELL)
                            meshes[decimated] = new_element("mesh", decimated, vertex=vertex, face=face)
                            asset.append(meshes[decimated])
                        geom.set("mesh", decimated)
        # Meshes no geom draws any more: not loaded, not uploaded to the renderer.
        used = {geom.get("mesh") for geom in root.iter("geom")}
        for mesh in asset.findall("mesh"):
            if mesh.get("name") not in used:
                asset.remove(mesh)

    def _setup_observables(self):
        return OrderedDict()  # ground truth is read by the backend; observables cost time every substep

    def reward(self, action=None):
        return 0.0

    def _check_success(self):
        return False


class RobosuiteBackend(MujocoFamilyBackend):
    """The task's scene in robosuite (docs/engines/robosuite.md: every setting and why)."""

    name = "robosuite"

    def __init__(self, task: str, render: bool = True):
        super().__init__(task, render)
        self.env = PuckArrangementScene(task)
        self.env.reset()  # once: builds robot, controllers and references (hard_reset=False keeps this model)
        self.sim = self.env.sim
        self.model = self.sim.model._model
        self.data = self.sim.data._data
        self.robot = self.env.robots[0]
        self.arm_controller = self.robot.part_controllers["right"]
        gripper = self.robot.gripper["right"]
        self.gripper = gripper
        self._grip_site = self.model.site(gripper.important_sites["grip_site"]).id
        self._arm_qpos = np.array(self.robot._ref_joint_pos_indexes)
        self._arm_dofs = np.array(self.robot._ref_joint_vel_indexes)
        self._gripper_controller = self.robot.part_controllers[self.robot.get_gripper_name("right")]
        actuators = self.robot._ref_actuators_indexes_dict
        self._arm_actuators = np.array(actuators["right"])
        self._gripper_actuators = np.array(actuators[self.robot.get_gripper_name("right")])
        self._arm_low, self._arm_high = self.model.actuator_ctrlrange[self._arm_actuators].T.copy()
        self._gripper_low, self._gripper_high = self.model.actuator_ctrlrange[self._gripper_actuators].T.copy()
        self._gripper_closed_action, self._finger_qpos, self._finger_closed = self._closed_gripper()
        self._puck_bodies, self._puck_qpos = {}, {}
        for name, puck in self.env.pucks.items():
            self._puck_bodies[name] = self.model.body(puck.root_body).id
            self._puck_qpos[name] = self.model.jnt_qposadr[self.model.joint(puck.joints[0]).id]
        self._landmark_mocap = {o: self.model.body(o).mocapid[0] for o in self.landmark_names}
        # The hand body that carries the gripper, and every collision geom on it or below it.
        gripper_base = self.model.body(gripper.root_body).id
        self._hand_geoms = collision_geoms_below(self.model, int(self.model.body_parentid[gripper_base]))
        set_hand_friction(self.model, self._hand_geoms)
        # Site orientation that puts the gripper base at GRIPPER_BASE_AXES.
        site_in_base = self.data.xmat[gripper_base].reshape(3, 3).T @ self.data.site_xmat[self._grip_site].reshape(3, 3)
        self.hand_orientation = GRIPPER_BASE_AXES @ site_in_base
        self._ik_data = mujoco.MjData(self.model)
        self._rest_qpos, self.hand_height = self._calibrate()
        self._action = np.zeros(self.robot.action_dim)
        self._action[2] = self.hand_height
        self._action[3] = GRIPPER_CLOSE
        scene_option = mujoco.MjvOption()
        scene_option.geomgroup[:] = 0
        scene_option.geomgroup[1] = 1
        scene_option.sitegroup[:] = 0
        self._open_renderers(scene_option)

    # -- construction helpers ---------------------------------------------------------------
    def _closed_gripper(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """robosuite's closed-gripper state: the ramped gripper action after a sustained "close"
        command, and the finger joints where its position targets leave them (the targets lie
        beyond the joint limits, so the fingers close onto the limits)."""
        self.gripper.current_action = np.zeros(len(self._gripper_actuators))
        for _ in range(int(np.ceil(2.0 / self.gripper.speed))):  # the action ramps by `speed` per step
            action = self.gripper.format_action(np.array([GRIPPER_CLOSE]))
        closed_action = np.array(action, dtype=np.float64)
        self._gripper_controller.set_goal(closed_action)
        targets = np.clip(self._gripper_controller.run_controller(), self._gripper_low, self._gripper_high)
        qpos_adr, closed = [], []
        for actuator, target in zip(self._gripper_actuators, targets):
            joint = self.model.actuator_trnid[actuator, 0]
            qpos_adr.append(self.model.jnt_qposadr[joint])
            closed.append(np.clip(target, *self.model.jnt_range[joint]))
        return closed_action, np.array(qpos_adr), np.array(closed)

    def _lowest_hand_point(self, data) -> float:
        return lowest_point(self.model, data, self._hand_geoms)

    def _solve_ik(self, target_pos, start_qpos) -> np.ndarray:
        """Arm joint angles that put the grip site at ``target_pos`` with ``hand_orientation``.

        Damped least squares on position and orientation from ``start_qpos``, with the arm's
        redundancy pulled toward the rest posture; deterministic in its inputs.
        """
        data = self._ik_data
        mujoco.mj_resetData(self.model, data)
        data.qpos[self._arm_qpos] = start_qpos
        data.qpos[self._finger_qpos] = self._finger_closed
        rest = getattr(self, "_rest_qpos", start_qpos)
        jacp = np.zeros((3, self.model.nv))
        jacr = np.zeros((3, self.model.nv))
        target_pos = np.asarray(target_pos, dtype=np.float64)
        for _ in range(IK_ITERATIONS):
            mujoco.mj_kinematics(self.model, data)
            mujoco.mj_comPos(self.model, data)
            pos_error = target_pos - data.site_xpos[self._grip_site]
            current = data.site_xmat[self._grip_site].reshape(3, 3)
            rot_error = 0.5 * (np.cross(current[:, 0], self.hand_orientation[:, 0])
                               + np.cross(current[:, 1], self.hand_orientation[:, 1])
                               + np.cross(current[:, 2], self.hand_orientation[:, 2]))
            error = np.concatenate([pos_error, rot_error])
            if float(error @ error) < IK_TOLERANCE**2:
                break
            mujoco.mj_jacSite(self.model, data, jacp, jacr, self._grip_site)
            jac = np.vstack([jacp[:, self._arm_dofs], jacr[:, self._arm_dofs]])
            jjt = jac @ jac.T + IK_DAMPING * np.eye(6)
            step = jac.T @ np.linalg.solve(jjt, error)
            nullspace = np.eye(len(self._arm_dofs)) - np.linalg.pinv(jac) @ jac  # exact: no leak into the task
            q = data.qpos[self._arm_qpos]
            data.qpos[self._arm_qpos] = q + step + IK_NULLSPACE_GAIN * nullspace @ (rest - q)
        else:
            raise RuntimeError(f"robosuite backend: IK did not reach {target_pos.tolist()} "
                               f"(residual {np.linalg.norm(error):.2e})")
        return data.qpos[self._arm_qpos].copy()

    def _calibrate(self) -> tuple[np.ndarray, float]:
        """Rest posture (hand over the workspace centre at the hand height) and the hand height:
        the grip-site z that puts the closed gripper's lowest point HAND_CLEARANCE above the table."""
        ws = spec.HAND_WORKSPACE
        centre = np.array([(ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2])
        start = np.array(self.robot.init_qpos, dtype=np.float64)
        z = 0.1
        for _ in range(2):  # the gripper is rigid under a fixed orientation: the second pass is exact
            qpos = self._solve_ik([*centre, z], start)
            z += spec.TABLE_TOP_Z + spec.HAND_CLEARANCE - self._lowest_hand_point(self._ik_data)
            start = qpos
        self._rest_qpos = self._solve_ik([*centre, z], start)
        # Nullspace torques of the OSC pull toward this posture from now on.
        self.data.qpos[self._arm_qpos] = self._rest_qpos
        self.data.qpos[self._finger_qpos] = self._finger_closed
        mujoco.mj_forward(self.model, self.data)
        self.arm_controller.update_initial_joints(self._rest_qpos)
        self.arm_controller.set_goal_update_mode("desired")
        return self._rest_qpos, float(z)

    # -- BackendBase hooks -------------------------------------------------------------------
    def _place(self, layout: Layout) -> None:
        hand = np.array([*layout.hand, self.hand_height])
        arm_qpos = self._solve_ik(hand, self._rest_qpos)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._arm_qpos] = arm_qpos
        self.data.qpos[self._finger_qpos] = self._finger_closed
        place_objects(self.data, layout, self._puck_qpos, self._landmark_mocap)
        mujoco.mj_forward(self.model, self.data)
        # Controller state: goals at the layout, the orientation goal fixed, the gripper closed.
        self.arm_controller.update(force=True)
        self.arm_controller.goal_pos = hand.copy()
        self.arm_controller.goal_ori = self.hand_orientation.copy()
        self.gripper.current_action = self._gripper_closed_action.copy()
        self.env.timestep = 0
        self.env.cur_time = 0.0

    def _step(self, hand_target_xy) -> None:
        """robosuite's control loop (``Robot.control`` between ``mj_step1`` and ``mj_step2``), with
        the work that cannot change within a step done once per step: the goals (robosuite's
        composite ``set_goal``), the controller origin (the base is fixed) and the gripper command
        (a constant position target while the goal holds). The OSC torques are computed every
        substep. Bit-identical to calling ``Robot.control`` each substep (tested)."""
        self._action[0] = hand_target_xy[0]
        self._action[1] = hand_target_xy[1]
        model, data, arm = self.model, self.data, self.arm_controller
        composite = self.robot.composite_controller
        mujoco.mj_step1(model, data)
        composite.update_state()
        composite.set_goal(self._action)
        gripper_ctrl = np.clip(self._gripper_controller.run_controller(), self._gripper_low, self._gripper_high)
        for i in range(SUBSTEPS):
            if i:
                mujoco.mj_step1(model, data)
            data.ctrl[self._arm_actuators] = np.clip(arm.run_controller(), self._arm_low, self._arm_high)
            data.ctrl[self._gripper_actuators] = gripper_ctrl
            mujoco.mj_step2(model, data)

    def _hand_point(self) -> np.ndarray:
        return self.data.site_xpos[self._grip_site]

    def describe(self) -> dict:
        c = self.arm_controller
        return {
            "engine": "robosuite",
            "version": robosuite.__version__,
            "mujoco_version": mujoco.__version__,
            "robot": f"robosuite {ROBOT} ({type(self.robot.robot_model).__name__}), gripper "
                     f"{type(self.gripper).__name__}, mount {type(self.robot.robot_model.base).__name__}",
            "arm_base": {"pos": ARM_BASE_POS.tolist(), "yaw": ARM_BASE_YAW},
            "dt": TIMESTEP,
            "substeps": SUBSTEPS,
            "step_seconds": TIMESTEP * SUBSTEPS,
            "control_freq": CONTROL_FREQ,
            "solver": ["PGS", "CG", "Newton"][int(self.model.opt.solver)],
            "iterations": int(self.model.opt.iterations),
            "cone": ["pyramidal", "elliptic"][int(self.model.opt.cone)],
            "impratio": float(self.model.opt.impratio),
            "multiccd": bool(self.model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_MULTICCD)),
            "controller": {
                "composite": "BASIC",
                "arm": c.name,
                "input_type": c.input_type,
                "input_ref_frame": c.input_ref_frame,
                "goal_update_mode": c._goal_update_mode,
                "kp": c.kp.tolist(),
                "kd": c.kd.tolist(),
                "damping_ratio": OSC_DAMPING_RATIO,
                "gripper": "GRIP, closed",
            },
            "hand_height": self.hand_height,
            "hand_point": "grip site (gripper centre between the fingertips)",
            **describe_max_rule_frictions("gripper"),
            "render": {"shadowsize": int(self.model.vis.quality.shadowsize),
                       "offsamples": int(self.model.vis.quality.offsamples),
                       "shadows": False, "reflections": False, "geom_groups": [1],
                       "gl": os.environ.get("MUJOCO_GL"),
                       "meshes": {
                           "arm": f"Sawyer STL meshes of links l2-l6 from robosuite's bullet_data "
                                  f"({sawyer_stl_dir()}), one geom per link, rgba {list(ARM_RGBA)}; "
                                  "l2-l5 byte-identical to metaworld's",
                           "gripper": "robosuite's RethinkGripper meshes decimated on a "
                                      f"{GRIPPER_MESH_CELL * 1e3:g} mm grid",
                           "not_drawn": "pedestal, arm base, l0, l1, head (never in view); robosuite's arm OBJ parts",
                           "why": "llvmpipe pays ~60 ns per triangle: 190k triangles drawn, ~11 ms per 48x48 "
                                  "frame, down to 29k, ~2 ms (docs/engines/robosuite.md, Rendering)",
                       },
                       "triangles_drawn": self._drawn_triangles()},
        }

    def _drawn_triangles(self) -> int:
        """Triangles of the mesh geoms in the drawn group (1)."""
        m = self.model
        return int(sum(m.mesh_facenum[m.geom_dataid[g]] for g in range(m.ngeom)
                       if m.geom_group[g] == 1 and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH))

    def _release(self) -> None:
        if hasattr(self, "_renderers"):
            self._renderers.close()
        self.env.close()
        self._ik_data = None
