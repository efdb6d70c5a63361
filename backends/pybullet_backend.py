"""PyBullet backend: robosuite's Sawyer URDF, metaworld's closed gripper, the spec's pucks and camera.

- Scene: robosuite's ``sawyer_arm.urdf`` (7 revolute joints) plus one fixed ``hand`` link
  carrying the closed gripper's four finger boxes, read at run time from the MuJoCo reference
  scene (``sawyer_reference``) with the arm's rest pose, the hand orientation and the meshes.
- Physics: dt 1/240 s x 24 substeps, 50 solver iterations, deterministic overlapping pairs,
  no sleeping. Bullet MULTIPLIES a pair's frictions (MuJoCo takes the max): ``bullet_frictions``
  chooses per-body values whose products are the spec's pairs.
- Control: two-pass IK -> a critically damped joint reference -> position motors.
- Reset: restoreState of a clean snapshot plus one collision pass (drops Bullet's cached
  contact manifolds), so a layout's trajectory does not depend on history.
- Rendering: TinyRenderer in one shared physics-free RenderWorld, drawing MuJoCo's meshes
  decimated, with a half-pixel shift: centroids within 0.65 px of MuJoCo's.

docs/engines/pybullet.md has every setting, what was measured and why, and the engine facts
(PyBullet 3.2.7) this module relies on.
"""

from __future__ import annotations

import functools
import os
import tempfile
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import pybullet
except ImportError as exc:  # pragma: no cover - pybullet is a dependency
    from backends.base import BackendUnavailable

    raise BackendUnavailable(f"the PyBullet backend needs the 'pybullet' package ({exc})") from exc

from backends.base import BackendBase, BackendUnavailable
from backends.mujoco_tools import TABLE_HALF_THICKNESS, decimate
from tasks import spec
from tasks.layout import Layout

TIMESTEP = 1.0 / 240.0
SUBSTEPS = int(round(spec.STEP_SECONDS / TIMESTEP))
SOLVER_ITERATIONS = 50
GRAVITY = 9.81
#: Fraction of the joint error a position motor closes per substep (Bullet's positionGain);
#: the motors also get the reference's velocity, so they follow it closely.
MOTOR_GAIN = 0.5
#: The joint reference the motors follow moves to each step's IK solution as a critically
#: damped second-order system with this time constant (s): the hand's velocity profile then
#: matches the MuJoCo weld's (solref 0.02, damping ratio 1) instead of jumping.
REFERENCE_TIME_CONSTANT = 0.02
#: Multiple of the URDF's joint effort limits given to the position motors.
MOTOR_FORCE_SCALE = 1.0
#: IK is refined until the hand is this close to its target (m).
IK_TOLERANCE = 1e-6
IK_NULL_SPACE_ITERATIONS = 20
IK_ITERATIONS = 100
#: The clean state parks the pucks this far (m) from everything and raises the hand this much.
PARK_DISTANCE = 10.0
PARK_RISE = 0.25
#: set_layout places the arm kinematically: up to this many IK solves, until within the tolerance (m).
PLACEMENT_SOLVES = 6
PLACEMENT_TOLERANCE = 1e-5
#: Vertex-clustering cell (m) for the visual meshes: finer than a pixel (about 1 cm here).
VISUAL_MESH_CELL = 0.006
ARM_JOINTS = tuple(f"right_j{i}" for i in range(7))
ARM_LINKS = ("right_arm_base_link",) + tuple(f"right_l{i}" for i in range(7))
HAND_LINK = "hand"
#: MuJoCo's finger collision geoms (metaworld xyz_base.xml), the gripper's puck-pushing shape.
FINGER_GEOMS = ("rightclaw_it", "rightpad_geom", "leftclaw_it", "leftpad_geom")
URDF_RELATIVE = Path("models/assets/bullet_data/sawyer_description/urdf/sawyer_arm.urdf")


def robosuite_sawyer_urdf() -> Path:
    """robosuite's shipped Sawyer arm URDF, through the installed package (not imported: that
    would pull in robosuite's numba and mujoco start-up)."""
    import importlib.util

    found = importlib.util.find_spec("robosuite")
    if found is None or not found.submodule_search_locations:
        raise BackendUnavailable(
            "the PyBullet backend takes the Sawyer URDF from the 'robosuite' package, which is not installed"
        )
    path = Path(list(found.submodule_search_locations)[0]) / URDF_RELATIVE
    if not path.is_file():
        raise BackendUnavailable(f"robosuite is installed but has no Sawyer URDF at {path}")
    return path


