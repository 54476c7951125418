"""BPS: a fixed seeded basis in a ball, features [n_samples, n_basis] against analytic distances."""

import numpy as np
import pytest
import trimesh

from models.scene.bps import bps_basis, resample_polyline
from models.scene.cache import SceneCache


def test_basis_is_seeded_uniform_in_the_ball():
    a, b = bps_basis(256, 1.0, seed=0), bps_basis(256, 1.0, seed=0)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (256, 3) and a.dtype == np.float32
    assert not np.array_equal(a, bps_basis(256, 1.0, seed=1))
    r = np.linalg.norm(bps_basis(20_000, 1.0, seed=2), axis=1)
    assert r.max() <= 1.0
    # uniform in volume: P(r < 0.5) = 1/8
    assert np.mean(r < 0.5) == pytest.approx(0.125, abs=0.01)


def test_resample_polyline_is_even_by_arc_length():
    poly = np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 3]])
    out = resample_polyline(poly, 5)
    np.testing.assert_allclose(out, [[0, 0, 0], [1, 0, 0], [1, 0, 1], [1, 0, 2], [1, 0, 3]])


def test_features_are_distances_to_the_scene(tmp_path, fast_config):
    """A 1 m box standing on an implicit floor: distance = min(box distance, height)."""
    half = np.array([0.5, 0.5, 0.5])
    center = np.array([0.0, 0.5, 0.0])
    path = tmp_path / "cube.stl"
    trimesh.creation.box(extents=2 * half).apply_translation(center).export(path)
    scene, _ = SceneCache.local(tmp_path / "cache", fast_config).get_or_build(path)
    track = np.array([[-1.5, 1.0, -1.0], [1.5, 1.0, -1.0]])
    feats = scene.bps_features(track, n_samples=6)
    assert feats.shape == (6, fast_config.bps_points) and feats.dtype == np.float32
    centers = resample_polyline(track, 6)
    pts = centers[:, None, :] + scene.bps_basis[None]
    q = np.abs(pts - center) - half  # exact box distance (outside: norm of positive part)
    box = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
    expected = np.minimum(np.abs(box), np.abs(pts[..., 1] - scene.floor.y))
    np.testing.assert_allclose(feats, expected, atol=1e-5)
