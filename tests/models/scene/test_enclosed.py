"""The `enclosed` refusal: a goal inside a closed box is refused, goals in front of a closed door,
between its fins, behind a handle or on a top under an overhang are reached; checked against an
independent flood fill of free space with the exact signed distance at 2 cm."""

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.scene.errors import Unreachable
from models.scene.ingest import ingest
from models.scene.parts import classify_parts
from models.scene.sdf import SignedDistance
from models.scene.walkable import detect_floor
from models.settings import get_settings

from .conftest import box, inverted

# A fridge (0.7 x 1.8 x 0.65 m, 4 cm walls) whose door is its +z wall, 2 cm thick (outer face
# z = 0.325, inner 0.305); two fins (2 cm thick, 6 cm deep) frame the door's middle, a handle bar
# leaves a 3 cm gap in front of the door, a bin inside leaves a 3 cm slot behind it. Beside it a
# counter (top at 0.9 m) under a wall cabinet (from 1.45 m), against a back wall.
FRIDGE_DOOR_Z = 0.325
COUNTER_X, COUNTER_TOP = 1.4, 0.9
GOALS = {  # name: (position, reached)
    "9 cm in front of the door": ((0.0, 1.0, FRIDGE_DOOR_Z + 0.09), True),
    "on the door between the fins": ((0.0, 1.0, FRIDGE_DOOR_Z + 0.005), True),
    "behind the handle": ((0.25, 1.0, FRIDGE_DOOR_Z + 0.015), True),
    "on the top under the overhang": ((COUNTER_X, COUNTER_TOP, -0.15), True),
    "2 cm above the top under the overhang": ((COUNTER_X - 0.3, COUNTER_TOP + 0.02, -0.2), True),
    "inside the fridge": ((0.0, 0.5, 0.0), False),
    "inside, 1 cm behind the door": ((0.0, 1.0, 0.295), False),
    "inside, in the slot behind the door": ((-0.2, 1.0, 0.29), False),
}
START = np.array([0.7, 1.0, 1.3])  # a hand in front of both


def kitchen_corner() -> trimesh.Trimesh:
    parts = [
        box((0, 0.9, 0), (0.7, 1.8, 0.65)),
        inverted(box((0, 0.9, 0.01), (0.62, 1.72, 0.59))),  # the fridge's inside
        box((-0.1, 1.0, 0.355), (0.02, 0.6, 0.06)),
        box((0.1, 1.0, 0.355), (0.02, 0.6, 0.06)),  # the fins
        box((0.25, 1.0, 0.37), (0.05, 0.4, 0.03)),  # the handle
        box((-0.2, 1.0, 0.1875), (0.15, 0.4, 0.175)),  # the bin (z 0.10 .. 0.275)
        box((COUNTER_X, COUNTER_TOP / 2, 0), (1.2, COUNTER_TOP, 0.6)),
        box((COUNTER_X, 1.75, -0.125), (1.2, 0.6, 0.35)),  # wall cabinet, front z = 0.05
        box((COUNTER_X, 1.1, -0.33), (1.2, 2.2, 0.06)),
    ]
    return trimesh.util.concatenate(parts)


@pytest.fixture(scope="session")
def corner_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("corner") / "corner.ply"
    kitchen_corner().export(path)
    return path


@pytest.fixture(scope="session")
def corner_scene(corner_file, fast_config, tmp_path_factory):
    cache = SceneCache.local(tmp_path_factory.mktemp("corner-cache"), fast_config)
    return cache.get_or_build(corner_file)[0]


def reached(scene, goal, start=START) -> bool:
    try:
        path = scene.end_effector_path(start, np.asarray(goal, dtype=np.float64), n_frames=40)
    except Unreachable as e:
        assert e.reason == "enclosed", e.detail
        return False
    np.testing.assert_allclose(path.points[-1], goal, atol=1e-5)
    # the path crosses no surface, but where it leaves the one the goal lies on
    w = path.waypoints
    tol = scene.config.goal_tolerance_m
    far = np.linalg.norm(w[1:] - goal, axis=1) > tol
    assert scene.surfaces.segments_clear(w[:-1][far], w[1:][far]).all()
    return True


