"""The scene's triangles behind one libigl AABB tree (built on first use), shared by the queries
that need the mesh itself: nearest-surface distances (BPS features), segment crossing tests
and whether a point lies in an obstacle's material (the path planner's lines of sight, which
see walls, doors and sheets too thin for the SDF grid to resolve)."""

import igl
import numpy as np

from models.scene.parts import PartKind, face_components
from models.scene.trees import track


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
        self._parts: tuple[np.ndarray, ...] | None = None
        self._tree: igl.AABB | None = None

    @property
    def tree(self) -> igl.AABB:
        if self._tree is None:
            self._tree = igl.AABB()
            self._tree.init(self.vertices, self.faces)
            track(self)
        return self._tree

    def release_trees(self) -> None:
        self._tree = None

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

    def _closed_parts(self) -> tuple[np.ndarray, ...]:
        """Each face's part (connected component), each part's sign (+1 solid or flipped
        solid, -1 cavity: a hollow solid's inverted inner wall, 0 open) and bounding box."""
        if self._parts is None:
            n, label = face_components(self.faces, len(self.vertices))
            sign = np.zeros(n, dtype=np.int64)
            closed = np.isin(self.kind, [PartKind.SOLID, PartKind.FLIPPED])
            sign[label[closed]] = 1
            sign[label[self.kind == PartKind.CAVITY]] = -1
            lo = np.full((n, 3), np.inf)
            hi = np.full((n, 3), -np.inf)
            for k in range(3):
                corner = self.vertices[self.faces[:, k]]
                np.minimum.at(lo, label, corner)
                np.maximum.at(hi, label, corner)
            self._parts = (label, sign, lo, hi)
        return self._parts

    def in_material(self, points: np.ndarray) -> np.ndarray:
        """Whether points [N, 3] lie in an obstacle's material (see the class docstring). A
        closed part's inside is found by ray parity (the majority of `_RAYS` rays crossing its
        surface an odd number of times), for the parts whose bounding box holds the point: so
        the cost does not grow with the scene, as a winding number over it would."""
        q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if self.kind is None or len(q) == 0:
            return np.zeros(len(q), dtype=bool)
        d2, idx = self.nearest(q)
        out = (self.kind[idx] == PartKind.THIN) & (d2 <= self.thin_half**2)
        label, sign, lo, hi = self._closed_parts()
        for i, p in enumerate(q):
            cand = np.flatnonzero((sign != 0) & np.all((lo <= p) & (p <= hi), axis=1))
            if out[i] or len(cand) == 0:
                continue
            hits = self.tree.intersect_ray(
                self.vertices, self.faces, np.repeat(p[None], len(_RAYS), 0), _RAYS
            )
            odd = np.zeros((len(_RAYS), len(cand)), dtype=bool)
            for r, ray in enumerate(hits):
                parts = {}  # part -> distinct hit distances (a hit on a shared edge counts once)
                for f, t, _, _ in ray:
                    parts.setdefault(int(label[f]), set()).add(round(float(t), 9))
                odd[r] = [len(parts.get(int(c), ())) % 2 == 1 for c in cand]
            inside = odd.sum(0) > len(_RAYS) // 2
            out[i] = int(sign[cand][inside].sum()) > 0
        return out


_RAYS = np.array(
    [[0.31, 0.87, 0.38], [-0.79, 0.21, 0.57], [0.43, -0.61, -0.66], [-0.22, -0.35, 0.91],
     [0.95, 0.12, -0.29]]
)  # fmt: skip
_RAYS = np.ascontiguousarray(_RAYS / np.linalg.norm(_RAYS, axis=1, keepdims=True))
