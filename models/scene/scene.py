"""A loaded scene, as a job uses it: the SDF grid (memory-mapped), floor, walkable maps, mesh,
BPS basis, and the queries (SDF, start validation, suggestive paths, BPS features)."""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from models.scene.bps import BpsEncoder
from models.scene.config import SceneConfig
from models.scene.grid import GridSpec, OpenFloor, SdfGrid
from models.scene.path import PathPlanner, SuggestivePath
from models.scene.surfaces import Surfaces
from models.scene.walkable import Floor, WalkableMap

if TYPE_CHECKING:
    import torch
    import trimesh


def open_floor(meta: dict) -> OpenFloor | None:
    """The open floor a scene stands on, or None for a room shell (outside it is solid).

    Every scene without an enclosure part (a room shell, see `parts.py`) stands on an open
    floor: furniture on an implicit floor, or a mesh floor with no shell around it; the floor
    plane continues beyond the mesh's bounds (see `grid.py`)."""
    if meta.get("parts", {}).get("enclosure", 0) > 0:
        return None
    lo, hi = meta["bounds"]
    return OpenFloor(
        float(meta["floor"]["y"]), (float(lo[0]), float(lo[2])), (float(hi[0]), float(hi[2]))
    )


class Scene:
    """Read-only view of one cache entry; arrays stay memory-mapped until a query needs them."""

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict, config: SceneConfig) -> None:
        self.arrays, self.meta, self.config = arrays, meta, config
        self.key: str = meta["key"]
        g = meta["grid"]
        self.spec = GridSpec(tuple(g["origin"]), float(g["voxel"]), tuple(g["shape"]))
        self.floor = Floor(**meta["floor"])
        self.open_floor = open_floor(meta)
        self.grid = SdfGrid(arrays["sdf"], self.spec, self.open_floor)
        self.bps_basis: np.ndarray = arrays["bps_basis"]
        self._walk: dict[float, WalkableMap] = {}

    # ----------------------------------------------------------------- geometry
    @property
    def vertices(self) -> np.ndarray:
        return self.arrays["vertices"]

    @property
    def faces(self) -> np.ndarray:
        return self.arrays["faces"]

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        import trimesh  # only callers that draw or export the mesh pay its import

        return trimesh.Trimesh(np.asarray(self.vertices), np.asarray(self.faces), process=False)

    # ----------------------------------------------------------------- queries
    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        """Differentiable signed distance (m) at torch points [..., 3]."""
        return self.grid.query(points)

    def sdf_numpy(self, points: np.ndarray) -> np.ndarray:
        return self.grid.sample(points)

    def walkable(self, radius: float | None = None) -> WalkableMap:
        r = self.config.body_radius_m if radius is None else float(radius)
        if r not in self._walk:
            self._walk[r] = WalkableMap(self.grid, self.floor, r, self.config)
        return self._walk[r]

    def validate_start(self, position, radius: float | None = None) -> np.ndarray:
        """Floor position [x, y, z] for a start (x, z) / (x, y, z); raises `InvalidStart`."""
        return self.walkable(radius).validate_start(position)

    @cached_property
    def planner(self) -> PathPlanner:
        return PathPlanner(self.grid, self.floor, self.config, self.surfaces)

    def end_effector_path(
        self,
        start,
        goal,
        n_frames: int,
        body_height_m: float = 1.70,
        clearance: float | None = None,
    ) -> SuggestivePath:
        """3D suggestive path [n_frames, 3]; raises `Unreachable` with a reason."""
        return self.planner.end_effector_path(
            np.asarray(start), np.asarray(goal), n_frames, body_height_m, clearance
        )

    def root_path(self, start, goal, n_frames: int, radius: float | None = None):
        """2D root path on the walkable map (y = floor), [n_frames, 3]."""
        return self.planner.root_path(
            self.walkable(radius), np.asarray(start), np.asarray(goal), n_frames
        )

    @cached_property
    def bps(self) -> BpsEncoder:
        return BpsEncoder(
            self.bps_basis, self.vertices, self.faces, self.floor, self.open_floor, self.surfaces
        )

    @cached_property
    def surfaces(self) -> Surfaces:
        """The triangles' AABB tree, shared by the BPS features and the planner's sight lines."""
        thin_half = 0.5 * max(self.config.thin_thickness_m, self.spec.voxel)  # as in sdf.py
        return Surfaces(self.vertices, self.faces, self.arrays["face_kind"], thin_half)

    def bps_features(self, path: np.ndarray, n_samples: int | None = None) -> np.ndarray:
        """[n_samples, n_basis] distances (m) from the basis placed along `path` to the scene."""
        return self.bps.features(np.asarray(path), n_samples or self.config.bps_path_samples)
