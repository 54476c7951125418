"""Penetration and grounding on every vertex (models/skinned_metrics.py), on hand-made vertex
sets: a thin slab the 8 cm grid cannot see, the floor, a hovering and a sunk body."""

import numpy as np
import pytest
import trimesh

from models.environment import BoxEnvironment, SceneEnvironment
from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.skinned_metrics import exact_sdf, vertex_report

FEET = [np.array([0, 1]), np.array([2, 3])]  # vertex ids of the left and right foot


def _body(foot_y: tuple[float, float], extra: list[list[float]], frames: int = 4) -> np.ndarray:
    """(F, V, 3): four foot vertices at the given heights, then the extra points."""
    feet = [
        [-0.1, foot_y[0], 0.0],
        [-0.1, foot_y[0], 0.1],
        [0.1, foot_y[1], 0.0],
        [0.1, foot_y[1], 0.1],
    ]
    return np.tile(np.array(feet + extra, dtype=np.float64), (frames, 1, 1))


@pytest.fixture(scope="module")
def slab_env(tmp_path_factory):
    """A 3 cm slab at 1.0-1.03 m on a post (the post's foot is the implicit floor, y = 0),
    on an 8 cm grid."""
    path = tmp_path_factory.mktemp("slab") / "slab.ply"
    move = trimesh.transformations.translation_matrix
    slab = trimesh.creation.box(extents=(1.0, 0.03, 1.0), transform=move((0.0, 1.015, 1.0)))
    post = trimesh.creation.box(extents=(0.1, 1.0, 0.1), transform=move((0.0, 0.5, 1.45)))
    trimesh.util.concatenate([slab, post]).export(path)
    cache = SceneCache.local(
        tmp_path_factory.mktemp("slab-cache"), SceneConfig(voxel_size_m=0.08, accuracy_points=2000)
    )
    scene, _ = cache.get_or_build(path)
    return SceneEnvironment(scene)


def test_the_exact_test_sees_into_a_slab_thinner_than_the_grid(slab_env):
    inside = np.array([[0.0, 1.015, 1.0], [0.2, 1.005, 0.9]])
    assert (exact_sdf(slab_env, inside) < -0.004).all()
    rep = vertex_report(slab_env, _body((0.0, 0.0), inside.tolist()), FEET)
    assert rep.max_penetration_m == pytest.approx(0.015, abs=0.002)  # the slab's half depth
    assert rep.collision_frame_ratio == 0.0  # 1.5 cm is not a collision frame (> 5 cm)
    assert rep.grid_penetration.max() < 0.005  # the grid the guidance uses misses it


def test_the_floor_counts_below_it_and_feet_on_it_support():
    env = BoxEnvironment(np.zeros((0, 7)))
    standing = vertex_report(env, _body((0.0, 0.12), [[0.0, 1.0, 0.0]]), FEET)
    assert standing.grounded and standing.unsupported_ratio == 0.0
    assert standing.max_penetration_m == 0.0 and standing.start_sole_m == 0.0
    sunk = vertex_report(env, _body((-0.05, 0.0), [[0.0, 1.0, 0.0]]), FEET)
    assert (
        sunk.below_floor_m == pytest.approx(0.05)
        and sunk.max_penetration_m == pytest.approx(0.05)
        and not sunk.grounded
    )
    hover = vertex_report(env, _body((0.2, 0.3), [[0.0, 1.0, 0.0]]), FEET)
    assert hover.unsupported_ratio == 1.0 and hover.max_hover_m == pytest.approx(0.2)
    assert not hover.grounded
