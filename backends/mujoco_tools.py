"""Pieces both MuJoCo-based backends need (ours on metaworld's Sawyer, and robosuite's): the
spec-camera renderers with the fast settings, and the geometry of the hand's collision geoms.

One module so the two backends render and measure the hand the same way.
"""

from __future__ import annotations

import atexit
import os
import weakref

import numpy as np

import backends  # noqa: F401  (MUJOCO_GL=egl unless the user chose)
import mujoco

from backends.base import BackendUnavailable, require_render_size
from tasks import spec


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
    ``shadowsize=0`` and ``offsamples=0`` before the first renderer exists (ENGINE_NOTES:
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
