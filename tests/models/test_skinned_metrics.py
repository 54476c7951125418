"""Penetration and grounding on every vertex (models/skinned_metrics.py), on hand-made vertex
sets: a thin slab the 8 cm grid cannot see, the floor, a hovering and a sunk body."""

import numpy as np
import pytest
import torch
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


def test_the_grid_band_misses_no_penetration(slab_env):
    """Every point the band skips is outside: the report's per-frame depth equals the exact
    SDF evaluated on every point (points within 15 cm of the slab and the post)."""
    rng = np.random.default_rng(0)
    frames, n = 6, 3000
    centre = np.array([0.0, 1.015, 1.0])
    pts = centre + rng.uniform(-1, 1, (frames, n, 3)) * np.array([0.65, 0.15, 0.65])
    verts = np.concatenate([_body((0.0, 0.0), [], frames), pts], axis=1)
    rep = vertex_report(slab_env, verts, FEET)
    exact = np.maximum(-exact_sdf(slab_env, verts.reshape(-1, 3)), 0.0).reshape(frames, -1)
    exact = np.maximum(exact, np.maximum(-verts[..., 1], 0.0))
    assert exact.max() > 0.01  # some points are inside
    np.testing.assert_allclose(rep.penetration, exact.max(1), atol=1e-9)


@pytest.mark.parametrize("which", ["slab", "boxes"])
def test_culling_far_parts_gives_the_same_report(slab_env, which):
    """One part per frame (400 points, ~30 cm across) whose centre is 0-60 cm above the top
    of the slab (or of a box), plus a far part: the report with culling equals the report
    that queries every vertex, frame by frame, and culling did skip parts."""
    from models.skinned_metrics import _far_parts, exact_band

    box = np.array([[0.0, 0.5, 1.0, 0.5, 0.515, 0.5, 0.0]])  # top at 1.03, as the slab's
    env = slab_env if which == "slab" else BoxEnvironment(box)
    rng = np.random.default_rng(1)
    frames, per = 60, 400
    lift = np.linspace(0.0, 0.6, frames)
    near = np.array([0.0, 1.03, 1.0]) + lift[:, None] * [0, 1, 0]
    far = near + np.array([0.0, 0.0, -2.5])
    cloud = np.concatenate([near[:, None], far[:, None]], 1)[:, :, None]
    cloud = cloud + rng.normal(0, 0.05, (frames, 2, per, 3))
    verts = np.concatenate([_body((0.0, 0.0), [], frames), cloud.reshape(frames, -1, 3)], 1)
    parts = np.r_[np.zeros(4, dtype=int), np.repeat([1, 2], per)]
    full, culled = vertex_report(env, verts, FEET), vertex_report(env, verts, FEET, parts)
    skipped = _far_parts(env, torch.from_numpy(verts).float(), parts, exact_band(env))
    assert skipped[:, 4 : 4 + per].any() and skipped[:, 4 + per :].all()
    assert (full.penetration > 0.01).sum() >= 3  # the low parts dip into the top
    np.testing.assert_array_equal(full.penetration, culled.penetration)
    np.testing.assert_array_equal(full.grid_penetration, culled.grid_penetration)
    assert full.as_dict() == culled.as_dict()


@pytest.fixture(scope="module")
def sheet_env(tmp_path_factory):
    """A 1 cm-wide thin sheet (an open quad, no volume) leaning on a box, on a 4 cm grid: the
    exact SDF jumps by the sheet's half-thickness where its nearest face turns from the sheet
    to the box, so the grid's lattice values are not 1-Lipschitz there."""
    path = tmp_path_factory.mktemp("sheet") / "sheet.ply"
    move = trimesh.transformations.translation_matrix
    box = trimesh.creation.box(extents=(0.6, 0.8, 0.6), transform=move((0.0, 0.4, 1.0)))
    quad = trimesh.Trimesh(
        vertices=[[0.3, 0.9, 0.7], [0.3, 0.9, 1.3], [0.9, 0.5, 1.3], [0.9, 0.5, 0.7]],
        faces=[[0, 1, 2], [0, 2, 3]],
    )
    trimesh.util.concatenate([box, quad]).export(path)
    cache = SceneCache.local(
        tmp_path_factory.mktemp("sheet-cache"),
        SceneConfig(voxel_size_m=0.04, accuracy_points=2000),
    )
    scene, _ = cache.get_or_build(path)
    return SceneEnvironment(scene)


@pytest.mark.parametrize("which", ["sheet", "slab"])
def test_the_depth_from_the_grid_bounds_equals_the_exact_sdf_everywhere(
    sheet_env, slab_env, which, monkeypatch
):
    """`raise_to_exact_depth` (AABB distances, the grid's corner bounds, winding numbers only
    where both signs fit) gives each frame the depth the exact SDF of every point gives, on
    points scattered within 6 cm of the surfaces (every frame some inside, some out), and it
    asks for far fewer winding numbers than points."""
    from models.skinned_metrics import _exact, corner_bounds, raise_to_exact_depth

    env = sheet_env if which == "sheet" else slab_env
    scene = env.scene
    mesh = trimesh.Trimesh(np.asarray(scene.vertices), np.asarray(scene.faces))
    frames, per = 40, 500
    rng = np.random.default_rng(2)
    surf = mesh.sample(frames * per, seed=3).reshape(frames, per, 3)
    pts = surf + rng.normal(0, 0.025, surf.shape)
    pts[..., 1] = np.maximum(pts[..., 1], 0.01)
    flat = pts.reshape(-1, 3)
    frame_of = np.repeat(np.arange(frames), per)
    sd = _exact(scene)
    d, sheet = sd.unsigned(flat)
    occ = sd.occupied(flat)
    f = sd.combine(d, sheet, occ, flat[:, 1])
    g = sd.combine(d, np.zeros_like(sheet), occ, flat[:, 1])  # without the sheets' thickness
    lo, hi = corner_bounds(scene, sd, flat, sd.sheet_distance(flat))
    assert ((lo <= g) & (g <= hi)).all()
    exact = np.zeros(frames)
    np.maximum.at(exact, frame_of, np.maximum(-f, 0.0))
    asked = []
    occupied = type(sd).occupied
    monkeypatch.setattr(
        type(sd), "occupied", lambda self, p: asked.append(len(p)) or occupied(self, p)
    )
    depth = np.zeros(frames)
    raise_to_exact_depth(env, flat, frame_of, depth)
    assert (exact > 0.005).mean() > 0.5 and exact.max() > 0.02
    np.testing.assert_array_equal(depth, exact)
    assert sum(asked) < 0.25 * len(flat)
