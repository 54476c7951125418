"""Part classification: which connected components of a triangle soup are solids, inverted
solids, cavities of hollow solids, room shells (enclosures) or thin open sheets.

Real uploads are soups of overlapping, non-watertight parts, often with flipped normals; a room
shell is usually a closed box whose normals face *into* the room, so that a renderer inside it
sees the walls. One global generalized winding number (Jacobson et al. 2013) then reads the room
interior as -1, and `|w| > 1/2` would make the whole room solid. We therefore look at each part on
its own. For every connected component (faces sharing a vertex) we place `probe_samples` points
on its surface (area-weighted, seeded) and evaluate that component's own winding number a few
millimeters behind (`x - e n`) and in front (`x + e n`) of the surface:

- SOLID:      behind ~ +1, front ~ 0   (closed or nearly closed, outward normals)
- INVERTED:   behind ~ 0,  front ~ -1  (normals inward). If the part is room-sized
              (`enclosure_min_horizontal_m` wide in x and z and `enclosure_min_height_m` tall)
              it is an ENCLOSURE: its inside is free space and its outside solid. If it lies
              inside a SOLID part (the solid's winding number ~ 1 at its probes) it is the inner
              wall of a hollow solid, a CAVITY, and keeps its orientation (the two cancel to 0
              inside). Otherwise it is furniture with flipped normals and its faces are reversed
              (FLIPPED, then solid).
- THIN:       anything else (a single plane, a curtain, a sheet with mixed orientation): its
              winding number is ~ +-1/2 on either side and carries no inside/outside. Thin parts
              become slabs (unsigned distance minus half the thickness, max(`thin_thickness_m`,
              one voxel), see `sdf.py`).

Medians make the test robust to a few probes near holes or other parts of the same component.
"""

from dataclasses import dataclass
from enum import IntEnum

import igl
import numpy as np

from models.scene.config import SceneConfig


class PartKind(IntEnum):
    SOLID = 0
    FLIPPED = 1
    ENCLOSURE = 2
    THIN = 3
    CAVITY = 4


@dataclass(frozen=True)
class Parts:
    """Per-face component label and per-component kind; faces with FLIPPED orientation fixed."""

    faces: np.ndarray  # int64 [F, 3], FLIPPED components already reversed
    label: np.ndarray  # int32 [F] component of each face
    kind: np.ndarray  # uint8 [n_components] PartKind

    def face_kind(self) -> np.ndarray:
        return self.kind[self.label]

    def counts(self) -> dict[str, int]:
        return {k.name.lower(): int((self.kind == k).sum()) for k in PartKind}

    def select(self, *kinds: PartKind) -> np.ndarray:
        """Faces of the given kinds."""
        return self.faces[np.isin(self.face_kind(), [int(k) for k in kinds])]


def face_components(faces: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Connected components of faces that share a vertex; returns (count, label per face).

    The count includes every vertex no face uses (a component of its own). Components are
    numbered in the order of their lowest vertex index, as a graph search over the vertices
    in order numbers them (`classify_parts` draws each part's probes in that order). libigl
    rather than SciPy's graph search: SciPy's `csgraph` (and the `linalg` it imports) was
    0.05-0.1 s of every process's imports."""
    comp = np.full(n_vertices, -1, dtype=np.int64)
    if len(faces):  # libigl: the components of the vertices the faces connect
        c = igl.vertex_components(np.ascontiguousarray(faces, dtype=np.int64))
        comp[: len(c)] = c
    lone = comp < 0  # vertices past the highest one a face uses
    comp[lone] = comp.max(initial=-1) + 1 + np.arange(int(lone.sum()))
    _, first, inverse = np.unique(comp, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return len(first), rank[inverse][faces[:, 0]].astype(np.int32)


def classify_parts(vertices: np.ndarray, faces: np.ndarray, config: SceneConfig) -> Parts:
    """Split into components and classify each (see the module docstring)."""
    n, label = face_components(faces, len(vertices))
    order = np.argsort(label, kind="stable")
    starts = np.searchsorted(label[order], np.arange(n + 1))
    rng = np.random.default_rng(0)
    kinds = np.empty(n, np.uint8)
    probes: dict[int, np.ndarray] = {}
    for c in range(n):
        idx = order[starts[c] : starts[c + 1]]
        kinds[c], probes[c] = _classify_one(vertices, faces[idx], config, rng)
    inverted = [c for c in range(n) if kinds[c] == PartKind.FLIPPED]
    solid = faces[kinds[label] == PartKind.SOLID]
    if inverted and len(solid):
        q = np.concatenate([probes[c] for c in inverted])
        w = igl.fast_winding_number(np.ascontiguousarray(vertices), solid, q)
        split = np.cumsum([len(probes[c]) for c in inverted])[:-1]
        for c, wc in zip(inverted, np.split(w, split), strict=True):
            if np.median(wc) > 0.5:
                kinds[c] = PartKind.CAVITY
    out_faces = faces.copy()
    flip = kinds[label] == PartKind.FLIPPED
    out_faces[flip] = faces[flip][:, ::-1]
    return Parts(faces=out_faces, label=label, kind=kinds)


def _classify_one(
    vertices: np.ndarray, faces: np.ndarray, config: SceneConfig, rng: np.random.Generator
) -> tuple[PartKind, np.ndarray]:
    """Kind of one component and its probe points on the normals' side (x + e n)."""
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(normal, axis=1)
    if len(faces) < 4 or area.sum() <= 0:  # fewer than a tetrahedron's faces cannot enclose
        return PartKind.THIN, tri.mean(1)
    pick = rng.choice(len(faces), size=config.probe_samples, p=area / area.sum())
    bary = rng.dirichlet(np.ones(3), size=config.probe_samples)
    x = np.einsum("pk,pkd->pd", bary, tri[pick])
    n = normal[pick] / area[pick, None]
    eps = config.probe_offset_m
    q = np.concatenate([x - eps * n, x + eps * n])
    w = igl.fast_winding_number(np.ascontiguousarray(vertices), np.ascontiguousarray(faces), q)
    behind = float(np.median(w[: len(x)]))
    front = float(np.median(w[len(x) :]))
    front_q = q[len(x) :]
    if behind > 0.75 and abs(front) < 0.25:
        return PartKind.SOLID, front_q
    if front < -0.75 and abs(behind) < 0.25:
        ext = tri.reshape(-1, 3).max(0) - tri.reshape(-1, 3).min(0)
        wide = min(ext[0], ext[2]) >= config.enclosure_min_horizontal_m
        if wide and ext[1] >= config.enclosure_min_height_m:
            return PartKind.ENCLOSURE, front_q
        return PartKind.FLIPPED, front_q  # may become CAVITY, see classify_parts
    return PartKind.THIN, front_q
