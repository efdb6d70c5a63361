"""What both MuJoCo-based backends share (ours on metaworld's Sawyer, and robosuite's), each
number once: the base class that reads their state and draws their picture, the friction rule
that realises the spec's pairs under MuJoCo's max-of-pair combination, the table's thickness,
the spec-camera renderers with the fast settings, the hand's collision geometry, and the mesh
decimation (also used by PyBullet, which draws MuJoCo's meshes). docs/engines/mujoco.md says
what was measured.
"""

from __future__ import annotations

import atexit
import os
import weakref

import mujoco  # MUJOCO_GL is set: importing this module ran backends/__init__.py first
import numpy as np

from backends.base import BackendBase, BackendUnavailable, require_render_size
from tasks import spec

#: Half thickness (m) of the table box, whose top is spec.TABLE_TOP_Z, on every engine.
TABLE_HALF_THICKNESS = 0.02


def max_rule_frictions() -> dict[str, float]:
    """Per-geom sliding friction whose pairwise MAXIMA (MuJoCo's rule for a geom pair) are the
    spec's effective values: table = PUCK_TABLE_FRICTION, every hand collision geom =
    HAND_PUCK_FRICTION, pucks = the min of the two, so max(puck, table) and max(puck, hand) are
    exactly the spec's pairs (PyBullet multiplies instead: bullet_frictions there)."""
    return {
        "table": spec.PUCK_TABLE_FRICTION,
        "puck": min(spec.PUCK_TABLE_FRICTION, spec.HAND_PUCK_FRICTION),
        "hand": spec.HAND_PUCK_FRICTION,
    }


def describe_max_rule_frictions(hand_key: str = "hand") -> dict:
    """The friction entries of a MuJoCo-family backend's ``describe()``."""
    f = max_rule_frictions()
    return {
        "friction_rule": "max of the pair",
        "friction": {
            "table": f["table"],
            "puck": f["puck"],
            hand_key: f["hand"],
            "effective_puck_table": max(f["puck"], f["table"]),
            "effective_hand_puck": max(f["puck"], f["hand"]),
        },
    }


def set_hand_friction(model, hand_geoms) -> None:
    """Give every hand collision geom the hand's share of the max-of-pair rule."""
    hand = max_rule_frictions()["hand"]
    for g in hand_geoms:
        model.geom_friction[g, 0] = hand


