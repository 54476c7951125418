"""Floor, walkable map and start validation; A* and the suggestive paths with their refusals."""

import itertools
import math

import numpy as np
import pytest
from scipy.sparse import lil_matrix
from scipy.sparse.csgraph import dijkstra

from models.scene.errors import InvalidStart, Unreachable
from models.scene.path import astar

from .conftest import CRATE, ROOM, TABLE


def test_floor_of_a_room_and_of_a_free_standing_object(room_scene, sphere_scene):
    assert room_scene.floor.kind == "mesh" and room_scene.floor.y == pytest.approx(0.0, abs=1e-4)
    sphere, _ = sphere_scene
    assert sphere.floor.kind == "implicit" and sphere.floor.y == pytest.approx(0.0, abs=1e-3)
    # the grid of a free-standing object leaves room to stand around it and reach up
    assert sphere.spec.origin[0] < -0.5 - 0.3 and sphere.spec.upper[1] >= 2.5


def test_walkable_map_excludes_furniture_and_walls(room_scene):
    walk = room_scene.walkable(0.25)

    def at(x, z):
        return walk.walkable[walk.cell(x, z)]

    assert at(-1.0, -1.0) and at(0.0, 1.2)
    assert not at(*np.asarray(TABLE[0])[[0, 2]])  # table
    assert not at(0.0, 0.0 + TABLE[1][2] / 2 + 0.1)  # 0.1 m from the table edge < radius
    assert not at(ROOM[0] / 2 - 0.1, 0.0)  # against the wall
    assert not at(ROOM[0] / 2 + 0.15, 0.0)  # behind the wall
    wider = room_scene.walkable(0.5)
    assert wider.walkable.sum() < walk.walkable.sum()


def test_start_validation_reasons(room_scene):
    ok = room_scene.validate_start((-1.0, -1.0))
    np.testing.assert_allclose(ok, [-1.0, room_scene.floor.y, -1.0])
    np.testing.assert_allclose(room_scene.validate_start((-1.0, 0.05, -1.0)), ok)
    cases = {
        (9.0, 0.0): "outside_scene",
        (0.0, 0.0): "inside_obstacle",  # in the table
        (0.0, 0.6): "too_close",  # 0.1 m from the table
        (-1.0, 1.0, -1.0): "no_floor",  # floating 1 m above the floor
    }
    for pos, reason in cases.items():
        with pytest.raises(InvalidStart) as info:
            room_scene.validate_start(pos)
        assert info.value.reason == reason, (pos, info.value.detail)
        assert info.value.to_dict()["code"] == "invalid_start"


@pytest.mark.parametrize("ndim", [2, 3])
def test_astar_is_optimal_against_dijkstra(ndim):
    rng = np.random.default_rng(ndim)
    shape = (24, 24) if ndim == 2 else (10, 10, 10)
    free = rng.uniform(size=shape) > 0.3
    cells = list(itertools.product(*[range(s) for s in shape]))
    index = {c: i for i, c in enumerate(cells)}
    graph = lil_matrix((len(cells), len(cells)))
    for c in cells:
        if not free[c]:
            continue
        for step in itertools.product((-1, 0, 1), repeat=ndim):
            n = tuple(a + b for a, b in zip(c, step, strict=True))
            if any(step) and n in index and free[n]:
                graph[index[c], index[n]] = math.sqrt(sum(s * s for s in step))
    frees = [c for c in cells if free[c]]
    for trial in range(5):
        a, b = (frees[i] for i in rng.choice(len(frees), 2, replace=False))
        dist = dijkstra(graph.tocsr(), indices=index[a])[index[b]]
        path, _ = astar(free, a, b)
        if not np.isfinite(dist):
            assert path == [], trial
            continue
        assert path[0] == a and path[-1] == b
        steps = np.diff(np.array(path), axis=0)
        assert np.all(np.abs(steps) <= 1) and all(free[c] for c in path)
        assert np.linalg.norm(steps, axis=1).sum() == pytest.approx(dist, rel=1e-9)


def test_end_effector_path_avoids_the_table_with_clearance(room_scene):
    start, goal = np.array([-1.2, 0.6, -0.2]), np.array([1.2, 0.6, 0.2])  # table top at 0.8
    path = room_scene.end_effector_path(start, goal, n_frames=90)
    assert path.points.shape == (90, 3)
    np.testing.assert_allclose(path.points[0], start, atol=1e-6)
    np.testing.assert_allclose(path.points[-1], goal, atol=1e-6)
    assert path.length_m > np.linalg.norm(goal - start) + 0.1  # over or around: a detour
    steps = np.linalg.norm(np.diff(path.points, axis=0), axis=1)
    assert steps.max() < 1.5 * steps.mean()  # evenly resampled
    d = room_scene.sdf_numpy(path.points)
    assert d.min() >= room_scene.config.clearance_m - 0.02


def test_goal_on_a_surface_is_reached(room_scene):
    top = np.array([0.2, TABLE[0][1] + TABLE[1][1] / 2, 0.1])  # on the table top
    path = room_scene.end_effector_path([-1.2, 1.0, -1.2], top, n_frames=30)
    np.testing.assert_allclose(path.points[-1], top, atol=1e-6)


def test_unreachable_goals_say_why(room_scene):
    start = np.array([-1.2, 1.0, -1.2])
    cases = {
        (9.0, 1.0, 0.0): "outside_scene",
        tuple(TABLE[0]): "inside_obstacle",
        (-1.0, 2.4, -1.0): "too_high",  # 2.4 m > 1.3 * 1.70 m standing reach
        tuple(CRATE[0]): "enclosed",  # the sealed crate's cavity
    }
    for goal, reason in cases.items():
        with pytest.raises(Unreachable) as info:
            room_scene.end_effector_path(start, goal, n_frames=30)
        assert info.value.reason == reason, (goal, info.value.detail)
    # a taller body reaches the same height
    room_scene.end_effector_path(start, (-1.0, 2.4, -1.0), n_frames=30, body_height_m=1.95)


def test_root_path_walks_to_a_spot_within_reach(room_scene):
    goal = np.array([0.0, 0.8, 0.3])  # on the table top, 0.2 m from its edge
    path = room_scene.root_path((-1.4, -1.4), goal, n_frames=60)
    assert path.points.shape == (60, 3)
    assert np.allclose(path.points[:, 1], room_scene.floor.y)
    end = path.points[-1]
    assert math.hypot(end[0] - goal[0], end[2] - goal[2]) <= room_scene.config.reach_horizontal_m
    walk = room_scene.walkable()
    assert walk.clearance_at(path.points[:, 0], path.points[:, 2]).min() >= walk.radius - 0.02
    with pytest.raises(InvalidStart):
        room_scene.root_path(tuple(np.asarray(TABLE[0])[[0, 2]]), goal, n_frames=60)
    with pytest.raises(Unreachable) as info:  # the table's middle: 0.75 m from any standing spot
        room_scene.root_path((-1.4, -1.4), np.array([0.0, 0.8, 0.0]), n_frames=60)
    assert info.value.reason == "no_standing_spot"
