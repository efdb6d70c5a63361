"""PyBullet-specific behaviour of backends.pybullet_backend, on the real engine (no mocks).

The cross-engine conformance suite lives elsewhere; these tests pin what only this backend
can get wrong: its Sawyer matching metaworld's, the friction conversion to Bullet's product
rule, the hand height and tracking, reset independence of history (Bullet keeps contact
caches), the picture against MuJoCo's, and memory over make/close cycles.
"""

from __future__ import annotations

import numpy as np
import pytest

pybullet = pytest.importorskip("pybullet")

from backends.pybullet_backend import PybulletBackend, bullet_frictions, sawyer_reference  # noqa: E402
from tasks import spec  # noqa: E402
from tasks.layout import Layout  # noqa: E402


@pytest.fixture(scope="module")
def multi():
    backend = PybulletBackend("multi", render=False)
    yield backend
    backend.close()


def _layout(hand, blue=(-0.15, 0.65), green=(0.15, 0.52)):
    return Layout.from_positions("multi", {"hand": hand, "blue": blue, "green": green})


def test_link_frames_match_metaworld_for_the_same_joint_angles(multi):
    import mujoco

    from backends.mujoco_backend import MujocoBackend

    mj = MujocoBackend("multi", render=False)
    try:
        rng = np.random.default_rng(3)
        adr = [mj.model.jnt_qposadr[mj.model.joint(f"right_j{i}").id] for i in range(7)]
        for _ in range(3):
            q = sawyer_reference().rest_qpos + rng.uniform(-0.3, 0.3, 7)
            mj.data.qpos[adr] = q
            mujoco.mj_kinematics(mj.model, mj.data)
            multi._set_joints(q)
            for name in ["right_l2", "right_l4", "right_l6", "hand"]:
                link = multi._link_index[name]
                state = multi._p.getLinkState(multi._arm, link, computeForwardKinematics=True)
                assert np.allclose(state[4], mj.data.xpos[mj.model.body(name).id], atol=1e-6), name
    finally:
        mj.close()


def test_friction_products_are_the_spec_values():
    f = bullet_frictions()
    assert f["puck"] * f["table"] == pytest.approx(spec.PUCK_TABLE_FRICTION)
    assert f["puck"] * f["hand"] == pytest.approx(spec.HAND_PUCK_FRICTION)
    # MuJoCo's max rule gives puck-puck min(PT, HP) and hand-table max(PT, HP); so does this.
    assert f["puck"] ** 2 == pytest.approx(min(spec.PUCK_TABLE_FRICTION, spec.HAND_PUCK_FRICTION))
    assert f["hand"] * f["table"] == pytest.approx(max(spec.PUCK_TABLE_FRICTION, spec.HAND_PUCK_FRICTION))


def test_engine_friction_is_what_describe_reports(multi):
    d = multi.describe()["friction"]
    assert multi._p.getDynamicsInfo(multi._table, -1)[1] == pytest.approx(d["table"])
    assert multi._p.getDynamicsInfo(multi._pucks["blue"], -1)[1] == pytest.approx(d["puck"])
    assert multi._p.getDynamicsInfo(multi._arm, multi._hand_link)[1] == pytest.approx(d["hand"])


def test_lowest_finger_point_is_the_spec_clearance(multi):
    multi.set_layout(_layout((0.0, 0.6)))
    lowest = min(
        multi._p.getAABB(multi._arm, multi._hand_link)[0][2],
        *(multi._p.getAABB(multi._arm, link)[0][2] for link in range(multi._hand_link)),
    )
    # getAABB includes Bullet's collision margin (<= 1 mm here), hence the tolerance.
    assert lowest == pytest.approx(spec.TABLE_TOP_Z + spec.HAND_CLEARANCE, abs=1.5e-3)
    assert multi.hand_height == pytest.approx(sawyer_reference().mujoco_hand_height, abs=1e-6)


@pytest.mark.parametrize("hand", [(-0.24, 0.40), (0.24, 0.40), (-0.24, 0.78), (0.24, 0.78), (0.0, 0.6)])
def test_layout_placement_and_free_space_tracking(multi, hand):
    layout = _layout(hand, blue=(-0.1, 0.6) if hand[1] < 0.5 or hand[1] > 0.7 else (-0.1, 0.48),
                     green=(0.1, 0.6) if hand[1] < 0.5 or hand[1] > 0.7 else (0.1, 0.72))
    for direction in [(1, 0), (-1, 0), (0, 1), (0, -1)]:
        multi.set_layout(layout)
        state = multi.state()
        assert np.linalg.norm(state.positions["hand"] - hand) < 1e-3
        assert state.hand_height == pytest.approx(multi.hand_height, abs=1e-3)
        target = spec.HAND_WORKSPACE.clip(np.array(hand) + spec.ACTION_SCALE * np.array(direction))
        multi.step(target)
        state = multi.state()
        assert np.linalg.norm(state.positions["hand"] - target) < spec.HAND_TRACKING_TOLERANCE
        assert abs(state.hand_height - multi.hand_height) < 1e-3