# -- what is read from the MuJoCo reference scene -----------------------------------------------
@dataclass(frozen=True)
class VisualPart:
    """One drawn geom of the MuJoCo arm, fixed to a Bullet link."""

    link: str
    kind: str  # "mesh", "box" or "cylinder"
    pos: tuple  # in the link frame
    quat: tuple  # (x, y, z, w), in the link frame
    rgba: tuple
    size: tuple = ()  # box half extents, or (radius, half length)
    vertices: np.ndarray | None = None  # mesh, in the geom frame
    faces: np.ndarray | None = None


@dataclass(frozen=True)
class SawyerReference:
    """Everything the Bullet scene takes from metaworld's Sawyer, read from the MuJoCo model."""

    rest_qpos: np.ndarray
    #: hand frame in the right_l6 frame: position and (x, y, z, w) quaternion.
    hand_in_l6: tuple
    #: world orientation (x, y, z, w) MuJoCo holds the hand at.
    hand_orientation: tuple
    #: finger collision boxes: (half extents, position, (x, y, z, w)) in the hand frame.
    finger_boxes: tuple
    #: mass of MuJoCo's hand subtree (fingers and pads).
    hand_mass: float
    visuals: tuple
    mujoco_hand_height: float


def _wxyz_to_xyzw(q) -> tuple:
    return (float(q[1]), float(q[2]), float(q[3]), float(q[0]))


def _relative(mujoco, pos_a, mat_a, pos_b, mat_b) -> tuple[np.ndarray, tuple]:
    """Pose of frame b in frame a (position, (x, y, z, w))."""
    ra = mat_a.reshape(3, 3)
    rb = mat_b.reshape(3, 3)
    rel = ra.T @ rb
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rel.reshape(-1))
    return ra.T @ (pos_b - pos_a), _wxyz_to_xyzw(quat)


@functools.lru_cache(maxsize=1)
def sawyer_reference() -> SawyerReference:
    """Read the arm's rest pose, gripper geometry and drawn meshes from the MuJoCo reference.

    Built once per process (about 0.4 s) with ``render=False``: no GL context is made.
    """
    try:
        # MuJoCo's GL platform (MUJOCO_GL) is already chosen: importing any module of this
        # package runs backends/__init__.py first.
        import mujoco

        from backends.mujoco_backend import MujocoBackend
    except ImportError as exc:
        raise BackendUnavailable(
            f"the PyBullet backend reads metaworld's Sawyer gripper and meshes through MuJoCo ({exc})"
        ) from exc
    reference = MujocoBackend("single", render=False)
    try:
        model, data = reference.model, reference.data
        body_id = {name: model.body(name).id for name in (*ARM_LINKS, HAND_LINK)}
        hand = body_id[HAND_LINK]
        l6 = body_id["right_l6"]
        hand_pos, hand_mat = data.xpos[hand].copy(), data.xmat[hand].copy()
        hand_in_l6 = _relative(mujoco, data.xpos[l6], data.xmat[l6], hand_pos, hand_mat)
        rest = np.array([data.qpos[model.jnt_qposadr[model.joint(j).id]] for j in ARM_JOINTS])

        boxes = []
        for name in FINGER_GEOMS:
            g = model.geom(name).id
            if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
                raise BackendUnavailable(f"metaworld's finger geom {name!r} is no longer a box")
            pos, quat = _relative(mujoco, hand_pos, hand_mat, data.geom_xpos[g], data.geom_xmat[g])
            boxes.append((tuple(float(v) for v in model.geom_size[g]), tuple(pos), quat))

        # Drawn geoms of the arm subtree, each fixed to the nearest ancestor that is a Bullet link.
        bullet_link = {body_id[n]: n for n in (*ARM_LINKS, HAND_LINK)}
        root = body_id["right_arm_base_link"]
        visuals = []
        for g in range(model.ngeom):
            body = int(model.geom_bodyid[g])
            chain = body
            while chain not in bullet_link and chain != 0:
                chain = int(model.body_parentid[chain])
            if chain == 0 or model.geom_rgba[g][3] == 0 or model.geom_group[g] > 2:
                continue
            walk = chain
            while walk not in (root, 0):
                walk = int(model.body_parentid[walk])
            if walk != root:
                continue
            link = bullet_link[chain]
            pos, quat = _relative(mujoco, data.xpos[chain], data.xmat[chain], data.geom_xpos[g], data.geom_xmat[g])
            rgba = tuple(float(v) for v in model.geom_rgba[g])
            gtype = model.geom_type[g]
            if gtype == mujoco.mjtGeom.mjGEOM_MESH:
                m = model.geom_dataid[g]
                v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
                f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
                vertices = model.mesh_vert[v0 : v0 + nv].astype(np.float64)
                faces = model.mesh_face[f0 : f0 + nf].astype(np.int64)
                vertices, faces = decimate(vertices, faces, VISUAL_MESH_CELL)
                visuals.append(VisualPart(link, "mesh", tuple(pos), quat, rgba, vertices=vertices, faces=faces))
            elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
                size = tuple(float(v) for v in model.geom_size[g])
                visuals.append(VisualPart(link, "box", tuple(pos), quat, rgba, size=size))
            elif gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
                size = tuple(float(v) for v in model.geom_size[g][:2])
                visuals.append(VisualPart(link, "cylinder", tuple(pos), quat, rgba, size=size))
        return SawyerReference(
            rest_qpos=rest,
            hand_in_l6=(tuple(float(v) for v in hand_in_l6[0]), hand_in_l6[1]),
            hand_orientation=_wxyz_to_xyzw(data.xquat[hand]),
            finger_boxes=tuple(boxes),
            hand_mass=float(model.body_subtreemass[hand]),
            visuals=tuple(visuals),
            mujoco_hand_height=float(reference.hand_height),
        )
    finally:
        reference.close()


