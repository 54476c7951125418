"""The scene cache: content address -> built scene, over a `BlobStore`.

`get_or_build` ingests the upload (cheap: parse + canonicalize + hash), serves the entry if the
store has a valid one, and otherwise builds it, writes a container to the store's staging path
and publishes it atomically. An entry that fails its checksum or layout check is deleted and
rebuilt. Two workers building the same scene at once both publish a complete entry; the last
rename wins and both return a valid scene. `load(key)` is the fast path for jobs that already
know the scene id: one header read, a checksum pass, memory maps.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from models.scene.config import SceneConfig
from models.scene.container import read_container, write_container
from models.scene.errors import CacheCorrupt
from models.scene.scene import Scene
from models.scene.store import BlobStore, LocalBlobStore

if TYPE_CHECKING:
    from models.scene.formats import SceneMesh

log = logging.getLogger(__name__)


class SceneCache:
    def __init__(self, store: BlobStore, config: SceneConfig, verify: bool = True) -> None:
        self.store, self.config, self.verify = store, config, verify

    @classmethod
    def local(cls, root: Path, config: SceneConfig) -> SceneCache:
        """The default: a directory store (e.g. `get_settings().cache_dir / "scenes"`)."""
        return cls(LocalBlobStore(root, config.cache_budget_bytes), config)

    def load(self, key: str) -> Scene | None:
        """The cached scene for `key`, or None if absent. Raises `CacheCorrupt` if damaged."""
        path = self.store.fetch(key)
        if path is None:
            return None
        try:
            arrays, meta = read_container(path, verify=self.verify)
        except FileNotFoundError:  # deleted between the lookup and the read (DELETE, eviction)
            return None
        if meta.get("key") != key:
            raise CacheCorrupt(f"entry {key[:12]} holds scene {str(meta.get('key'))[:12]}")
        return Scene(arrays, meta, self.config)

    def get_or_build(
        self, paths: Path | list[Path], up_axis: str = "y", scale: float = 1.0
    ) -> tuple[Scene, bool]:
        """(scene, hit) for an upload; raises `SceneError` subclasses for refused uploads."""
        from models.scene.ingest import ingest  # trimesh, libigl: only to build

        mesh = ingest(paths, self.config, up_axis=up_axis, scale=scale)
        return self.get_or_build_mesh(mesh)

    def get_or_build_mesh(self, mesh: SceneMesh) -> tuple[Scene, bool]:
        try:
            scene = self.load(mesh.key)
        except CacheCorrupt as exc:
            log.warning("scene cache entry %s is damaged (%s); rebuilding", mesh.key[:12], exc)
            self.store.delete(mesh.key)
            scene = None
        if scene is not None:
            return scene, True
        return self._build(mesh), False

    def _build(self, mesh: SceneMesh) -> Scene:
        from models.scene.build import build_scene

        data = build_scene(mesh, self.config)
        staged = self.store.staging_path(mesh.key)
        try:
            write_container(staged, data.arrays, data.meta)
            self.store.put(mesh.key, staged)
        finally:
            staged.unlink(missing_ok=True)
        scene = self.load(mesh.key)
        if scene is None:  # evicted at once: the budget is smaller than one entry
            raise CacheCorrupt(
                f"scene {mesh.key[:12]} does not fit the cache budget "
                f"({self.config.cache_budget_bytes:,} bytes)"
            )
        return scene