def decimate(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: snap vertices to a grid of ``cell``, merge each cell's vertices into
    their mean, drop the triangles that collapse and the duplicates (keeping first copies in order)."""
    keys = np.floor(vertices / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse).astype(np.float64)
    merged = np.stack([np.bincount(inverse, weights=vertices[:, k]) for k in range(3)], axis=1) / counts[:, None]
    snapped = inverse[faces]
    keep = (snapped[:, 0] != snapped[:, 1]) & (snapped[:, 1] != snapped[:, 2]) & (snapped[:, 0] != snapped[:, 2])
    snapped = snapped[keep]
    _, first = np.unique(np.sort(snapped, axis=1), axis=0, return_index=True)
    return merged, snapped[np.sort(first)]


def collision_geoms_below(model, root: int) -> list[int]:
    """Ids of the geoms that collide, on body ``root`` or any body below it."""
    geoms = []
    for g in range(model.ngeom):
        body = model.geom_bodyid[g]
        while body not in (root, 0):
            body = model.body_parentid[body]
        if body == root and (model.geom_contype[g] or model.geom_conaffinity[g]):
            geoms.append(g)
    return geoms


def lowest_point(model, data, geoms) -> float:
    """Lowest z over ``geoms`` (boxes exactly, other shapes by their bounding box)."""
    lowest = np.inf
    for g in geoms:
        center = data.geom_xpos[g]
        rot = data.geom_xmat[g].reshape(3, 3)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            extent = np.abs(rot[2]) @ model.geom_size[g]
        else:
            aabb = model.geom_aabb[g]  # local centre (3) then half sizes (3)
            center = center + rot @ aabb[:3]
            extent = np.abs(rot[2]) @ aabb[3:]
        lowest = min(lowest, center[2] - extent)
    return float(lowest)


def place_objects(data, layout, puck_qpos: dict[str, int], landmark_mocap: dict[str, int]) -> None:
    """Put each puck upright and at rest on the table, and each landmark flat on it, at the
    layout's positions (free-joint qpos addresses and mocap ids by object name)."""
    for puck, adr in puck_qpos.items():
        x, y = layout.position(puck)
        data.qpos[adr : adr + 7] = [x, y, spec.puck_rest_height(), 1.0, 0.0, 0.0, 0.0]
    for obj, mocap in landmark_mocap.items():
        x, y = layout.position(obj)
        data.mocap_pos[mocap] = [x, y, spec.TABLE_TOP_Z + spec.LANDMARK_THICKNESS / 2]


#: Renderers still open, closed before interpreter teardown: a GL context freed after EGL's
#: own teardown raises noisy EGLErrors from mujoco.Renderer.__del__. The hook is registered
#: after the first renderer exists, so (atexit being last-in first-out) it runs before the
#: exit hook that mujoco's GL module registers when it is first imported.
_OPEN: "weakref.WeakSet[SpecCameraRenderers]" = weakref.WeakSet()
_exit_hook_registered = False


def _close_all() -> None:
    for renderers in list(_OPEN):
        renderers.close()


class SpecCameraRenderers:
    """``mujoco.Renderer``s of one model, one per image size, each created once, drawing the
    model camera ``camera`` with shadows and reflections off. The model itself must carry
    ``shadowsize=0`` and ``offsamples=0`` before the first renderer exists (docs/engines/mujoco.md:
    70-85 ms per 48x48 frame with metaworld's defaults, 4-6 ms without)."""

    def __init__(self, model, camera: str, scene_option=None):
        self.model, self.camera = model, camera
        self.scene_option = scene_option if scene_option is not None else mujoco.MjvOption()
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        _OPEN.add(self)

    def get(self, width: int, height: int) -> "mujoco.Renderer":
        global _exit_hook_registered
        key = (width, height)
        if key not in self._renderers:
            # The offscreen buffer must hold the largest image asked for.
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
            try:
                renderer = mujoco.Renderer(self.model, height=height, width=width)
            except Exception as exc:  # GL missing or misconfigured
                from mujoco import gl_context

                chosen = getattr(gl_context, "_MUJOCO_GL", None) or os.environ.get("MUJOCO_GL", "glfw")
                raise BackendUnavailable(
                    f"MuJoCo cannot render with its {chosen!r} GL backend (chosen from MUJOCO_GL when mujoco was "
                    f"first imported) ({exc}); headless machines need EGL (MUJOCO_GL=egl) or OSMesa "
                    "(MUJOCO_GL=osmesa, Debian package libosmesa6, PYOPENGL_PLATFORM=osmesa); or build the env "
                    "with include_image=False"
                ) from exc
            if not _exit_hook_registered:
                atexit.register(_close_all)
                _exit_hook_registered = True
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._renderers[key] = renderer
        return self._renderers[key]

    def render(self, data, width: int | None = None, height: int | None = None) -> np.ndarray:
        renderer = self.get(*require_render_size(width, height))
        renderer.update_scene(data, camera=self.camera, scene_option=self.scene_option)
        return renderer.render()

    @property
    def sizes(self) -> list[tuple[int, int]]:
        return list(self._renderers)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


class MujocoFamilyBackend(BackendBase):
    """A backend whose engine is MuJoCo underneath: the state and the picture come from its
    ``MjData`` the same way. Its build sets ``model``, ``data``, ``_puck_bodies`` (puck name ->
    body id), ``_landmark_mocap`` (landmark name -> mocap id) and calls :meth:`_open_renderers`."""

    def _open_renderers(self, scene_option=None) -> None:
        self._renderers = SpecCameraRenderers(self.model, "spec_camera", scene_option)
        if self.render_enabled:
            self._renderers.get(spec.CAMERA.width, spec.CAMERA.height)  # create once, up front

    def _puck_pose(self, puck: str):
        body = self._puck_bodies[puck]
        return self.data.xpos[body], self.data.xmat[body, 8]

    def _landmark_xy(self, landmark: str) -> np.ndarray:
        return self.data.mocap_pos[self._landmark_mocap[landmark], :2]

    def _draw(self, width: int, height: int) -> np.ndarray:
        return self._renderers.render(self.data, width, height)
