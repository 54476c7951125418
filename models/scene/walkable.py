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

Open floor: a scene that is not a room shell stands on a floor that continues beyond the mesh
(`grid.OpenFloor`); the walkable map treats the lattice's surroundings, up to
`open_floor_extent_m`, as free floor (see `WalkableMap`).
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
    """Walkable cells on the grid's (x, z) lattice for a capsule of radius `radius`.

    On an open floor (`grid.open_floor`, every scene but a room shell) the floor continues
    beyond the lattice for `open_floor_extent_m`: there a start is on free floor, the capsule
    clearance is extended like the SDF (the border's value plus the distance to the lattice, at
    most the capsule's bottom height above the floor), and `extended` pads the map with such
    cells so that the root path can be planned there.
    """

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
            if grid.open_floor is not None:  # the floor plane continues beyond the mesh
                self.support |= grid.open_floor.off_mesh(xx, zz)
        self.walkable = self.support & (self.clearance >= radius)
        self.xs, self.zs = xs, zs
        self.voxel = h
        self.lo_y = lo_y
        self.extent = config.open_floor_extent_m if grid.open_floor is not None else 0.0
        self._base = self  # the grid's own lattice (`extended` copies point back to it)

    def _plane(self, xx: np.ndarray, zz: np.ndarray, y: float) -> np.ndarray:
        pts = np.stack([xx, np.full_like(xx, y), zz], axis=-1)
        return self.grid.sample(pts)

    @property
    def open(self) -> bool:
        return self.grid.open_floor is not None

    def beyond(self, x, z) -> np.ndarray:
        """Horizontal distance (m) from (x, z) to the grid's lattice (0 on it)."""
        b = self._base
        x, z = np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64)
        dx = np.maximum(np.maximum(b.xs[0] - x, x - b.xs[-1]), 0.0)
        dz = np.maximum(np.maximum(b.zs[0] - z, z - b.zs[-1]), 0.0)
        return np.hypot(dx, dz)

    def in_scene(self, x, z) -> np.ndarray:
        """Whether (x, z) is on the lattice or within the open floor's extent beyond it."""
        return self.beyond(x, z) <= self.extent + 1e-9

    def cell(self, x: float, z: float) -> tuple[int, int] | None:
        """Nearest lattice cell of (x, z), or None outside the lattice."""
        i = round((x - self.xs[0]) / self.voxel)
        k = round((z - self.zs[0]) / self.voxel)
        if 0 <= i < len(self.xs) and 0 <= k < len(self.zs):
            return i, k
        return None

    def _bilinear(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear clearance at (x, z) clamped onto this lattice, and whether it was on it."""
        h = self.voxel
        u, v = (x - self.xs[0]) / h, (z - self.zs[0]) / h
        nx, nz = self.clearance.shape
        inside = (u >= 0) & (u <= nx - 1) & (v >= 0) & (v <= nz - 1)
        u, v = np.clip(u, 0, nx - 1), np.clip(v, 0, nz - 1)
        i = np.clip(np.floor(u), 0, nx - 2).astype(np.int64)
        k = np.clip(np.floor(v), 0, nz - 2).astype(np.int64)
        fu, fv = u - i, v - k
        c = self.clearance
        out = (
            c[i, k] * (1 - fu) * (1 - fv)
            + c[i + 1, k] * fu * (1 - fv)
            + c[i, k + 1] * (1 - fu) * fv
            + c[i + 1, k + 1] * fu * fv
        )
        return out, inside

    def clearance_at(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Bilinear capsule clearance at (x, z) (meters). Beyond the lattice: on an open floor
        within its extent, the grid border's value extended like the SDF; elsewhere -inf."""
        x, z = np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64)
        out, inside = self._bilinear(x, z)
        if not self.open:
            return np.where(inside, out, -np.inf)
        base = self._base
        m, _ = base._bilinear(x, z)
        d = base.beyond(x, z)
        ext = np.minimum(m + np.where(m >= 0, 1.0, -1.0) * d, self.lo_y - self.floor.y)
        ext = np.where(d <= self.extent + 1e-9, ext, -np.inf)
        return np.where(inside, out, ext)

    def extended(self, points, margin: float, align: int = 1) -> "WalkableMap":
        """This map padded with open-floor cells to cover the (x, z) `points` plus `margin`
        (within the open floor's extent); pads are multiples of `align` cells, so that a
        subsampled lattice keeps its nodes. Itself if nothing is missing or the floor is not
        open."""
        base = self._base
        if not self.open:
            return self
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        first = np.array([base.xs[0], base.zs[0]])
        last = np.array([base.xs[-1], base.zs[-1]])
        lo = np.maximum(pts.min(0) - margin, first - self.extent)
        hi = np.minimum(pts.max(0) + margin, last + self.extent)
        h = self.voxel
        n_lo = np.maximum(np.ceil((first - lo) / h - 1e-9), 0).astype(np.int64)
        n_hi = np.maximum(np.ceil((hi - last) / h - 1e-9), 0).astype(np.int64)
        n_lo, n_hi = -(-n_lo // align) * align, -(-n_hi // align) * align
        if not (n_lo.any() or n_hi.any()):
            return base
        nx, nz = base.clearance.shape
        xs = base.xs[0] + h * np.arange(-n_lo[0], nx + n_hi[0])
        zs = base.zs[0] + h * np.arange(-n_lo[1], nz + n_hi[1])
        xx, zz = np.meshgrid(xs, zs, indexing="ij")
        clearance = base.clearance_at(xx, zz).astype(np.float32)  # the pads
        support = np.ones(clearance.shape, dtype=bool)
        core = np.s_[n_lo[0] : n_lo[0] + nx, n_lo[1] : n_lo[1] + nz]
        clearance[core], support[core] = base.clearance, base.support
        out = object.__new__(WalkableMap)
        out.__dict__.update(base.__dict__)
        out.xs, out.zs, out.clearance, out.support = xs, zs, clearance, support
        out.walkable = support & (clearance >= self.radius)
        return out

    def validate_start(self, position: tuple[float, ...]) -> np.ndarray:
        """Resolve a start (x, z) or (x, y, z) to a floor position, or raise `InvalidStart`.

        y may be omitted (the floor height is used); a given y must be within the step height of
        the floor. On an open floor, a start beyond the grid (within the open floor's extent)
        stands on free floor.
        """
        x, z = float(position[0]), float(position[-1])
        y = float(position[1]) if len(position) == 3 else self.floor.y
        where = f"start ({x:.2f}, {z:.2f})"
        if not self.in_scene(x, z):
            raise InvalidStart(f"{where} is outside the scene", reason="outside_scene")
        if abs(y - self.floor.y) > self.config.step_height_m:
            raise InvalidStart(
                f"{where} has y = {y:.2f} m but the floor is at y = {self.floor.y:.2f} m",
                reason="no_floor",
            )
        cell = self.cell(x, z)  # None: beyond the lattice, on the open floor
        if cell is not None and not self.support[cell]:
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
