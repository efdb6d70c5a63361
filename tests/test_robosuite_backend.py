"""robosuite-specific behaviour of backends/robosuite_backend.py, on the real engine.

The cross-engine conformance suite (test_conformance.py) checks what every backend must do;
these tests check the settings this backend chose to get there (docs/engines/robosuite.md says why).
"""

from __future__ import annotations

import backends  # noqa: F401  (sets MUJOCO_GL, so it comes before mujoco)

# isort: split
import mujoco
import numpy as np
import pytest

pytest.importorskip("robosuite")

from backends import robosuite_backend as rb  # noqa: E402
from tasks import spec  # noqa: E402
from tasks.layout import Layout  # noqa: E402

#: Pucks parked on the table outside the hand workspace, for free-space hand tests.
FAR_PUCKS = (("blue", (-0.42, 0.9)), ("green", (0.42, 0.9)))
MULTI_LAYOUT = {"hand": [0.22, 0.42], "blue": [-0.12, 0.62], "green": [0.10, 0.68]}


@pytest.fixture(scope="module")
def backend():
    b = rb.RobosuiteBackend("multi", render=False)
    yield b
    b.close()


def test_friction_pairs_realise_the_spec_under_max_combination(backend):
    m = backend.model
    table = m.geom("table_geom").id
    pucks = [g for g in range(m.ngeom) if m.geom_bodyid[g] in backend._puck_bodies.values() and m.geom_contype[g]]
    assert len(pucks) == 2 and backend._hand_geoms
    for puck in pucks:
        assert max(m.geom_friction[puck, 0], m.geom_friction[table, 0]) == pytest.approx(spec.PUCK_TABLE_FRICTION)
        for hand in backend._hand_geoms:
            assert max(m.geom_friction[puck, 0], m.geom_friction[hand, 0]) == pytest.approx(spec.HAND_PUCK_FRICTION)
    friction = backend.describe()["friction"]
    assert friction["effective_puck_table"] == spec.PUCK_TABLE_FRICTION
    assert friction["effective_hand_puck"] == spec.HAND_PUCK_FRICTION


def test_model_carries_the_physics_and_render_settings(backend):
    m = backend.model
    assert m.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_MULTICCD)
    assert m.opt.timestep * rb.SUBSTEPS == pytest.approx(spec.STEP_SECONDS)
    assert m.vis.quality.shadowsize == 0 and m.vis.quality.offsamples == 0
    assert m.opt.density == 0 and m.opt.viscosity == 0
    for name in backend.env.pucks:
        assert m.body_subtreemass[backend._puck_bodies[name]] == pytest.approx(spec.PUCK_MASS)
    d = backend.describe()
    assert d["engine"] == "robosuite" and d["control_freq"] == 10 and d["substeps"] == 50
    assert d["controller"]["arm"] == "OSC_POSITION" and d["controller"]["kp"][0] == rb.OSC_KP


def test_closed_gripper_hangs_at_the_spec_clearance(backend):
    backend.set_layout(Layout.from_positions("multi", MULTI_LAYOUT))
    lowest = backend._lowest_hand_point(backend.data)
    assert lowest == pytest.approx(spec.TABLE_TOP_Z + spec.HAND_CLEARANCE, abs=1e-4)
    for _ in range(5):
        backend.step(np.array(MULTI_LAYOUT["hand"]))
    # The fingers stay closed and the hand stays within 1 mm of its height.
    np.testing.assert_allclose(backend.data.qpos[backend._finger_qpos], backend._finger_closed, atol=5e-4)
    assert abs(backend.state().hand_height - backend.hand_height) < 0.001


@pytest.mark.parametrize("start", [(-0.24, 0.40), (0.24, 0.40), (-0.24, 0.78), (0.24, 0.78), (0.0, 0.59)])
def test_a_2cm_move_from_rest_is_tracked_within_tolerance(backend, start):
    worst = 0.0
    for direction in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        target = spec.HAND_WORKSPACE.clip(np.array(start) + spec.ACTION_SCALE * np.array(direction))
        backend.set_layout(Layout("multi", start, FAR_PUCKS))
        backend.step(target)
        worst = max(worst, float(np.linalg.norm(backend.state().positions["hand"] - target)))
    assert worst <= spec.HAND_TRACKING_TOLERANCE


def test_fast_step_equals_robosuites_own_control_loop(backend):
    """The hot path must give exactly what Robot.control per substep gives."""
    layout = Layout.from_positions("multi", MULTI_LAYOUT)
    targets = [np.array([0.22 - 0.02 * k, 0.42 + 0.01 * k]) for k in range(5)]
    backend.set_layout(layout)
    for target in targets:
        backend.step(target)
    fast = backend.data.qpos.copy()

    backend.set_layout(layout)
    action = backend._action.copy()
    for target in targets:
        action[:2] = target
        for i in range(rb.SUBSTEPS):
            mujoco.mj_step1(backend.model, backend.data)
            backend.robot.control(action, policy_step=(i == 0))
            mujoco.mj_step2(backend.model, backend.data)
    np.testing.assert_array_equal(fast, backend.data.qpos)
    assert np.linalg.norm(fast[:7] - backend._rest_qpos) > 0  # the arm did move