def _box_inertia(mass: float, half) -> tuple:
    x, y, z = (2 * h for h in half)
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def _rpy(quat_xyzw) -> str:
    return " ".join(f"{v:.12g}" for v in pybullet.getEulerFromQuaternion(quat_xyzw))


def sawyer_urdf_text(reference: SawyerReference) -> str:
    """robosuite's Sawyer URDF without its collada visuals, plus the fixed ``hand`` link with
    the closed gripper's finger boxes."""
    tree = ET.parse(robosuite_sawyer_urdf())
    robot = tree.getroot()
    for link in robot.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    hand = ET.SubElement(robot, "link", name=HAND_LINK)
    inertial = ET.SubElement(hand, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{reference.hand_mass:.9g}")
    ixx, iyy, izz = _box_inertia(reference.hand_mass, (0.015, 0.02, 0.045))
    ET.SubElement(inertial, "inertia", ixx=f"{ixx:.9g}", iyy=f"{iyy:.9g}", izz=f"{izz:.9g}", ixy="0", ixz="0", iyz="0")
    for half, pos, quat in reference.finger_boxes:
        collision = ET.SubElement(hand, "collision")
        ET.SubElement(collision, "origin", xyz=" ".join(f"{v:.12g}" for v in pos), rpy=_rpy(quat))
        geometry = ET.SubElement(collision, "geometry")
        ET.SubElement(geometry, "box", size=" ".join(f"{2 * v:.12g}" for v in half))
    joint = ET.SubElement(robot, "joint", name="hand_fixed", type="fixed")
    pos, quat = reference.hand_in_l6
    ET.SubElement(joint, "origin", xyz=" ".join(f"{v:.12g}" for v in pos), rpy=_rpy(quat))
    ET.SubElement(joint, "parent", link="right_l6")
    ET.SubElement(joint, "child", link=HAND_LINK)
    return ET.tostring(robot, encoding="unicode")


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("pybullet")
    except Exception:  # pragma: no cover - metadata missing
        return "unknown"


def bullet_frictions() -> dict[str, float]:
    """Per-body lateral friction whose pairwise PRODUCTS are the spec's effective values."""
    puck = float(np.sqrt(min(spec.PUCK_TABLE_FRICTION, spec.HAND_PUCK_FRICTION)))
    return {"puck": puck, "table": spec.PUCK_TABLE_FRICTION / puck, "hand": spec.HAND_PUCK_FRICTION / puck}


def spec_projection_matrix(width: int, height: int) -> list[float]:
    """The spec camera's projection (computeProjectionMatrixFOV), moved by half a pixel.

    TinyRenderer samples a pixel at its corner, not its centre: unshifted, every object lands
    half a pixel right of and above where the spec's pinhole (``spec.project_to_pixels``,
    pixel centres at +0.5) and MuJoCo put it. The shift is applied in normalised device
    coordinates, so it is exact at every image size.
    """
    c = spec.CAMERA
    flat = pybullet.computeProjectionMatrixFOV(c.fovy_degrees, width / height, c.near, c.far)
    matrix = np.array(flat, dtype=np.float64).reshape(4, 4).T  # OpenGL column-major -> rows
    matrix[0] += PIXEL_SHIFT[0] * (2.0 / width) * matrix[3]
    matrix[1] += PIXEL_SHIFT[1] * (2.0 / height) * matrix[3]
    return matrix.T.reshape(-1).tolist()


class _Client:
    """pybullet functions bound to one physics client (several backends may share a process)."""

    def __init__(self, client_id: int):
        self.id = client_id

    def __getattr__(self, name):
        function = functools.partial(getattr(pybullet, name), physicsClientId=self.id)
        setattr(self, name, function)
        return function


class RenderWorld:
    """A physics-free PyBullet world that only draws: the table, both pucks, the landmark and
    the arm's MuJoCo meshes, posed from a backend's state before each picture.

    One per process, shared by every backend: PyBullet does not give back the memory of
    visual shapes made from vertex arrays when a client disconnects (about 23 MB per backend
    built with its own copies), so a benchmark that makes and closes environments would grow
    without bound. Drawing is synchronous and guarded by a lock, so backends in several
    threads can share it; a forked child builds its own.
    """

    def __init__(self):
        client = pybullet.connect(pybullet.DIRECT)
        if client < 0:
            raise BackendUnavailable("pybullet.connect(DIRECT) failed for the renderer")
        self._p = _Client(client)
        self.pid = os.getpid()
        self.lock = threading.Lock()
        self.reference = sawyer_reference()
        p = self._p
        hx, hy = spec.TABLE_HALF_SIZE_XY
        cx, cy = spec.TABLE_CENTER_XY
        table = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=(hx, hy, TABLE_HALF_THICKNESS),
                                    rgbaColor=(*spec.TABLE_RGB, 1.0))
        p.createMultiBody(0.0, -1, table, basePosition=(cx, cy, spec.TABLE_TOP_Z - TABLE_HALF_THICKNESS))
        self._objects = {}
        for puck in spec.PUCKS:
            shape = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=spec.PUCK_RADIUS, length=spec.PUCK_HEIGHT,
                                        rgbaColor=(*spec.COLORS[puck], 1.0))
            self._objects[puck] = p.createMultiBody(0.0, -1, shape, basePosition=HIDDEN)
        s = spec.LANDMARK_HALF_SIZE
        shape = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=(s, s, spec.LANDMARK_THICKNESS / 2),
                                    rgbaColor=(*spec.COLORS["landmark"], 1.0))
        self._objects["landmark"] = p.createMultiBody(0.0, -1, shape, basePosition=HIDDEN)
        self._parts = []
        for part in self.reference.visuals:
            if part.kind == "mesh":
                tri = part.vertices[part.faces]  # (n, 3, 3): flat shaded, one normal per face
                normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
                shape = p.createVisualShape(
                    pybullet.GEOM_MESH, vertices=tri.reshape(-1, 3).tolist(), indices=list(range(tri.shape[0] * 3)),
                    normals=np.repeat(normals, 3, axis=0).tolist(), rgbaColor=part.rgba,
                )
            elif part.kind == "box":
                shape = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=part.size, rgbaColor=part.rgba)
            else:
                shape = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=part.size[0], length=2 * part.size[1],
                                            rgbaColor=part.rgba)
            if shape < 0:
                raise BackendUnavailable(f"PyBullet could not create the {part.kind} visual of {part.link}")
            self._parts.append((p.createMultiBody(0.0, -1, shape, basePosition=HIDDEN), part))
        self._view = pybullet.computeViewMatrix(spec.CAMERA.eye, spec.CAMERA.target, spec.CAMERA.up)
        self._projections: dict[tuple[int, int], list] = {}

    def draw(self, poses: dict, width: int, height: int) -> np.ndarray:
        with self.lock:
            p = self._p
            for body, part in self._parts:
                frame_pos, frame_quat = poses["links"][part.link]
                pose = pybullet.multiplyTransforms(frame_pos, frame_quat, part.pos, part.quat)
                p.resetBasePositionAndOrientation(body, *pose)
            for name, body in self._objects.items():
                pos, quat = poses["objects"].get(name, (HIDDEN, (0.0, 0.0, 0.0, 1.0)))
                p.resetBasePositionAndOrientation(body, pos, quat)
            return self.camera_image(width, height)

    def camera_image(self, width: int, height: int) -> np.ndarray:
        """The spec camera's picture of the world as last posed (the raw render call)."""
        p = self._p
        key = (width, height)
        if key not in self._projections:
            self._projections[key] = spec_projection_matrix(width, height)
        try:
            _, _, rgba, _, _ = p.getCameraImage(
                width, height, self._view, self._projections[key],
                renderer=pybullet.ER_TINY_RENDERER, flags=pybullet.ER_NO_SEGMENTATION_MASK,
                shadow=0, lightDirection=LIGHT_DIRECTION, lightColor=(1.0, 1.0, 1.0),
                lightAmbientCoeff=LIGHT_AMBIENT, lightDiffuseCoeff=LIGHT_DIFFUSE, lightSpecularCoeff=0.0,
            )
        except pybullet.error as exc:
            raise BackendUnavailable(f"PyBullet's TinyRenderer failed ({exc})") from exc
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()


