"""A scene that is not a room shell stands on an open floor: free floor beyond the SDF grid (the
field, start validation, the walkable map and both planners); a room shell stays closed."""

import math

import numpy as np
import pytest
import torch
import trimesh

from models.environment import BoxEnvironment
from models.scene.cache import SceneCache
from models.scene.errors import InvalidStart, Unreachable
from models.scene.grid import SdfGrid

from .conftest import ROOM, box

CABINET_TOP = 0.9  # a 1.0 x 0.9 x 0.6 m box centered on x = z = 0


@pytest.fixture(scope="session")
def cabinet_scene(tmp_path_factory, fast_config):
    """One box on an implicit floor (furniture standing on nothing)."""
    path = tmp_path_factory.mktemp("cabinet") / "cabinet.ply"
    box((0, CABINET_TOP / 2, 0), (1.0, CABINET_TOP, 0.6)).export(path)
    scene, _ = SceneCache.local(tmp_path_factory.mktemp("cabinet-cache"), fast_config).get_or_build(
        path
    )
    return scene


@pytest.fixture(scope="session")
def slab_scene(tmp_path_factory, fast_config):
    """A box on a 3 x 3 m floor slab: a mesh floor with no room shell around it."""
    path = tmp_path_factory.mktemp("slab") / "slab.ply"
    mesh = trimesh.util.concatenate(
        [box((0, -0.01, 0), (3.0, 0.02, 3.0)), box((0, 0.45, 0), (0.8, 0.9, 0.5))]
    )
    mesh.export(path)
    scene, _ = SceneCache.local(tmp_path_factory.mktemp("slab-cache"), fast_config).get_or_build(
        path
    )
    return scene


def test_a_start_beyond_the_grid_is_on_the_floor_and_both_paths_plan(cabinet_scene):
    s = cabinet_scene
    assert s.floor.kind == "implicit" and s.open_floor is not None
    x, z = float(s.spec.upper[0]) + 3.0, 0.2  # 3 m beyond the grid, in front of the box
    np.testing.assert_allclose(s.validate_start((x, z)), [x, s.floor.y, z])
    goal = np.array([0.3, CABINET_TOP + 0.05, 0.0])  # a hand 5 cm above the top
    root = s.root_path((x, z), goal, n_frames=60)
    np.testing.assert_allclose(root.points[0], [x, s.floor.y, z], atol=1e-5)
    end = root.points[-1]
    assert math.hypot(end[0] - goal[0], end[2] - goal[2]) <= s.config.reach_horizontal_m
    walk = s.walkable()
    assert walk.clearance_at(root.points[:, 0], root.points[:, 2]).min() >= walk.radius - 0.02
    hand = np.array([x, 1.0, z])
    path = s.end_effector_path(hand, goal, n_frames=60)
    np.testing.assert_allclose(path.points[0], hand, atol=1e-5)
    np.testing.assert_allclose(path.points[-1], goal, atol=1e-5)
    assert path.length_m >= np.linalg.norm(goal - hand) - 1e-6
    assert s.sdf_numpy(path.points).min() >= -s.config.goal_tolerance_m
    # from farther than the open floor's extent, the start is outside the scene
    far = float(s.spec.upper[0]) + s.config.open_floor_extent_m + 0.5
    with pytest.raises(InvalidStart) as info:
        s.validate_start((far, 0.0))
    assert info.value.reason == "outside_scene"
    with pytest.raises(Unreachable) as info:
        s.end_effector_path(hand, [far, 1.0, 0.0], n_frames=30)
    assert info.value.reason == "outside_scene"


def test_beyond_the_grid_the_field_is_bounded_by_the_height_above_the_floor(cabinet_scene):
    s = cabinet_scene
    fy, up = s.floor.y, s.spec.upper
    rng = np.random.default_rng(0)
    n = 400
    p = np.stack([rng.uniform(up[0] + 0.1, up[0] + 4.0, n), fy + rng.uniform(-1.0, 3.0, n),
                  rng.uniform(-4.0, 4.0, n)], axis=1)  # fmt: skip
    v = s.sdf_numpy(p).astype(np.float64)
    height = p[:, 1] - fy
    assert np.all(v[height < 0] < 0)  # below the floor is solid out there too
    assert np.all(v <= height + 1e-5)
    stored = SdfGrid(s.grid.values, s.spec).sample(p)  # the distance-extended value alone
    np.testing.assert_allclose(v, np.minimum(stored, height), atol=1e-5)
    assert np.any(stored < height) and np.any(stored > height)  # both bounds are exercised
    # the differentiable query agrees, and its gradient is the field's
    t = torch.tensor(p, dtype=torch.float64, requires_grad=True)
    val = s.sdf(t)
    val.sum().backward()
    np.testing.assert_allclose(val.detach().numpy(), v, atol=1e-5)
    eps = 1e-4
    fd = np.stack([(s.sdf_numpy(p + eps * e) - s.sdf_numpy(p - eps * e)) / (2 * eps)
                   for e in np.eye(3)], axis=1)  # fmt: skip
    smooth = np.abs(stored - height) > 1e-2  # away from the kink of the min
    np.testing.assert_allclose(t.grad.numpy()[smooth], fd[smooth], atol=2e-2)
    plane = smooth & (height < stored)
    np.testing.assert_allclose(t.grad.numpy()[plane], np.tile([0.0, 1.0, 0.0], (plane.sum(), 1)))


