"""Floor height and the 2D walkable map used to place and validate start positions.

Floor: the lowest height bin (`floor_bin_m`) whose upward-facing triangles (oriented normal y >=
`floor_normal_min_y`; thin sheets count either way up) cover at least `floor_min_coverage` of the
scene footprint and at least `floor_min_area_m2` (a room's floor, not a sofa seat, a table top or
a bookshelf's base plank); its height is the area-weighted mean of those triangles. A scene with
no such surface (a free-standing sofa, a chair, a kitchen corner without a floor mesh) stands on
an implicit floor plane at its lowest vertex;
that plane is added to the SDF as a half-space obstacle and the grid gets a horizontal border so
that a character can stand next to the object.

Walkable map: the character is a vertical capsule of radius r whose axis runs from
`floor + step_height + r` to `floor + body_height - r`. A cell (x, z) is walkable when there is
floor under it and the capsule fits: min over the axis of the SDF >= r (the distance from a
segment to the obstacles is the minimum of the distance field along it). Obstacles lower than the
step height (rugs, thresholds) are stepped over. One floor level: multi-storey scenes (stairs,
ramps of the recast meshes) are walkable only at the detected floor level.
"""

from dataclasses import dataclass

import numpy as np

from models.scene.config import SceneConfig
from models.scene.errors import InvalidStart
from models.scene.grid import SdfGrid
from models.scene.parts import PartKind, Parts


@dataclass(frozen=True)
class Floor:
    y: float
    kind: str  # "mesh" (a floor surface was found) or "implicit" (plane under the lowest point)
    coverage: float  # upward-facing area of the floor bin / scene footprint


def detect_floor(vertices: np.ndarray, parts: Parts, config: SceneConfig) -> Floor:
    """Find the floor height (see the module docstring)."""
    tri = vertices[parts.faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(normal, axis=1)
    ny = normal[:, 1] / np.maximum(area2, 1e-30)
    ny = np.where(parts.face_kind() == PartKind.THIN, np.abs(ny), ny)
    up = ny >= config.floor_normal_min_y
    lo, hi = vertices.min(0), vertices.max(0)
    footprint = max((hi[0] - lo[0]) * (hi[2] - lo[2]), 1e-12)
    if up.any():
        y = tri[up, :, 1].mean(1)
        area = area2[up] / 2
        bins = np.floor((y - lo[1]) / config.floor_bin_m).astype(np.int64)
        per_bin = np.bincount(bins, weights=area)
        need = max(config.floor_min_coverage * footprint, config.floor_min_area_m2)
        ok = np.flatnonzero(per_bin >= need)
        if len(ok):
            sel = bins == ok[0]
            y_floor = float(np.average(y[sel], weights=area[sel]))
            return Floor(y=y_floor, kind="mesh", coverage=float(per_bin[ok[0]] / footprint))
    return Floor(y=float(lo[1]), kind="implicit", coverage=0.0)


class WalkableMap:
    """Walkable cells on the grid's (x, z) lattice for a capsule of radius `radius`."""

    def __init__(self, grid: SdfGrid, floor: Floor, radius: float, config: SceneConfig) -> None:
        self.grid, self.floor, self.radius, self.config = grid, floor, radius, config
        spec = grid.spec
        h, y0 = spec.voxel, spec.origin[1]
        lo_y = floor.y + config.step_height_m + radius
        hi_y = max(floor.y + config.body_height_m - radius, lo_y)
        vals = grid.values
        j0 = int(np.clip(np.ceil((lo_y - y0) / h), 0, spec.shape[1] - 1))
        j1 = int(np.clip(np.floor((hi_y - y0) / h), j0, spec.shape[1] - 1))
        column = np.asarray(vals[:, j0 : j1 + 1, :], dtype=np.float32).min(axis=1)
        xs = spec.origin[0] + h * np.arange(spec.shape[0])
        zs = spec.origin[2] + h * np.arange(spec.shape[2])
        xx, zz = np.meshgrid(xs, zs, indexing="ij")
        ends = [self._plane(xx, zz, y) for y in (lo_y, hi_y)]
        self.clearance = np.minimum(column, np.minimum(*ends))  # [nx, nz] meters
        if floor.kind == "implicit":
            self.support = np.ones_like(self.clearance, dtype=bool)
        else:
            at = self._plane(xx, zz, floor.y)
            below = self._plane(xx, zz, floor.y - h)
            self.support = (np.abs(at) <= 1.5 * h) | (below < 0)
        self.walkable = self.support & (self.clearance >= radius)
        self.xs, self.zs = xs, zs

    def _plane(self, xx: np.ndarray, zz: np.ndarray, y: float) -> np.ndarray:
        pts = np.stack([xx, np.full_like(xx, y), zz], axis=-1)
        return self.grid.sample(pts)

    def cell(self, x: float, z: float) -> tuple[int, int] | None:
        """Nearest lattice cell of (x, z), or None outside the grid."""
        spec = self.grid.spec
        i = round((x - spec.origin[0]) / spec.voxel)
        k = round((z - spec.origin[2]) / spec.voxel)
        if 0 <= i < spec.shape[0] and 0 <= k < spec.shape[2]:
            return i, k
        return None

    def clearance_at(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Bilinear capsule clearance at (x, z) (meters; outside the lattice: -inf)."""
        h = self.grid.spec.voxel
        u = (np.asarray(x, dtype=np.float64) - self.xs[0]) / h
        v = (np.asarray(z, dtype=np.float64) - self.zs[0]) / h
        nx, nz = self.clearance.shape
        inside = (u >= 0) & (u <= nx - 1) & (v >= 0) & (v <= nz - 1)
        i = np.clip(np.floor(u), 0, nx - 2).astype(np.int64)
        k = np.clip(np.floor(v), 0, nz - 2).astype(np.int64)
        fu, fv = np.clip(u - i, 0, 1), np.clip(v - k, 0, 1)
        c = self.clearance
        out = (c[i, k] * (1 - fu) * (1 - fv) + c[i + 1, k] * fu * (1 - fv)
               + c[i, k + 1] * (1 - fu) * fv + c[i + 1, k + 1] * fu * fv)
        return np.where(inside, out, -np.inf)

    def validate_start(self, position: tuple[float, ...]) -> np.ndarray:
        """Resolve a start (x, z) or (x, y, z) to a floor position, or raise `InvalidStart`.

        y may be omitted (the floor height is used); a given y must be within the step height of
        the floor.
        """
        x, z = float(position[0]), float(position[-1])
        y = float(position[1]) if len(position) == 3 else self.floor.y
        where = f"start ({x:.2f}, {z:.2f})"
        cell = self.cell(x, z)
        if cell is None:
            raise InvalidStart(f"{where} is outside the scene", reason="outside_scene")
        if abs(y - self.floor.y) > self.config.step_height_m:
            raise InvalidStart(
                f"{where} has y = {y:.2f} m but the floor is at y = {self.floor.y:.2f} m",
                reason="no_floor",
            )
        if not self.support[cell]:
            raise InvalidStart(f"{where} has no floor under it", reason="no_floor")
        clearance = float(self.clearance_at(np.array([x]), np.array([z]))[0])
        if clearance < 0:
            raise InvalidStart(
                f"{where} is inside an obstacle ({-clearance:.2f} m deep)", reason="inside_obstacle"
            )
        if clearance < self.radius:
            raise InvalidStart(
                f"{where} is {clearance:.2f} m from an obstacle; a character of radius "
                f"{self.radius:.2f} m needs more room",
                reason="too_close",
            )
        return np.array([x, self.floor.y, z])