def test_set_layout_is_independent_of_history(backend):
    layout = Layout.from_positions("multi", MULTI_LAYOUT)
    other = Layout.from_positions("multi", {"hand": [-0.2, 0.75], "blue": [-0.1, 0.5], "green": [0.15, 0.55]})
    rng = np.random.default_rng(3)
    targets = [spec.HAND_WORKSPACE.clip(np.array(MULTI_LAYOUT["hand"]) + rng.uniform(-0.02, 0.02, 2) * k)
               for k in range(15)]

    def run(lay):
        backend.set_layout(lay)
        for t in targets:
            backend.step(t)
        return backend.data.qpos.copy(), backend.data.qvel.copy()

    first = run(layout)
    run(other)
    second = run(layout)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def _frustum_planes():
    """Inward unit normals and offsets of the spec camera's four side planes: n . p + c >= 0 inside."""
    right, up, forward = spec.camera_axes()
    eye = np.asarray(spec.CAMERA.eye)
    tan_h = np.tan(np.radians(spec.CAMERA.fovy_degrees) / 2)
    tan_w = tan_h * spec.CAMERA.width / spec.CAMERA.height
    planes = []
    for axis, tan in ((right, tan_w), (up, tan_h)):
        for sign in (1.0, -1.0):
            n = forward * tan - sign * axis
            n /= np.linalg.norm(n)
            planes.append((n, -n @ eye))
    return planes


def test_hidden_bodies_are_never_in_the_camera_view(backend):
    """NEVER_VISIBLE_BODIES are not drawn; that must not remove anything the camera could see."""
    m, d = backend.model, backend.data
    hidden = [g for g in range(m.ngeom) if m.geom_group[g] == rb.HIDDEN_GROUP]
    assert len(hidden) >= 5
    planes = _frustum_planes()
    # Everything in view below the table top is behind it: the view's footprint on the table
    # plane lies inside the table.
    right, up, forward = spec.camera_axes()
    eye = np.asarray(spec.CAMERA.eye)
    tan_h = np.tan(np.radians(spec.CAMERA.fovy_degrees) / 2)
    tan_w = tan_h * spec.CAMERA.width / spec.CAMERA.height
    rays = [forward + sx * tan_w * right + sy * tan_h * up for sx in (-1, 1) for sy in (-1, 1)]
    corners = np.array([eye + (spec.TABLE_TOP_Z - eye[2]) / r[2] * r for r in rays])
    (tx, ty), (hx, hy) = spec.TABLE_CENTER_XY, spec.TABLE_HALF_SIZE_XY
    assert np.all(np.abs(corners[:, 0] - tx) < hx) and np.all(np.abs(corners[:, 1] - ty) < hy)
    ws = spec.HAND_WORKSPACE
    for x in np.linspace(ws.x_min, ws.x_max, 4):
        for y in np.linspace(ws.y_min, ws.y_max, 4):
            backend.set_layout(Layout("multi", (float(x), float(y)), FAR_PUCKS))
            for g in hidden:
                rot = d.geom_xmat[g].reshape(3, 3)
                if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:  # the mesh's own vertices
                    mesh = m.geom_dataid[g]
                    local = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
                else:  # the corners of its bounding box
                    local = m.geom_aabb[g, :3] + m.geom_aabb[g, 3:] * (2 * np.array(list(np.ndindex(2, 2, 2))) - 1)
                points = local @ rot.T + d.geom_xpos[g]
                points = points[points[:, 2] > spec.TABLE_TOP_Z]  # below it, the table top hides them
                outside = len(points) == 0 or any(np.all(points @ n + c < 0) for n, c in planes)
                assert outside, f"{m.geom(g).name} may be in view with the hand at ({x:.2f}, {y:.2f})"


def test_render_and_close():
    b = rb.RobosuiteBackend("single", render=True)
    try:
        b.set_layout(Layout.from_positions("single", {"hand": [0.22, 0.42], "blue": [-0.10, 0.66],
                                                      "landmark": [0.08, 0.68]}))
        image = b.render()
        assert image.shape == (spec.CAMERA.height, spec.CAMERA.width, 3) and image.dtype == np.uint8
        col, row = np.round(spec.project_to_pixels([[-0.10, 0.66, spec.PUCK_HEIGHT]])[0] - 0.5).astype(int)
        assert image[row, col, 2] > 150 and image[row, col, 0] < 60  # the blue puck, right way up
        assert b.render(96, 64).shape == (64, 96, 3)
    finally:
        b.close()
    b.close()  # idempotent
