"""What an upload may hold, and what ingest returns: the file formats (by suffix) and
`SceneMesh`, the canonical geometry. Importable without trimesh: the API checks an upload's
files against these and receives the parsed `SceneMesh` from a child process
(`service.parsing`), where `models.scene.ingest` runs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MESH_FORMATS = {".obj": "obj", ".ply": "ply", ".stl": "stl", ".glb": "glb", ".gltf": "gltf"}
SUPPORTED = (*MESH_FORMATS, ".zip")
# files a mesh may reference (glTF buffers and images, OBJ materials): accepted next to a mesh
SIDE_FORMATS = (
    ".bin",
    ".png",
    ".jpg",
    ".jpeg",
    ".webp",
    ".ktx2",
    ".dds",
    ".tga",
    ".bmp",
    ".gif",
    ".mtl",
)


@dataclass(frozen=True)
class SceneMesh:
    """Canonical scene geometry: float64 vertices [V, 3] (m, +Y up), int64 faces [F, 3]."""

    vertices: np.ndarray
    faces: np.ndarray
    key: str
    source: dict = field(default_factory=dict)

    @property
    def bounds(self) -> np.ndarray:
        return np.stack([self.vertices.min(0), self.vertices.max(0)])
