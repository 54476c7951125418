"""SDF grid: part classes, room-shell signs, accuracy against libigl, the differentiable query
(values, finite-difference gradients, outside the grid), automatic coarsening."""

import igl
import numpy as np
import pytest
import torch

from models.scene.config import SceneConfig
from models.scene.grid import GridSpec, SdfGrid
from models.scene.parts import PartKind, classify_parts
from models.scene.sdf import SignedDistance, grid_spec
from models.scene.walkable import Floor

from .conftest import CABINET, CRATE, CURTAIN_X, ROOM, TABLE, room_parts


def test_part_classes_of_the_room():
    parts = room_parts()
    v = np.concatenate([p.vertices for p in parts])
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    f = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)])
    result = classify_parts(v, f, SceneConfig())
    # shell, table, inverted cabinet, crate outer, crate cavity (inverted, inside), curtain
    assert result.counts() == {"solid": 2, "flipped": 1, "enclosure": 1, "thin": 1, "cavity": 1}
    kind_of = {
        int(result.label[o]): PartKind(result.kind[result.label[o]])
        for o in np.cumsum([0] + [len(p.faces) for p in parts[:-1]])
    }
    assert list(kind_of.values()) == [
        PartKind.ENCLOSURE,
        PartKind.SOLID,
        PartKind.FLIPPED,
        PartKind.SOLID,
        PartKind.CAVITY,
        PartKind.THIN,
    ]


def test_room_interior_is_free_and_furniture_solid(room_scene):
    q = np.array(
        [
            [0.0, 1.5, 0.0],  # room air above the table
            [-1.0, 1.0, -1.0],  # room air
            TABLE[0],  # inside the table
            CABINET[0],  # inside the inverted-normal cabinet
            [ROOM[0] / 2 + 0.1, 1.0, 0.0],  # behind a wall: outside the room is solid
            [0.0, -0.1, 0.0],  # under the floor
            [CURTAIN_X, 1.0, 1.0],  # on the single-sided curtain: a thin slab
            [CURTAIN_X - 0.3, 1.0, 1.0],  # 0.3 m in front of it
        ]
    )
    d = room_scene.sdf_numpy(q)
    assert d[0] > 0.6 and d[1] > 0.4
    assert d[2] < -0.3 and d[3] < -0.25
    assert d[4] < -0.05 and d[5] < -0.05
    # the sheet is a slab of max(2 cm, one voxel) = 8 cm here, so the grid resolves it
    assert d[6] < 0.005
    assert d[7] == pytest.approx(0.3 - 0.04, abs=0.03)
    # what the issue warns about: libigl's plain winding-number sign calls the room air solid
    sd = igl.signed_distance(
        q[:2],
        np.asarray(room_scene.vertices, np.float64),
        np.asarray(room_scene.faces, np.int64),
        sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER,
    )[0]
    assert np.all(sd < 0)


def test_sheet_is_a_thin_slab():
    parts = room_parts()
    sheet = parts[-1]
    config = SceneConfig()
    classes = classify_parts(np.asarray(sheet.vertices), np.asarray(sheet.faces), config)
    sd = SignedDistance(np.asarray(sheet.vertices), classes, Floor(-5.0, "mesh", 1.0), config)
    q = np.array([[CURTAIN_X, 1.0, 1.0], [CURTAIN_X + 0.005, 1.0, 1.0], [CURTAIN_X - 0.2, 1, 1]])
    np.testing.assert_allclose(sd(q), [-0.01, -0.005, 0.19], atol=1e-6)


def test_the_cached_trees_answer_as_libigls_one_shot_calls():
    """SignedDistance builds its AABB tree and winding-number hierarchies once and keeps them;
    the answers are libigl's one-shot calls' (which rebuild them on every call), bit for bit."""
    parts = room_parts()
    v = np.concatenate([p.vertices for p in parts])
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    f = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)])
    config = SceneConfig()
    sd = SignedDistance(v, classify_parts(v, f, config), Floor(0.0, "mesh", 1.0), config)
    q = np.random.default_rng(0).uniform(v.min(0) - 0.2, v.max(0) + 0.2, (2000, 3))
    d2, idx, _ = igl.point_mesh_squared_distance(q, sd.v, sd.faces)
    d, thin = sd.unsigned(q)
    np.testing.assert_array_equal(d, np.sqrt(d2))
    np.testing.assert_array_equal(thin, sd.thin[idx])
    occ = (igl.fast_winding_number(sd.v, sd.solid, q) > 0.5) | (
        igl.fast_winding_number(sd.v, sd.encl, q) > -0.5
    )
    np.testing.assert_array_equal(sd.occupied(q), occ)
    trees = dict(sd._trees)
    assert set(trees) == {"aabb", "solid", "encl"}
    sd(q[:10])
    assert all(sd._trees[k] is t for k, t in trees.items())  # built once, reused


def test_sealed_cavity_is_free_space_but_crate_walls_solid(room_scene):
    center = np.asarray(CRATE[0])
    wall = center + np.array([0.0, 0.0, 0.42])  # between the 0.35 cavity and the 0.5 outer face
    d = room_scene.sdf_numpy(np.stack([center, wall]))
    assert d[0] > 0.25 and d[1] < 0


