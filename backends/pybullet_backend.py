"""PyBullet backend: robosuite's Sawyer URDF, metaworld's closed gripper, the spec's pucks and camera.

Scene
    The arm (7 revolute joints, link inertias and primitive collision shapes) is robosuite's
    shipped ``bullet_data/sawyer_description/urdf/sawyer_arm.urdf``, found through the
    installed ``robosuite`` package. Its base link ``right_arm_base_link`` sits at the world
    origin with identity orientation, exactly where metaworld's scene puts it, and its joint
    origins equal metaworld's body poses, so one joint configuration gives the same link poses
    on both engines (``tests/test_pybullet_backend.py`` checks every link).

    The URDF has no gripper. One fixed link, ``hand``, is appended to ``right_l6``; its frame is
    metaworld's ``hand`` body frame and it carries the closed gripper's four finger boxes
    (``rightclaw_it``, ``rightpad_geom``, ``leftclaw_it``, ``leftpad_geom``, half sizes
    0.045 x 0.003 x 0.015). None of these numbers is typed here: they are read at run time from
    the MuJoCo reference scene (``backends.mujoco_backend``, metaworld's ``xyz_base.xml``)
    after its calibration, i.e. with the fingers where metaworld's position actuators actually
    close them, and expressed in the ``hand`` body frame. The point reported as "hand" is that
    link's frame origin, MuJoCo's ``hand`` body point. Only the fingers collide with pucks: the
    gripper base and rail sit 6-10 cm above the table, far above a 2 cm puck, and are drawn
    but not simulated. The same MuJoCo reading gives the arm's rest configuration (the start
    of every reset and the inverse kinematics' null-space target) and the hand orientation.

    Table (a static box, top at z = 0, extent from the spec), pucks (cylinders, spec radius,
    height, mass and colour) and the landmark (a visual-only black square, no collision, as
    thick as spec.LANDMARK_THICKNESS so the renderer keeps it above the table) come from
    ``tasks.spec``.

Physics
    dt = 1/240 s, 24 substeps per env step (0.1 s), Bullet's sequential-impulse solver with
    50 iterations (PyBullet's default, stated explicitly), gravity 9.81 m/s^2.
    ``deterministicOverlappingPairs=1`` and sleeping disabled on every body (Bullet's
    deactivation is not part of its saved state).

    Friction: Bullet combines a contact pair by the PRODUCT of the two coefficients (MuJoCo
    takes the max). With f = sqrt(min(PUCK_TABLE_FRICTION, HAND_PUCK_FRICTION)) we set
    pucks = f, table = PUCK_TABLE_FRICTION / f and hand = HAND_PUCK_FRICTION / f, so
    puck-table and hand-puck products are exactly the spec values, puck-puck is
    min(PT, HP) = MuJoCo's max(puck, puck), and hand-table is max(PT, HP) as in MuJoCo: all
    four pairs match the MuJoCo backend. Rolling and spinning friction are 0 (MuJoCo condim 3).

Control
    Inverse kinematics + joint position motors. Each step solves Bullet's damped-least-squares
    IK (null-space variant, rest pose = MuJoCo's rest configuration, so the redundant elbow
    stays where MuJoCo keeps it) for the commanded xy at the hand height and the fixed
    "gripper down" orientation, refined until the hand is within IK_TOLERANCE, and hands the
    joint targets to POSITION_CONTROL motors. A Bullet position motor is a velocity
    constraint v = kp (q* - q) / dt solved with the contacts, so it holds the arm against
    gravity without a steady-state error (no gravity compensation needed); kp = MOTOR_GAIN
    closes that fraction of the joint error per substep. A fixed constraint on the hand (the
    analogue of MuJoCo's mocap weld) would leave the redundant elbow and the other joints
    free to swing; motors on every joint track the command and pin the null space.
    The hand height is found once: the z that puts the lowest finger-box corner
    HAND_CLEARANCE above the table, from the boxes themselves.

Reset
    set_layout restores an in-memory snapshot of the freshly built world (``saveState`` /
    ``restoreState``), then places the arm kinematically at the IK solution for the layout's
    hand position (from the rest configuration, so independent of the previous episode) and
    the pucks at rest. Bullet keeps contact manifolds and solver warm-start impulses between
    steps; restoring the snapshot first is what makes the same layout give a bit-identical
    trajectory whatever ran before (tested).

Rendering
    ER_TINY_RENDERER (CPU), through the spec's camera (computeViewMatrix from eye, target, up;
    computeProjectionMatrixFOV from fovy, near, far). The arm's pictures are the meshes and
    colours MuJoCo draws (metaworld's STL meshes, byte-identical to robosuite's base and
    l0-l5, read from the MuJoCo model), held by visual-only bodies that are moved onto their
    Bullet links before each frame; the high-poly collada visuals of the URDF are not loaded.
    Meshes are decimated at build time by vertex clustering (VISUAL_MESH_CELL) to keep a
    48x48 frame at a few ms. Lighting (ambient, diffuse, no specular, no shadow) is chosen so
    the table and the pucks come out in the colours MuJoCo renders.
"""

