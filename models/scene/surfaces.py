"""The scene's triangles behind one libigl AABB tree (built on first use), shared by the queries
that need the mesh itself: nearest-surface distances (BPS features), segment crossing tests
and whether a point lies in an obstacle's material (the path planner's lines of sight, which
see walls, doors and sheets too thin for the SDF grid to resolve)."""

import igl
import numpy as np

from models.scene.parts import PartKind


class Surfaces:
    """`kind`: each face's `PartKind` (see `parts.py`), which tells whether a point lies in an
    obstacle's material: inside the closed parts (winding number of the solids, flipped solids
    and cavities > 1/2) or within `thin_half` of an open sheet (the slab `sdf.py` makes of it).
    Without `kind`, no point is in material."""

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        kind: np.ndarray | None = None,
        thin_half: float = 0.0,
    ) -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.kind = None if kind is None else np.asarray(kind)
        self.thin_half = thin_half
        self._solid: np.ndarray | None = None
        self._tree: igl.AABB | None = None

    @property
    def tree(self) -> igl.AABB:
        if self._tree is None:
            self._tree = igl.AABB()
            self._tree.init(self.vertices, self.faces)
        return self._tree

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Squared distance from points [N, 3] to the nearest triangle, and that triangle."""
        q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        d2, idx, _ = self.tree.squared_distance(self.vertices, self.faces, q)
        return d2, np.asarray(idx)

    def squared_distance(self, points: np.ndarray) -> np.ndarray:
        """Squared distance from points [N, 3] to the nearest triangle."""
        return self.nearest(points)[0]

    def segments_clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment a[i] -> b[i] ([N, 3] each) crosses no triangle."""
        a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 3)
        d = np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 3) - a
        if len(a) == 0:
            return np.zeros(0, dtype=bool)
        hit, _, _ = self.tree.intersect_ray_first(self.vertices, self.faces, a, d, 1.0)
        return np.asarray(hit) < 0

    def in_material(self, points: np.ndarray) -> np.ndarray:
        """Whether points [N, 3] lie in an obstacle's material (see the class docstring)."""
        q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if self.kind is None or len(q) == 0:
            return np.zeros(len(q), dtype=bool)
        if self._solid is None:
            closed = np.isin(self.kind, [PartKind.SOLID, PartKind.FLIPPED, PartKind.CAVITY])
            self._solid = np.ascontiguousarray(self.faces[closed])
        d2, idx = self.nearest(q)
        out = (self.kind[idx] == PartKind.THIN) & (d2 <= self.thin_half**2)
        if len(self._solid):
            out |= igl.fast_winding_number(self.vertices, self._solid, q) > 0.5
        return out
