"""The real-scene reach set's generator (bench/real_episodes.py): goals a hand can see."""

import numpy as np
import pytest
import trimesh

from bench.real_episodes import INFEASIBLE, MESHES, _open, feasible_episodes, infeasible_episodes
from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.scene.errors import Unreachable
from models.settings import get_settings


class _Mesh:
    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh


def _box(extents, center=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents, trimesh.transformations.translation_matrix(center))


def test_open_tells_a_closed_box_from_a_shelf_open_at_the_front():
    closed = _box((1.0, 1.0, 1.0))
    # a shelf: back, two sides, top and bottom, no front (+z)
    parts = [
        _box((1.0, 1.0, 0.02), (0, 0, -0.49)),
        _box((0.02, 1.0, 1.0), (-0.49, 0, 0)),
        _box((0.02, 1.0, 1.0), (0.49, 0, 0)),
        _box((1.0, 0.02, 1.0), (0, 0.49, 0)),
        _box((1.0, 0.02, 1.0), (0, -0.49, 0)),
    ]
    shelf = trimesh.util.concatenate(parts)
    inside = np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 0.1]])
    assert not _open(_Mesh(closed), inside).any()
    assert _open(_Mesh(shelf), inside).all()


FRIDGE = next(m for m in MESHES if m.name == "habitat_fridge")


@pytest.mark.skipif(not (get_settings().scenes_dir / FRIDGE.files[0]).exists(),
                    reason="shared/data/scenes is absent")  # fmt: skip
def test_real_fridge_goals_are_outside_it_and_its_inside_is_refused_enclosed(tmp_path):
    config = SceneConfig(accuracy_points=2000)
    path = get_settings().scenes_dir / FRIDGE.files[0]
    scene, _ = SceneCache.local(tmp_path, config).get_or_build(path)
    k = MESHES.index(FRIDGE)
    eps = feasible_episodes(FRIDGE, scene, k)
    assert len(eps) == FRIDGE.episodes
    goals = np.array([e.goal for e in eps])
    assert _open(scene, goals).all()  # none on a shelf behind the closed doors
    (bad,) = infeasible_episodes(FRIDGE, scene, k)
    assert bad.expect == INFEASIBLE["enclosed"] == "enclosed"
    assert not _open(scene, np.array([bad.goal])).any()
    start = np.array([bad.start[0], scene.floor.y + 1.0, bad.start[1]])
    with pytest.raises(Unreachable) as err:
        scene.end_effector_path(start, np.array(bad.goal), 60)
    assert err.value.reason == "enclosed"
    for e in eps:  # and every feasible goal has a path from its start
        start = np.array([e.start[0], scene.floor.y + 1.0, e.start[1]])
        scene.end_effector_path(start, np.array(e.goal), 60)


def test_a_goal_behind_a_wall_from_its_only_standing_spots_has_no_standing_spot():
    """A counter against a wall: a goal above the counter, 10 cm from the wall. Seen from the
    room it is a reach; with the wall between it and the only floor near it, it is none."""
    from bench.real_episodes import _standing_spot
    from models.environment import BoxEnvironment

    counter = [0.0, 0.45, -0.8, 2.0, 0.45, 0.75, 0.0]  # z in [-1.55, -0.05], 0.9 m high
    wall = [0.0, 1.1, 0.0, 2.0, 1.1, 0.05, 0.0]  # z in [-0.05, 0.05], 2.2 m high
    goal = np.array([0.0, 1.3, -0.15])
    rng = np.random.default_rng(0)
    assert _standing_spot(BoxEnvironment(np.array([counter])), goal, 0.0, rng)
    assert not _standing_spot(BoxEnvironment(np.array([counter, wall])), goal, 0.0, rng)