from __future__ import annotations

import functools
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import pybullet
except ImportError as exc:  # pragma: no cover - pybullet is a dependency
    from backends.base import BackendUnavailable

    raise BackendUnavailable(f"the PyBullet backend needs the 'pybullet' package ({exc})") from exc

from backends.base import BackendUnavailable, PhysicalState, require_render_size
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
#: set_layout places the arm kinematically: up to this many IK solves, until within the tolerance (m).
PLACEMENT_SOLVES = 6
PLACEMENT_TOLERANCE = 1e-5
#: Vertex-clustering cell (m) for the visual meshes: finer than a pixel (about 1 cm here).
VISUAL_MESH_CELL = 0.004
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
        raise BackendUnavailable("the PyBullet backend takes the Sawyer URDF from the 'robosuite' package, which is not installed")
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


def _decimate(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: snap vertices to a grid of ``cell``, merge, drop collapsed triangles."""
    keys = np.floor(vertices / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse).astype(np.float64)
    merged = np.stack([np.bincount(inverse, weights=vertices[:, k]) for k in range(3)], axis=1) / counts[:, None]
    snapped = inverse[faces]
    keep = (snapped[:, 0] != snapped[:, 1]) & (snapped[:, 1] != snapped[:, 2]) & (snapped[:, 0] != snapped[:, 2])
    snapped = snapped[keep]
    _, unique = np.unique(np.sort(snapped, axis=1), axis=0, return_index=True)  # one copy of each triangle
    return merged, snapped[np.sort(unique)]


@functools.lru_cache(maxsize=1)
def sawyer_reference() -> SawyerReference:
    """Read the arm's rest pose, gripper geometry and drawn meshes from the MuJoCo reference.

    Built once per process (about 0.4 s) with ``render=False``: no GL context is made.
    """
    try:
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
                vertices, faces = _decimate(vertices, faces, VISUAL_MESH_CELL)
                visuals.append(VisualPart(link, "mesh", tuple(pos), quat, rgba, vertices=vertices, faces=faces))
            elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
                visuals.append(VisualPart(link, "box", tuple(pos), quat, rgba, size=tuple(float(v) for v in model.geom_size[g])))
            elif gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
                visuals.append(VisualPart(link, "cylinder", tuple(pos), quat, rgba, size=tuple(float(v) for v in model.geom_size[g][:2])))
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


def bullet_frictions() -> dict[str, float]:
    """Per-body lateral friction whose pairwise PRODUCTS are the spec's effective values."""
    puck = float(np.sqrt(min(spec.PUCK_TABLE_FRICTION, spec.HAND_PUCK_FRICTION)))
    return {"puck": puck, "table": spec.PUCK_TABLE_FRICTION / puck, "hand": spec.HAND_PUCK_FRICTION / puck}


class _Client:
    """pybullet functions bound to one physics client (several backends may share a process)."""

    def __init__(self, client_id: int):
        self.id = client_id

    def __getattr__(self, name):
        function = functools.partial(getattr(pybullet, name), physicsClientId=self.id)
        setattr(self, name, function)
        return function


class PybulletBackend:
    """The task's scene in PyBullet (see the module docstring for every setting and why)."""

    name = "pybullet"

    def __init__(self, task: str, render: bool = True):
        self.task = task
        self.definition = spec.get_task(task)
        self._closed = True
        self.reference = sawyer_reference()
        client = pybullet.connect(pybullet.DIRECT)
        if client < 0:
            raise BackendUnavailable("pybullet.connect(DIRECT) failed")
        self._p = _Client(client)
        self._closed = False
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
        self._landmarks = {o: self._build_landmark(o) for o in self.definition.objects if o not in spec.PUCKS}
        self.hand_height = self._hand_height()
        self._render_enabled = bool(render)
        self._visual_bodies: list[tuple[int, int, tuple, tuple]] = []
        if render:
            self._build_visuals()
        self._view = pybullet.computeViewMatrix(spec.CAMERA.eye, spec.CAMERA.target, spec.CAMERA.up)
        self._projections: dict[tuple[int, int], list] = {}
        # The clean world every reset starts from.
        self._reset_joint_targets(self.reference.rest_qpos)
        self._clean_state = p.saveState()

    # -- construction -------------------------------------------------------------------------
    def _no_sleep(self, body: int, link: int = -1) -> None:
        self._p.changeDynamics(body, link, activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)

    def _build_table(self) -> None:
        p = self._p
        hx, hy = spec.TABLE_HALF_SIZE_XY
        half = (hx, hy, 0.02)
        shape = p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        visual = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=(*spec.TABLE_RGB, 1.0))
        cx, cy = spec.TABLE_CENTER_XY
        self._table = p.createMultiBody(0.0, shape, visual, basePosition=(cx, cy, spec.TABLE_TOP_Z - half[2]))
        p.changeDynamics(self._table, -1, lateralFriction=self.friction["table"], rollingFriction=0.0, spinningFriction=0.0, restitution=0.0)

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
        info = [p.getJointInfo(self._arm, j) for j in self._joints]
        self._lower = [i[8] for i in info]
        self._upper = [i[9] for i in info]
        self._ranges = [u - l for l, u in zip(self._lower, self._upper)]
        self._max_force = [MOTOR_FORCE_SCALE * i[10] for i in info]
        self._rest = [float(v) for v in self.reference.rest_qpos]
        self._gains = [MOTOR_GAIN] * len(self._joints)
        self._velocity_gains = [1.0] * len(self._joints)
        for link in range(-1, p.getNumJoints(self._arm)):
            self._no_sleep(self._arm, link)
        p.changeDynamics(self._arm, self._hand_link, lateralFriction=self.friction["hand"], rollingFriction=0.0, spinningFriction=0.0, restitution=0.0)

    def _build_puck(self, puck: str) -> int:
        p = self._p
        shape = p.createCollisionShape(pybullet.GEOM_CYLINDER, radius=spec.PUCK_RADIUS, height=spec.PUCK_HEIGHT)
        visual = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=spec.PUCK_RADIUS, length=spec.PUCK_HEIGHT, rgbaColor=(*spec.COLORS[puck], 1.0))
        body = p.createMultiBody(spec.PUCK_MASS, shape, visual, basePosition=(0, 0.6, spec.puck_rest_height()))
        p.changeDynamics(body, -1, lateralFriction=self.friction["puck"], rollingFriction=0.0, spinningFriction=0.0, restitution=0.0,
                         linearDamping=0.0, angularDamping=0.0)
        self._no_sleep(body)
        return body

    def _build_landmark(self, name: str) -> int:
        p = self._p
        s = spec.LANDMARK_HALF_SIZE
        visual = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=(s, s, spec.LANDMARK_THICKNESS / 2), rgbaColor=(*spec.COLORS[name], 1.0))
        return p.createMultiBody(0.0, -1, visual, basePosition=(0, 0.6, spec.TABLE_TOP_Z + spec.LANDMARK_THICKNESS / 2))

    def _hand_height(self) -> float:
        """Hand z that puts the lowest finger-box corner HAND_CLEARANCE above the table."""
        rot = np.array(pybullet.getMatrixFromQuaternion(self.reference.hand_orientation)).reshape(3, 3)
        lowest = np.inf
        for half, pos, quat in self.reference.finger_boxes:
            box_rot = rot @ np.array(pybullet.getMatrixFromQuaternion(quat)).reshape(3, 3)
            lowest = min(lowest, (rot @ np.array(pos))[2] - np.abs(box_rot[2]) @ np.array(half))
        return float(spec.TABLE_TOP_Z + spec.HAND_CLEARANCE - lowest)

    def _build_visuals(self) -> None:
        p = self._p
        for part in self.reference.visuals:
            if part.kind == "mesh":
                tri = part.vertices[part.faces]  # (n, 3, 3): flat-shaded, one normal per face
                normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
                shape = p.createVisualShape(
                    pybullet.GEOM_MESH,
                    vertices=tri.reshape(-1, 3).tolist(),
                    indices=np.arange(tri.shape[0] * 3).tolist(),
                    normals=np.repeat(normals, 3, axis=0).tolist(),
                    rgbaColor=part.rgba,
                )
            elif part.kind == "box":
                shape = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=part.size, rgbaColor=part.rgba)
            else:
                shape = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=part.size[0], length=2 * part.size[1], rgbaColor=part.rgba)
            if shape < 0:
                raise BackendUnavailable(f"PyBullet could not create the {part.kind} visual of {part.link}")
            body = p.createMultiBody(0.0, -1, shape, basePosition=(0, 0, -5))
            self._visual_bodies.append((body, self._link_index[part.link], part.pos, part.quat))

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

    # -- Backend protocol ---------------------------------------------------------------------
    def set_layout(self, layout: Layout) -> None:
        if layout.task != self.task:
            raise ValueError(f"a {layout.task!r} layout cannot be set on a {self.task!r} backend")
        p = self._p
        p.restoreState(self._clean_state)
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
        for name, body in self._landmarks.items():
            x, y = layout.position(name)
            p.resetBasePositionAndOrientation(body, (x, y, spec.TABLE_TOP_Z + spec.LANDMARK_THICKNESS / 2), identity)

    def step(self, hand_target_xy) -> None:
        target = [float(hand_target_xy[0]), float(hand_target_xy[1]), self.hand_height]
        goal = self._ik(target)
        for _ in range(SUBSTEPS):
            self._advance_reference(goal)
            self._drive(self._reference_q, self._reference_qd)
            self._p.stepSimulation()

    def state(self) -> PhysicalState:
        p = self._p
        hand, _ = self._hand_pose()
        positions = {"hand": hand[:2].copy()}
        heights, tilts = {}, {}
        for puck, body in self._pucks.items():
            pos, quat = p.getBasePositionAndOrientation(body)
            positions[puck] = np.array(pos[:2])
            heights[puck] = float(pos[2])
            axis_z = pybullet.getMatrixFromQuaternion(quat)[8]
            tilts[puck] = float(np.arccos(np.clip(axis_z, -1.0, 1.0)))
        for name, body in self._landmarks.items():
            pos, _ = p.getBasePositionAndOrientation(body)
            positions[name] = np.array(pos[:2])
        return PhysicalState(positions, heights, tilts, float(hand[2]))

    def _sync_visuals(self) -> None:
        p = self._p
        for body, link, pos, quat in self._visual_bodies:
            if link == -1:
                frame_pos, frame_quat = p.getBasePositionAndOrientation(self._arm)
            else:
                state = p.getLinkState(self._arm, link, computeForwardKinematics=True)
                frame_pos, frame_quat = state[4], state[5]
            world_pos, world_quat = pybullet.multiplyTransforms(frame_pos, frame_quat, pos, quat)
            p.resetBasePositionAndOrientation(body, world_pos, world_quat)

    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        if not self._render_enabled:
            raise RuntimeError("this backend was built with render=False")
        width, height = require_render_size(width, height)
        key = (width, height)
        if key not in self._projections:
            c = spec.CAMERA
            self._projections[key] = pybullet.computeProjectionMatrixFOV(c.fovy_degrees, width / height, c.near, c.far)
        self._sync_visuals()
        _, _, rgba, _, _ = self._p.getCameraImage(
            width, height, self._view, self._projections[key],
            renderer=pybullet.ER_TINY_RENDERER, flags=pybullet.ER_NO_SEGMENTATION_MASK,
            shadow=0, lightDirection=LIGHT_DIRECTION, lightColor=(1.0, 1.0, 1.0),
            lightAmbientCoeff=LIGHT_AMBIENT, lightDiffuseCoeff=LIGHT_DIFFUSE, lightSpecularCoeff=0.0,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def describe(self) -> dict:
        f = self.friction
        return {
            "engine": "pybullet",
            "version": pybullet.getAPIVersion(),
            "robot": "Rethink Sawyer: robosuite sawyer_arm.urdf + metaworld closed gripper boxes (read from MuJoCo)",
            "urdf": str(robosuite_sawyer_urdf()),
            "dt": TIMESTEP,
            "substeps": SUBSTEPS,
            "step_seconds": TIMESTEP * SUBSTEPS,
            "solver": "sequential impulse (Bullet multibody)",
            "iterations": SOLVER_ITERATIONS,
            "deterministic_overlapping_pairs": True,
            "control": (f"IK (null space, rest = MuJoCo rest pose, tolerance {IK_TOLERANCE} m) + POSITION_CONTROL motors "
                        f"(positionGain {MOTOR_GAIN}, force = {MOTOR_FORCE_SCALE} x URDF effort limits)"),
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
                       "visual_mesh_cell": VISUAL_MESH_CELL},
        }

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            pybullet.disconnect(physicsClientId=self._p.id)
        except pybullet.error:
            pass

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


LIGHT_DIRECTION = (0.0, 0.0, 1.0)
LIGHT_AMBIENT = 0.6
LIGHT_DIFFUSE = 0.6
