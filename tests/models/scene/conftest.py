"""Generated scene fixtures (never third-party data): a furnished room shell and small objects.

The room mimics the real uploads' problems: the shell is a closed box with normals facing
*into* the room, a table with outward normals, a cabinet with inverted normals, a single-sided
curtain sheet, and a hollow sealed crate (a cavity no path can enter).
"""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.scene.ingest import ingest

ROOM = (4.0, 2.5, 4.0)  # x, y, z extents; floor at y = 0, centered on x = z = 0
TABLE = ((0.0, 0.4, 0.0), (1.0, 0.8, 1.0))  # center, extents
CABINET = ((-1.5, 0.5, 1.5), (0.6, 1.0, 0.6))
CRATE = ((1.3, 0.5, -1.3), (1.0, 1.0, 1.0))  # outer; cavity 0.7 m inside
CURTAIN_X = 1.9  # a sheet in the plane x = 1.9, z in [0.5, 1.8], y in [0.1, 2.2]


def box(center, extents) -> trimesh.Trimesh:
    move = trimesh.transformations.translation_matrix(center)
    return trimesh.creation.box(extents=extents, transform=move)


def inverted(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)


def room_parts() -> list[trimesh.Trimesh]:
    shell = inverted(box((0, ROOM[1] / 2, 0), ROOM))
    table = box(*TABLE)
    cabinet = inverted(box(*CABINET))
    crate_outer = box(*CRATE)
    crate_cavity = inverted(box(CRATE[0], (0.7, 0.7, 0.7)))
    curtain = trimesh.Trimesh(
        [
            [CURTAIN_X, 0.1, 0.5],
            [CURTAIN_X, 0.1, 1.8],
            [CURTAIN_X, 2.2, 1.8],
            [CURTAIN_X, 2.2, 0.5],
        ],
        [[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    return [shell, table, cabinet, crate_outer, crate_cavity, curtain]


def room_mesh() -> trimesh.Trimesh:
    return trimesh.util.concatenate(room_parts())


@pytest.fixture(scope="session")
def fast_config() -> SceneConfig:
    """A coarse, quick configuration for tests (8 cm voxels, fewer accuracy points)."""
    return SceneConfig(voxel_size_m=0.08, accuracy_points=3000, path_voxel_m=0.08)


@pytest.fixture(scope="session")
def room_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("room") / "room.glb"
    room_mesh().export(path)
    return path


@pytest.fixture(scope="session")
def room_scene(room_file, fast_config, tmp_path_factory):
    cache = SceneCache.local(tmp_path_factory.mktemp("room-cache"), fast_config)
    scene, hit = cache.get_or_build(room_file)
    assert not hit
    return scene


@pytest.fixture(scope="session")
def sphere_scene(tmp_path_factory):
    """A watertight sphere (r = 0.5 m) standing on an implicit floor, 5 cm voxels."""
    config = SceneConfig(voxel_size_m=0.05, accuracy_points=3000, implicit_floor_pad_m=0.3)
    path = tmp_path_factory.mktemp("sphere") / "sphere.ply"
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    sphere.apply_translation([0, 0.5, 0])
    sphere.export(path)
    cache = SceneCache.local(tmp_path_factory.mktemp("sphere-cache"), config)
    scene, _ = cache.get_or_build(path)
    return scene, sphere


@pytest.fixture()
def box_file(tmp_path) -> Path:
    path = tmp_path / "box.obj"
    box((0, 0.25, 0), (1.0, 0.5, 0.6)).export(path)
    return path


@pytest.fixture()
def box_key(box_file, fast_config) -> str:
    return ingest(box_file, fast_config).key


def random_points(lo, hi, n, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))