_RENDER_WORLD: RenderWorld | None = None
_RENDER_WORLD_LOCK = threading.Lock()


def render_world() -> RenderWorld:
    """This process's RenderWorld, built on first use."""
    global _RENDER_WORLD
    with _RENDER_WORLD_LOCK:
        if _RENDER_WORLD is None or _RENDER_WORLD.pid != os.getpid():
            _RENDER_WORLD = RenderWorld()
        return _RENDER_WORLD


class PybulletBackend(BackendBase):
    """The task's scene in PyBullet (docs/engines/pybullet.md: every setting and why)."""

    name = "pybullet"

    def __init__(self, task: str, render: bool = True):
        super().__init__(task, render)
        self.reference = sawyer_reference()
        client = pybullet.connect(pybullet.DIRECT)
        if client < 0:
            raise BackendUnavailable("pybullet.connect(DIRECT) failed")
        self._p = _Client(client)
        p = self._p
        p.resetSimulation()
        p.setGravity(0.0, 0.0, -GRAVITY)
        p.setPhysicsEngineParameter(
            fixedTimeStep=TIMESTEP,
            numSubSteps=0,
            numSolverIterations=SOLVER_ITERATIONS,
            deterministicOverlappingPairs=1,
        )
        self.friction = bullet_frictions()
        self._build_table()
        self._build_arm()
        self._pucks = {puck: self._build_puck(puck) for puck in self.definition.pucks}
        #: The landmark has no body here (it does not collide): only a place, drawn by RenderWorld.
        self._landmarks = {o: (0.0, 0.6) for o in self.landmark_names}
        self.hand_height = self._hand_height()
        if self.render_enabled:
            render_world()  # built once per process, up front
        # The clean world every reset starts from: nothing touches anything (see set_layout).
        self._reset_joint_targets(self.reference.rest_qpos)
        self._parked_q = self._ik([*self._hand_pose()[0][:2], self.hand_height + PARK_RISE])
        self._reset_joint_targets(self._parked_q)
        for k, body in enumerate(self._pucks.values()):
            parked = (PARK_DISTANCE * (k + 1), PARK_DISTANCE, PARK_DISTANCE)
            p.resetBasePositionAndOrientation(body, parked, (0.0, 0.0, 0.0, 1.0))
        p.performCollisionDetection()
        self._clean_state = p.saveState()

    # -- construction -------------------------------------------------------------------------
    def _no_sleep(self, body: int, link: int = -1) -> None:
        self._p.changeDynamics(body, link, activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)

    def _build_table(self) -> None:
        p = self._p
        hx, hy = spec.TABLE_HALF_SIZE_XY
        half = (hx, hy, TABLE_HALF_THICKNESS)
        shape = p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        cx, cy = spec.TABLE_CENTER_XY
        self._table = p.createMultiBody(0.0, shape, -1, basePosition=(cx, cy, spec.TABLE_TOP_Z - half[2]))
        p.changeDynamics(self._table, -1, lateralFriction=self.friction["table"], rollingFriction=0.0,
                         spinningFriction=0.0, restitution=0.0)

    def _build_arm(self) -> None:
        p = self._p
        text = sawyer_urdf_text(self.reference)
        with tempfile.TemporaryDirectory(prefix="ifig_pybullet_") as folder:
            path = os.path.join(folder, "sawyer_arm_with_hand.urdf")
            with open(path, "w") as handle:
                handle.write(text)
            self._arm = p.loadURDF(
                path, basePosition=(0, 0, 0), baseOrientation=(0, 0, 0, 1), useFixedBase=True,
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_IGNORE_VISUAL_SHAPES,
            )
        names = {p.getJointInfo(self._arm, j)[12].decode(): j for j in range(p.getNumJoints(self._arm))}
        self._link_index = {"right_arm_base_link": -1, **names}
        self._joints = [names[f"right_l{i}"] for i in range(7)]  # link i's parent joint is right_j{i}
        self._hand_link = names[HAND_LINK]
        self._drawn_links = sorted({self._link_index[part.link] for part in self.reference.visuals} - {-1})
        info = [p.getJointInfo(self._arm, j) for j in self._joints]
        self._lower = [i[8] for i in info]
        self._upper = [i[9] for i in info]
        self._ranges = [upper - lower for lower, upper in zip(self._lower, self._upper)]
        self._max_force = [MOTOR_FORCE_SCALE * i[10] for i in info]
        self._rest = [float(v) for v in self.reference.rest_qpos]
        self._gains = [MOTOR_GAIN] * len(self._joints)
        self._velocity_gains = [1.0] * len(self._joints)
        for link in range(-1, p.getNumJoints(self._arm)):
            self._no_sleep(self._arm, link)
            # Bullet draws a link without a visual as its collision shapes, in white; the
            # arm's picture is the MuJoCo meshes of _build_visuals, so hide those.
            p.changeVisualShape(self._arm, link, rgbaColor=(1.0, 1.0, 1.0, 0.0))
        p.changeDynamics(self._arm, self._hand_link, lateralFriction=self.friction["hand"], rollingFriction=0.0,
                         spinningFriction=0.0, restitution=0.0)

    def _build_puck(self, puck: str) -> int:
        p = self._p
        shape = p.createCollisionShape(pybullet.GEOM_CYLINDER, radius=spec.PUCK_RADIUS, height=spec.PUCK_HEIGHT)
        body = p.createMultiBody(spec.PUCK_MASS, shape, -1, basePosition=(0, 0.6, spec.puck_rest_height()))
        p.changeDynamics(body, -1, lateralFriction=self.friction["puck"], rollingFriction=0.0, spinningFriction=0.0,
                         restitution=0.0, linearDamping=0.0, angularDamping=0.0)
        self._no_sleep(body)
        return body

    def _hand_height(self) -> float:
        """Hand z that puts the lowest finger-box corner HAND_CLEARANCE above the table."""
        rot = np.array(pybullet.getMatrixFromQuaternion(self.reference.hand_orientation)).reshape(3, 3)
        lowest = np.inf
        for half, pos, quat in self.reference.finger_boxes:
            box_rot = rot @ np.array(pybullet.getMatrixFromQuaternion(quat)).reshape(3, 3)
            lowest = min(lowest, (rot @ np.array(pos))[2] - np.abs(box_rot[2]) @ np.array(half))
        return float(spec.TABLE_TOP_Z + spec.HAND_CLEARANCE - lowest)

    # -- control ------------------------------------------------------------------------------
    def _joint_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self._p.getJointStates(self._arm, self._joints)])

    def _hand_pose(self):
        state = self._p.getLinkState(self._arm, self._hand_link, computeForwardKinematics=True)
        return np.array(state[4]), state[5]

    def _ik(self, target_xyz) -> np.ndarray:
        """Joint angles that put the hand at ``target_xyz`` with the fixed orientation.

        Two passes of Bullet's damped-least-squares IK, each starting from the arm's joint
        state: the null-space variant (pulled toward MuJoCo's rest pose, which keeps the
        redundant elbow where MuJoCo holds it but leaves ~0.1 mm of error), then the plain one
        from that answer, which removes the error with a minimum-norm correction. The arm's
        joint positions and velocities are put back afterwards, bit for bit.
        """
        p = self._p
        saved = p.getJointStates(self._arm, self._joints)
        q = p.calculateInverseKinematics(
            self._arm, self._hand_link, target_xyz, self.reference.hand_orientation,
            lowerLimits=self._lower, upperLimits=self._upper, jointRanges=self._ranges,
            restPoses=self._rest, maxNumIterations=IK_NULL_SPACE_ITERATIONS, residualThreshold=IK_TOLERANCE,
        )
        self._set_joints(q)
        q = p.calculateInverseKinematics(
            self._arm, self._hand_link, target_xyz, self.reference.hand_orientation,
            maxNumIterations=IK_ITERATIONS, residualThreshold=IK_TOLERANCE,
        )
        for joint, (position, velocity, *_ignored) in zip(self._joints, saved):
            p.resetJointState(self._arm, joint, position, velocity)
        return np.array(q)

    def _set_joints(self, q, velocities=None) -> None:
        velocities = [0.0] * len(self._joints) if velocities is None else velocities
        for joint, value, velocity in zip(self._joints, q, velocities):
            self._p.resetJointState(self._arm, joint, float(value), float(velocity))

    def _reset_joint_targets(self, q) -> None:
        """Put the arm at ``q`` at rest and hold it there."""
        self._set_joints(q)
        self._reference_q = np.array(q, dtype=np.float64)
        self._reference_qd = np.zeros(len(self._joints))
        self._drive(self._reference_q, self._reference_qd)

    def _advance_reference(self, goal_q: np.ndarray) -> None:
        """One substep of the critically damped joint reference toward ``goal_q`` (exact
        discretisation of x'' = w^2 (goal - x) - 2 w x', so it cannot overshoot)."""
        w, h = 1.0 / REFERENCE_TIME_CONSTANT, TIMESTEP
        e = self._reference_q - goal_q
        v = self._reference_qd
        decay = np.exp(-w * h)
        self._reference_q = goal_q + (e + (v + w * e) * h) * decay
        self._reference_qd = (v - w * (v + w * e) * h) * decay

    def _drive(self, q, qd) -> None:
        self._p.setJointMotorControlArray(
            self._arm, self._joints, pybullet.POSITION_CONTROL,
            targetPositions=q.tolist(), targetVelocities=qd.tolist(),
            forces=self._max_force, positionGains=self._gains, velocityGains=self._velocity_gains,
        )

    # -- BackendBase hooks ---------------------------------------------------------------------
    def _place(self, layout: Layout) -> None:
        p = self._p
        # restoreState brings back positions, velocities and the solver's state, but Bullet
        # keeps a contact manifold (cached points and their warm-start impulses) for every
        # pair of bodies whose bounding boxes still overlap, and refreshes it rather than
        # rebuilding it: a puck reset to where it rested last episode would start from last
        # episode's contacts. In the clean state the pucks are parked far away and the hand
        # raised, so one collision pass drops every such pair; contacts then build from scratch.
        p.restoreState(self._clean_state)
        p.performCollisionDetection()
        self._set_joints(self.reference.rest_qpos)
        target = np.array([layout.hand[0], layout.hand[1], self.hand_height])
        # From the rest pose a far target takes a few IK solves; each starts where the last ended.
        for _ in range(PLACEMENT_SOLVES):
            self._reset_joint_targets(self._ik(target.tolist()))
            if np.linalg.norm(self._hand_pose()[0] - target) < PLACEMENT_TOLERANCE:
                break
        identity = (0.0, 0.0, 0.0, 1.0)
        for puck, body in self._pucks.items():
            x, y = layout.position(puck)
            p.resetBasePositionAndOrientation(body, (x, y, spec.puck_rest_height()), identity)
            p.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        for name in self._landmarks:
            self._landmarks[name] = tuple(float(v) for v in layout.position(name))

    def _step(self, hand_target_xy) -> None:
        target = [float(hand_target_xy[0]), float(hand_target_xy[1]), self.hand_height]
        goal = self._ik(target)
        for _ in range(SUBSTEPS):
            self._advance_reference(goal)
            self._drive(self._reference_q, self._reference_qd)
            self._p.stepSimulation()

    def _hand_point(self) -> np.ndarray:
        return self._hand_pose()[0]

    def _puck_pose(self, puck: str):
        pos, quat = self._p.getBasePositionAndOrientation(self._pucks[puck])
        return pos, pybullet.getMatrixFromQuaternion(quat)[8]

    def _landmark_xy(self, landmark: str):
        return self._landmarks[landmark]

    def _scene_poses(self) -> dict:
        """World poses of everything drawn: arm links, pucks, landmark."""
        p = self._p
        links = {-1: p.getBasePositionAndOrientation(self._arm)}
        states = p.getLinkStates(self._arm, self._drawn_links, computeForwardKinematics=True)
        for state, link in zip(states, self._drawn_links):
            links[link] = (state[4], state[5])
        objects = {name: p.getBasePositionAndOrientation(body) for name, body in self._pucks.items()}
        for name, (x, y) in self._landmarks.items():
            objects[name] = ((x, y, spec.TABLE_TOP_Z + spec.LANDMARK_THICKNESS / 2), (0.0, 0.0, 0.0, 1.0))
        drawn = {name: links[index] for name, index in self._link_index.items() if index in links}
        return {"links": drawn, "objects": objects}

    def _draw(self, width: int, height: int) -> np.ndarray:
        return render_world().draw(self._scene_poses(), width, height)

    def anchors(self) -> dict:
        """The engine's own calls for the same work, for the speed suite to measure beside ours:
        one IK solve, one motor command and SUBSTEPS stepSimulation calls; one getCameraImage."""
        p = self._p

        def raw_step(hand_target_xy):
            target = [float(hand_target_xy[0]), float(hand_target_xy[1]), self.hand_height]
            q = p.calculateInverseKinematics(self._arm, self._hand_link, target, self.reference.hand_orientation)
            p.setJointMotorControlArray(self._arm, self._joints, pybullet.POSITION_CONTROL, targetPositions=q,
                                        forces=self._max_force)
            for _ in range(SUBSTEPS):
                p.stepSimulation()

        anchors = {"raw_step": raw_step}
        if self.render_enabled:
            world = render_world()
            self.render()  # pose the drawing world once; the raw call then only draws

            def raw_render():
                return world.camera_image(spec.CAMERA.width, spec.CAMERA.height)

            anchors["raw_render"] = raw_render
        return anchors

    def describe(self) -> dict:
        f = self.friction
        return {
            "engine": "pybullet",
            "version": _package_version(),
            "api_version": pybullet.getAPIVersion(),
            "robot": "Rethink Sawyer: robosuite sawyer_arm.urdf + metaworld closed gripper boxes (read from MuJoCo)",
            "urdf": str(robosuite_sawyer_urdf()),
            "dt": TIMESTEP,
            "substeps": SUBSTEPS,
            "step_seconds": TIMESTEP * SUBSTEPS,
            "solver": "sequential impulse (Bullet multibody)",
            "iterations": SOLVER_ITERATIONS,
            "deterministic_overlapping_pairs": True,
            "control": (f"IK (null-space pass toward MuJoCo's rest pose, then plain pass; tolerance {IK_TOLERANCE} m) "
                        f"-> critically damped joint reference (time constant {REFERENCE_TIME_CONSTANT} s) -> "
                        f"POSITION_CONTROL motors (positionGain {MOTOR_GAIN}, velocity feed-forward, "
                        f"force = {MOTOR_FORCE_SCALE} x URDF effort limits)"),
            "hand_height": self.hand_height,
            "friction_rule": "product of the pair",
            "friction": {
                "table": f["table"], "puck": f["puck"], "hand": f["hand"],
                "effective_puck_table": f["puck"] * f["table"],
                "effective_hand_puck": f["puck"] * f["hand"],
                "effective_puck_puck": f["puck"] ** 2,
                "effective_hand_table": f["hand"] * f["table"],
            },
            "render": {"renderer": "ER_TINY_RENDERER", "shadow": False, "light_direction": LIGHT_DIRECTION,
                       "ambient": LIGHT_AMBIENT, "diffuse": LIGHT_DIFFUSE, "specular": 0.0,
                       "visual_mesh_cell": VISUAL_MESH_CELL, "pixel_shift": PIXEL_SHIFT,
                       "arm_meshes": "metaworld STL via the MuJoCo model, decimated", "shared_render_world": True},
        }

    def _release(self) -> None:
        try:
            pybullet.disconnect(physicsClientId=self._p.id)
        except pybullet.error:
            pass


#: (columns, rows) TinyRenderer's picture is moved by, in pixels (see spec_projection_matrix).
PIXEL_SHIFT = (-0.5, -0.5)
#: Where the render world keeps what the current picture does not show (under the table).
HIDDEN = (0.0, 0.0, -10.0)
LIGHT_DIRECTION = (0.0, 0.0, 1.0)
LIGHT_AMBIENT = 0.6
LIGHT_DIFFUSE = 0.6