def test_pucks_rest_upright_at_rest_height(multi):
    layout = _layout((0.0, 0.42))
    multi.set_layout(layout)
    for _ in range(10):
        multi.step(np.array(layout.hand))
    state = multi.state()
    for puck in ("blue", "green"):
        assert state.puck_heights[puck] == pytest.approx(spec.puck_rest_height(), abs=1e-3)
        assert state.puck_tilts[puck] < 0.01
        assert np.linalg.norm(state.positions[puck] - layout.position(puck)) < 1e-3


def test_straight_push_moves_the_puck(multi):
    layout = _layout((-0.2, 0.6), blue=(-0.1, 0.6), green=(0.15, 0.5))
    multi.set_layout(layout)
    command = np.array(layout.hand)
    for _ in range(10):
        command = spec.HAND_WORKSPACE.clip(command + spec.ACTION_SCALE * np.array([1.0, 0.0]))
        multi.step(command)
    moved = multi.state().positions["blue"] - layout.position("blue")
    # 0.2 m of hand travel minus the 0.045 m gap to contact; MuJoCo moves it about 0.16 m.
    assert 0.13 < moved[0] < 0.19
    assert abs(moved[1]) < 0.02


def _trajectory(backend, layout, actions):
    backend.set_layout(layout)
    command = np.array(layout.hand)
    states = []
    for a in actions:
        command = spec.HAND_WORKSPACE.clip(command + spec.ACTION_SCALE * a)
        backend.step(command)
        s = backend.state()
        states.append(np.concatenate([s.vector("multi"),
                                      [s.puck_heights["blue"], s.puck_tilts["blue"], s.hand_height]]))
    return np.array(states)


def test_same_layout_and_actions_are_bit_identical_whatever_ran_before(multi):
    # The hand starts just south of blue and pushes it north: contacts from the first step.
    layout = _layout((-0.15, 0.55), blue=(-0.15, 0.65))
    actions = np.array([[0.0, 1.0]] * 15)
    first = _trajectory(multi, layout, actions)
    assert np.linalg.norm(first[-1, 2:4] - layout.position("blue")) > 0.05  # it was pushed
    other = _layout((0.1, 0.45), blue=(-0.1, 0.6), green=(0.15, 0.7))
    _trajectory(multi, other, np.random.default_rng(0).uniform(-1, 1, (30, 2)))
    again = _trajectory(multi, layout, actions)
    assert np.array_equal(first, again)
    # A resting puck reset to where it rested (Bullet would reuse its old contact manifold).
    still = _trajectory(multi, layout, np.zeros((3, 2)))
    assert np.array_equal(still, _trajectory(multi, layout, np.zeros((3, 2))))
    fresh = PybulletBackend("multi", render=True)
    try:
        assert np.array_equal(first, _trajectory(fresh, layout, actions))
    finally:
        fresh.close()


def test_rendering_does_not_change_the_physics(multi):
    layout = _layout((-0.15, 0.55), blue=(-0.15, 0.65))
    actions = np.array([[0.0, 1.0]] * 8)
    drawn = PybulletBackend("multi", render=True)
    try:
        drawn.set_layout(layout)
        command = np.array(layout.hand)
        states = []
        for a in actions:
            command = spec.HAND_WORKSPACE.clip(command + spec.ACTION_SCALE * a)
            drawn.step(command)
            drawn.render()
            s = drawn.state()
            states.append(np.concatenate([s.vector("multi"),
                                          [s.puck_heights["blue"], s.puck_tilts["blue"], s.hand_height]]))
        assert np.array_equal(np.array(states), _trajectory(multi, layout, actions))
    finally:
        drawn.close()


def _centroid(mask):
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean() + 0.5, rows.mean() + 0.5])


def _masks(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return {"blue": (b > 150) & (r < 90) & (g < 90), "landmark": (r < 40) & (g < 40) & (b < 40)}


def test_picture_matches_mujoco():
    from backends.mujoco_backend import MujocoBackend

    layout = Layout.from_positions("single", {"hand": (0.0, 0.42), "blue": (-0.1, 0.62), "landmark": (0.1, 0.58)})
    pictures = []
    for cls in (PybulletBackend, MujocoBackend):
        backend = cls("single", render=True)
        try:
            backend.set_layout(layout)
            pictures.append(backend.render().astype(int))
        finally:
            backend.close()
    bullet, mujoco_img = pictures
    assert bullet.shape == (spec.CAMERA.height, spec.CAMERA.width, 3)
    mb, mm = _masks(bullet), _masks(mujoco_img)
    for name in ("blue", "landmark"):
        assert mb[name].sum() > 30 and mm[name].sum() > 30
        assert np.linalg.norm(_centroid(mb[name]) - _centroid(mm[name])) < 1.5
    # Same table colour.
    assert np.abs(bullet[0, 0] - mujoco_img[0, 0]).max() <= 3


def test_render_false_refuses_to_render(multi):
    with pytest.raises(RuntimeError):
        multi.render()


def test_close_is_idempotent_and_frees_the_client():
    backend = PybulletBackend("single", render=False)
    client = backend._p.id
    backend.close()
    backend.close()
    assert not pybullet.isConnected(physicsClientId=client)