def test_the_padded_lattices_hold_the_extended_field(cabinet_scene):
    s = cabinet_scene
    far = np.array([float(s.spec.upper[0]) + 3.0, 1.0, -1.5])
    goal = np.array([0.3, CABINET_TOP + 0.05, 0.0])
    nodes = s.planner._lattice(np.stack([far, goal]))
    assert nodes.values.shape[0] > s.planner._nodes.values.shape[0]
    idx = np.argwhere(np.ones(nodes.values.shape, dtype=bool))
    ref = s.grid.sample(s.planner._node_pos(idx, nodes)).reshape(nodes.values.shape)
    np.testing.assert_allclose(nodes.values, ref, atol=1e-6)
    walk = s.walkable()
    wide = walk.extended([far[[0, 2]], goal[[0, 2]]], margin=1.0, align=2)
    assert wide.clearance.shape[0] > walk.clearance.shape[0]
    xx, zz = np.meshgrid(wide.xs, wide.zs, indexing="ij")
    np.testing.assert_allclose(wide.clearance, walk.clearance_at(xx, zz), atol=1e-5)
    assert wide.walkable[wide.cell(far[0], far[2])]
    # the extension is continuous at the lattice's edge
    edge = walk.xs[-1]
    inside, outside = walk.clearance_at(np.array([edge - 1e-6, edge + 1e-6]), np.zeros(2))
    assert abs(inside - outside) < 1e-4


def test_a_mesh_floor_without_a_room_shell_is_open(slab_scene):
    s = slab_scene
    assert s.floor.kind == "mesh" and s.open_floor is not None
    walk = s.walkable()
    assert walk.support[walk.cell(1.62, 0.0)]  # past the slab's edge, inside the grid
    x = float(s.spec.upper[0]) + 3.0
    s.validate_start((x, 0.0))
    s.root_path((x, 0.0), np.array([0.0, 0.95, 0.0]), n_frames=40)
    below = np.array([[x, s.floor.y - 0.2, 0.0], [0.0, s.floor.y - 0.2, 2.0]])
    assert np.all(s.sdf_numpy(below) < 0)  # the floor plane continues off the slab


def test_a_room_shell_keeps_its_outside_closed(room_scene):
    assert room_scene.open_floor is None
    for pos in [(ROOM[0] / 2 + 1.0, 0.0), (float(room_scene.spec.upper[0]) + 3.0, 0.0)]:
        with pytest.raises(InvalidStart) as info:
            room_scene.validate_start(pos)
        assert info.value.reason == "outside_scene", pos
    out = np.array([[float(room_scene.spec.upper[0]) + 2.0, 1.0, 0.0]])
    assert room_scene.sdf_numpy(out)[0] < 0  # outside the shell is solid, beyond the grid too
    with pytest.raises(InvalidStart) as info:
        room_scene.end_effector_path(out[0], [-1.0, 1.0, -1.0], n_frames=30)
    assert info.value.reason == "outside_scene"


def test_box_environments_have_the_same_open_floor():
    env = BoxEnvironment(np.array([[0.0, 0.5, 0.0, 0.3, 0.5, 0.3, 0.0]]))  # bounds +-3 m
    np.testing.assert_allclose(env.validate_start((5.0, 0.5)), [5.0, 0.0, 0.5])
    path = env.end_effector_path(np.array([5.0, 1.0, 0.5]), np.array([0.0, 1.05, 0.0]), 40)
    np.testing.assert_allclose(path.points[-1], [0.0, 1.05, 0.0], atol=1e-5)
    p = np.array([[6.0, 0.7, 1.0], [-7.0, 2.0, -4.0], [5.0, -0.3, 0.0]])
    np.testing.assert_allclose(env.grid.sample(p), env.sdf_numpy(p), atol=1e-4)