@pytest.mark.parametrize("name", list(GOALS))
def test_goals_near_doors_and_overhangs(corner_scene, name):
    goal, expect = GOALS[name]
    assert reached(corner_scene, goal) == expect, name


def _flood_open(path, config, lo, hi, h=0.02):
    """Free space (exact signed distance >= the planner's clearance) on a 2 cm lattice over
    [lo, hi], flood-filled (6-connected) from the box's faces, which lie outside the mesh."""
    mesh = ingest(path, config)
    parts = classify_parts(mesh.vertices, mesh.faces, config)
    floor = detect_floor(mesh.vertices, parts, config)
    sd = SignedDistance(mesh.vertices, parts, floor, config, voxel=config.voxel_size_m)
    axes = [np.arange(lo[d], hi[d] + h / 2, h) for d in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    free = (sd(pts) >= config.clearance_m).reshape(tuple(len(a) for a in axes))
    labels, _ = ndimage.label(free)
    border = np.zeros(free.shape, dtype=bool)
    border[[0, -1]] = border[:, [0, -1]] = border[:, :, [0, -1]] = True
    seeds = np.unique(labels[border & free])
    is_open = np.isin(labels, seeds[seeds > 0])
    return sd, np.array([a[0] for a in axes]), h, is_open


def _flood_reaches(sd, origin, h, is_open, goal, radius) -> bool:
    """An open lattice point within `radius` of the goal in sight of it: the exact signed
    distance on the segment never below 0 (-1 mm), or the goal's own depth within 3 cm of it."""
    pos = origin + h * np.argwhere(is_open)
    d = np.linalg.norm(pos - goal, axis=1)
    near = np.argsort(d)[: int(np.sum(d <= radius))][:200]
    if len(near) == 0:
        return False
    t = np.linspace(0.0, 1.0, 71)
    seg = goal + t[None, :, None] * (pos[near] - goal)[:, None, :]
    v = sd(seg.reshape(-1, 3)).reshape(len(near), len(t))
    depth = min(float(sd(goal[None])[0]), 0.0)
    need = np.where(t[None] * d[near, None] <= 0.03, depth, 0.0) - 1e-3
    return bool(np.any(np.all(v >= need, axis=1)))


def test_the_enclosed_test_agrees_with_an_exact_flood_fill(corner_scene, corner_file, fast_config):
    lo, hi = kitchen_corner().bounds  # the lattice's faces lie in open space (or the floor)
    sd, origin, h, is_open = _flood_open(corner_file, fast_config, lo - 0.1, hi + 0.1)
    for name, (goal, expect) in GOALS.items():
        goal = np.asarray(goal, dtype=np.float64)
        flood = _flood_reaches(sd, origin, h, is_open, goal, fast_config.attach_radius_m)
        assert flood == expect == reached(corner_scene, goal), name


FRIDGE = "habitat_fridge/fridge_assembled_closed_yup.glb"


@pytest.mark.skipif(not (get_settings().scenes_dir / FRIDGE).exists(),
                    reason="shared/data/scenes is absent")  # fmt: skip
def test_real_fridge_reach_from_the_open_floor(tmp_path):
    config = SceneConfig(accuracy_points=2000)
    scene, _ = SceneCache.local(tmp_path, config).get_or_build(get_settings().scenes_dir / FRIDGE)
    fy = scene.floor.y
    assert scene.floor.kind == "implicit" and scene.open_floor is not None
    v = np.asarray(scene.vertices)
    door = v[(np.abs(v[:, 2]) < 0.25) & (v[:, 1] > fy + 0.5)][:, 0].max()  # the doors' front face
    # a start 3 m beyond the grid, in front of the doors, on the open floor
    x = float(scene.spec.upper[0]) + 3.0
    scene.validate_start((x, 0.0))
    goal = np.array([door + 0.09, fy + 1.0, 0.0])  # 9 cm in front of the closed door
    scene.root_path((x, 0.0), goal, n_frames=60)
    assert reached(scene, goal, start=np.array([x, fy + 1.0, -0.2]))
    # a goal on a shelf inside the closed fridge is enclosed (the door is shut)
    assert not reached(scene, [0.14, fy + 1.63, 0.16], start=np.array([door + 1.0, fy + 1.0, 0]))
