"""The SDF grid as a queryable field: trilinear lookup in numpy and a differentiable torch query.

Grid point (i, j, k) sits at `origin + voxel * (i, j, k)`; values are stored [nx, ny, nz]
(x-major), float16 on disk. Outside the grid box the field is extended by the distance to the
box: f(p) = f(c) + sign(f(c)) * |p - c| with c the nearest box point, so free space stays free
and grows away from the scene, a solid border (the outside of a room shell) stays solid, and the
gradient points away from / into the box as it should.

Open floor: a scene that is not a room shell stands on an open floor plane (`OpenFloor`). Where
(x, z) lies outside the mesh's horizontal bounds (the grid's border and everything beyond it),
the field is additionally bounded above by the height above that plane: f(p) = min(f, y -
floor), so free space beyond the grid stays free up to the floor and below it is solid, as
inside the grid of a scene on an implicit floor (whose grid holds the same half-space).

The torch query (`models/scene/grid_query.py`, imported on the first query: the API process
loads scenes without importing torch) is a custom autograd function: one gather of the 8 corner
values gives both the trilinear value and its exact (piecewise-linear-cell) gradient, which
backward only scales; cheaper than `grid_sample` forward + backward. It is first-order only
(double backward raises).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

_CORNERS = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])


@dataclass(frozen=True)
class GridSpec:
    origin: tuple[float, float, float]
    voxel: float
    shape: tuple[int, int, int]

    def points(self) -> np.ndarray:
        """All grid points, [nx * ny * nz, 3] float64, x-major like the value array."""
        axes = [self.origin[d] + self.voxel * np.arange(self.shape[d]) for d in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.origin) + self.voxel * (np.asarray(self.shape) - 1)

    def contains(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        return np.all((p >= np.asarray(self.origin) - 1e-9) & (p <= self.upper + 1e-9), axis=-1)


@dataclass(frozen=True)
class OpenFloor:
    """The floor plane y a scene stands on, continuing beyond the mesh: outside the mesh's
    horizontal bounds (x in lo[0]..hi[0], z in lo[1]..hi[1]) the SDF is at most y_p - y."""

    y: float
    lo: tuple[float, float]  # (x, z) of the mesh bounds
    hi: tuple[float, float]

    def off_mesh(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        return (x < self.lo[0]) | (x > self.hi[0]) | (z < self.lo[1]) | (z > self.hi[1])


class SdfGrid:
    """Signed distance field on a regular grid (meters; negative inside obstacles)."""

    def __init__(
        self, values: np.ndarray, spec: GridSpec, open_floor: OpenFloor | None = None
    ) -> None:
        if values.shape != tuple(spec.shape):
            raise ValueError(f"grid values {values.shape} do not match spec {spec.shape}")
        self.values = values  # float16 memmap on load; float32 during a build
        self.spec = spec
        self.open_floor = open_floor
        self._torch: dict[torch.device, tuple[torch.Tensor, ...]] = {}

    # ---------------------------------------------------------------- numpy
    def sample(self, points: np.ndarray) -> np.ndarray:
        """Trilinear value at points [..., 3] (float64 in, float32 out), extended outside."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 3)
        origin, h = np.asarray(self.spec.origin), self.spec.voxel
        hi = np.asarray(self.spec.shape) - 1
        u = (flat - origin) / h
        uc = np.clip(u, 0, hi)
        i0 = np.minimum(np.floor(uc), hi - 1).astype(np.int64)
        f = uc - i0
        v = self.values
        out = np.zeros(len(flat), dtype=np.float64)
        for c in _CORNERS:
            w = np.prod(np.where(c == 1, f, 1 - f), axis=1)
            out += w * v[i0[:, 0] + c[0], i0[:, 1] + c[1], i0[:, 2] + c[2]]
        d_out = np.linalg.norm((u - uc) * h, axis=1)
        out += np.where(out >= 0, 1.0, -1.0) * d_out
        of = self.open_floor
        if of is not None:
            off = of.off_mesh(flat[:, 0], flat[:, 2])
            out = np.where(off, np.minimum(out, flat[:, 1] - of.y), out)
        return out.astype(np.float32).reshape(p.shape[:-1])

    # ---------------------------------------------------------------- torch
    def _tensors(self, device: torch.device) -> tuple[torch.Tensor, ...]:
        """float32 volume and index helpers on `device`, made on first use there."""
        import torch

        if device not in self._torch:
            vol = torch.from_numpy(np.asarray(self.values, dtype=np.float32)).contiguous()
            strides = torch.tensor(vol.stride(), dtype=torch.long)
            offsets = (torch.tensor(_CORNERS, dtype=torch.long) * strides).sum(1)[None]
            shape_f = torch.tensor(self.spec.shape, dtype=torch.float32)
            origin = torch.tensor(self.spec.origin, dtype=torch.float32)
            of = self.open_floor
            floor = (
                None
                if of is None
                else torch.tensor(
                    [of.y, of.lo[0], of.lo[1], of.hi[0], of.hi[1]], dtype=torch.float32
                )
            )
            self._torch[device] = tuple(
                None if t is None else t.to(device)
                for t in (vol.reshape(-1), strides, offsets, shape_f, origin, floor)
            )
        return self._torch[device]

    def query(self, points: torch.Tensor) -> torch.Tensor:
        """Differentiable SDF at points [..., 3] (torch, any float dtype, any device; the grid
        is copied to that device once); returns [...] in the points' dtype."""
        from models.scene.grid_query import TrilinearSdf

        flat, strides, offsets, shape_f, origin, floor = self._tensors(points.device)
        p = points.reshape(-1, 3)
        out = TrilinearSdf.apply(
            p, flat, strides, offsets, shape_f, origin, 1.0 / self.spec.voxel, floor
        )
        return out.reshape(points.shape[:-1])