def test_grid_matches_libigl_on_a_watertight_sphere(sphere_scene):
    scene, sphere = sphere_scene
    acc = scene.meta["accuracy"]
    assert acc["points"] > 1000
    # trilinear error peaks at the kinks of the field (the sphere's center, the crease where it
    # meets the implicit floor): about half a voxel
    assert acc["vs_exact_rms_m"] < 0.004 and acc["vs_exact_max_m"] < 0.6 * scene.spec.voxel
    assert acc["vs_libigl_magnitude_rms_m"] < 0.004
    assert acc["vs_libigl_sign_agreement"] > 0.99
    rng = np.random.default_rng(3)
    direction = rng.normal(size=(4000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    # within the exact band (0.25 m) of the surface; farther out the grid is upsampled from a
    # 2x coarser exact lattice and the accuracy figures above include that
    p = np.array([0, 0.5, 0]) + direction * rng.uniform(0.25, 0.75, size=(4000, 1))
    p = p[p[:, 1] > 0.3]
    exact = igl.signed_distance(p, sphere.vertices, sphere.faces.astype(np.int64))[0]
    assert scene.floor.kind == "implicit" and scene.floor.y == pytest.approx(0.0, abs=1e-4)
    exact = np.minimum(exact, p[:, 1] - scene.floor.y)  # the implicit floor is an obstacle
    err = scene.sdf_numpy(p) - exact
    assert np.sqrt(np.mean(err**2)) < 0.004 and np.abs(err).max() < 0.6 * scene.spec.voxel


def test_torch_query_equals_numpy_and_gradient_matches_finite_differences(room_scene):
    spec = room_scene.spec
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(spec.origin), spec.upper
    p = rng.uniform(lo - 0.5, hi + 0.5, size=(3000, 3))  # some outside the grid box
    # keep points 2 eps away from cell faces, where trilinear is not differentiable
    eps = 1e-3
    frac = ((p - lo) / spec.voxel) % 1.0
    safe = np.all((frac > 2 * eps / spec.voxel) & (frac < 1 - 2 * eps / spec.voxel), axis=1)
    p = p[safe]
    assert (~spec.contains(p)).sum() > 100  # outside points are part of the check
    t = torch.tensor(p, dtype=torch.float64, requires_grad=True)
    val = room_scene.sdf(t)
    val.sum().backward()
    np.testing.assert_allclose(val.detach().numpy(), room_scene.sdf_numpy(p), atol=1e-5)
    fd = np.stack(
        [
            (room_scene.sdf_numpy(p + eps * e) - room_scene.sdf_numpy(p - eps * e)) / (2 * eps)
            for e in np.eye(3)
        ],
        axis=1,
    )
    grad = t.grad.numpy()
    on_box_face = np.any(np.abs(p - lo) < 2 * eps, axis=1) | np.any(np.abs(p - hi) < 2 * eps, 1)
    ok = ~on_box_face
    np.testing.assert_allclose(grad[ok], fd[ok], atol=2e-2)
    assert np.median(np.abs(grad[ok] - fd[ok])) < 1e-3


def test_gradient_points_along_the_sphere_normal(sphere_scene):
    scene, _ = sphere_scene
    rng = np.random.default_rng(1)
    direction = rng.normal(size=(500, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    direction = direction[direction[:, 1] > 0]
    p = np.array([0, 0.5, 0]) + direction * 0.7
    t = torch.tensor(p, dtype=torch.float32, requires_grad=True)
    scene.sdf(t).sum().backward()
    g = t.grad.numpy()
    cos = np.sum(g * direction, axis=1) / np.linalg.norm(g, axis=1)
    assert np.all(cos > 0.98)
    assert np.allclose(np.linalg.norm(g, axis=1), 1.0, atol=0.05)  # an SDF has |grad| = 1


def test_outside_the_grid_the_field_extends_with_the_distance_to_the_box():
    spec = GridSpec(origin=(0.0, 0.0, 0.0), voxel=0.1, shape=(11, 11, 11))
    pts = spec.points()
    values = (pts[:, 0] - 0.5).reshape(spec.shape).astype(np.float32)  # half-space x < 0.5 solid
    grid = SdfGrid(values, spec)
    q = np.array([[2.0, 0.5, 0.5], [-1.0, 0.5, 0.5], [0.7, 0.5, 3.0]])
    np.testing.assert_allclose(grid.sample(q), [0.5 + 1.0, -0.5 - 1.0, 0.2 + 2.0], atol=1e-5)
    t = torch.tensor(q, requires_grad=True)
    grid.query(t).sum().backward()
    np.testing.assert_allclose(t.grad.numpy(), [[1, 0, 0], [1, 0, 0], [1, 0, 1]], atol=1e-5)
    with pytest.raises(RuntimeError):  # first-order only: double backward is refused loudly
        t2 = torch.tensor(q, requires_grad=True)
        (g,) = torch.autograd.grad(grid.query(t2).sum(), t2, create_graph=True)
        g.sum().backward()


def test_large_scenes_get_a_coarser_voxel_within_the_cell_cap():
    v = np.array([[0.0, 0.0, 0.0], [90.0, 20.0, 80.0]])
    config = SceneConfig(max_grid_cells=1_000_000)
    spec, coarsened = grid_spec(v, Floor(0.0, "mesh", 1.0), config)
    assert coarsened and spec.voxel > config.voxel_size_m
    assert np.prod(spec.shape) <= config.max_grid_cells
    spec2, coarsened2 = grid_spec(v[:, :] * 0.02, Floor(0.0, "mesh", 1.0), config)
    assert not coarsened2 and spec2.voxel == config.voxel_size_m
