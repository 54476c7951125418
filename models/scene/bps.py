"""Basis point set features (Prokudin, Lassner, Romero: "Efficient Learning on Point Clouds with
Basis Point Sets", ICCV 2019), placed along a suggestive path.

The basis is fixed and seeded: `n` points uniform in a ball of radius `radius` (direction from a
normal sample, radius r * u^(1/3)). It is placed at `n_samples` points spaced evenly by arc length
along the path (both ends included), and each basis point gets its exact distance to the nearest
scene surface (libigl AABB tree over the scene triangles, built on first use; with an implicit
floor the floor plane counts as a surface, and so does an open mesh floor's plane beyond the
mesh's bounds). Features have shape [n_samples, n_basis], meters,
float32, row i for the i-th placement, column j for basis point j.
"""

import numpy as np

from models.scene.grid import OpenFloor
from models.scene.surfaces import Surfaces
from models.scene.walkable import Floor


def bps_basis(n: int, radius: float, seed: int) -> np.ndarray:
    """[n, 3] float32 points uniform in the ball of `radius` around the origin."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    r = radius * np.cbrt(rng.uniform(size=(n, 1)))
    return (direction * r).astype(np.float32)


def resample_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """`n` points evenly spaced by arc length along a polyline [m, d] (ends included)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 1:
        return np.repeat(points, n, axis=0)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, d]) for d in range(points.shape[1])], axis=1)


class BpsEncoder:
    """Distances from a basis placed along a path to the nearest scene surface."""

    def __init__(
        self,
        basis: np.ndarray,
        vertices: np.ndarray,
        faces: np.ndarray,
        floor: Floor,
        open_floor: OpenFloor | None = None,
        surfaces: Surfaces | None = None,
    ):
        self.basis = np.asarray(basis, dtype=np.float64)
        self.surfaces = surfaces or Surfaces(vertices, faces)
        self.vertices, self.faces = self.surfaces.vertices, self.surfaces.faces
        self.floor = floor
        self.open_floor = open_floor

    def distances(self, points: np.ndarray) -> np.ndarray:
        q = np.ascontiguousarray(points.reshape(-1, 3), dtype=np.float64)
        d = np.sqrt(self.surfaces.squared_distance(q))
        if self.floor.kind == "implicit":
            d = np.minimum(d, np.abs(q[:, 1] - self.floor.y))
        elif self.open_floor is not None:  # a mesh floor continues beyond the mesh's bounds
            off = self.open_floor.off_mesh(q[:, 0], q[:, 2])
            d = np.where(off, np.minimum(d, np.abs(q[:, 1] - self.floor.y)), d)
        return d.reshape(points.shape[:-1])

    def features(self, path: np.ndarray, n_samples: int) -> np.ndarray:
        """[n_samples, n_basis] float32 distances, basis centered at even samples of `path`."""
        centers = resample_polyline(path, n_samples)
        return self.distances(centers[:, None, :] + self.basis[None]).astype(np.float32)
