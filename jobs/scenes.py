"""Scenes between the API and a worker: the canonical mesh the API stages in the blob store for
a build (`service.scenes.stage_mesh` writes it, `worker.jobs.build_scene` and the API's
mesh.glb route read it), and the summary of a built scene that its record shows."""

from __future__ import annotations

import hashlib
import io
import json
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from models.scene.formats import SceneMesh

if TYPE_CHECKING:
    from models.scene.scene import Scene
    from models.scene.store import BlobStore


def mesh_blob_key(scene_id: str) -> str:
    """Blob-store key of the canonical mesh staged for a scene build (hex, as keys must be)."""
    return hashlib.sha256(f"goalmotion-staged-mesh|{scene_id}".encode()).hexdigest()


def write_mesh(f: IO[bytes], mesh: SceneMesh) -> None:
    """The staged form of a mesh: an .npz of vertices, faces and the source JSON."""
    np.savez(
        f,
        vertices=mesh.vertices,
        faces=mesh.faces,
        source=np.frombuffer(json.dumps(mesh.source).encode(), dtype=np.uint8),
    )


def load_staged_mesh(store: BlobStore, scene_id: str) -> SceneMesh | None:
    path = store.fetch(mesh_blob_key(scene_id))
    if path is None:
        return None
    try:
        raw = path.read_bytes()
    except FileNotFoundError:  # deleted between the lookup and the read (a concurrent DELETE)
        return None
    with np.load(io.BytesIO(raw)) as z:
        source = json.loads(z["source"].tobytes().decode())
        return SceneMesh(vertices=z["vertices"], faces=z["faces"], key=scene_id, source=source)


def scene_summary(scene: Scene) -> dict[str, Any]:
    """The record fields of a built scene: triangles, bounds, floor, grid, source."""
    meta = scene.meta
    g = meta["grid"]
    return {
        "triangles": meta["triangles"],
        "bounds": np.round(meta["bounds"], 5).tolist(),
        "floor": meta["floor"],
        "grid": {
            "origin": np.round(g["origin"], 5).tolist(),
            "voxel": g["voxel"],
            "shape": g["shape"],
            "voxel_coarsened": bool(g.get("voxel_coarsened", False)),
        },
        "source": meta.get("source"),
    }
