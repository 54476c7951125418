"""The scene cache: content address -> built scene, over a `BlobStore`.

`get_or_build` ingests the upload (cheap: parse + canonicalize + hash; a file ingested before is
found by its bytes' digest instead), serves the entry if the store has a valid one, and
otherwise builds it, writes a container to the store's staging path and publishes it
atomically. An entry that fails its checksum or layout check is deleted and rebuilt. Two
workers building the same scene at once both publish a complete entry; the last rename wins
and both return a valid scene. `load(key)` is the fast path for jobs that already
know the scene id: one header read, a checksum pass, memory maps.
"""

from __future__ import annotations

import hashlib
import logging
import os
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

# files whose bytes alone decide the geometry (a .gltf may reference buffers beside it; an
# .obj's .mtl holds materials, which ingest skips)
ALIASED = (".glb", ".obj", ".ply", ".stl", ".zip")


class SceneCache:
    def __init__(
        self,
        store: BlobStore,
        config: SceneConfig,
        verify: bool = True,
        aliases: Path | None = None,
    ) -> None:
        """`aliases`: a folder for the file-digest -> scene-key aliases of `get_or_build`
        (None: every file is parsed). Apart from the store: an alias is 64 bytes and must
        neither count against the store's budget nor evict a scene."""
        self.store, self.config, self.verify, self.aliases = store, config, verify, aliases

    @classmethod
    def local(cls, root: Path, config: SceneConfig) -> SceneCache:
        """The default: a directory store (e.g. `get_settings().cache_dir / "scenes"`)."""
        store = LocalBlobStore(root, config.cache_budget_bytes)
        return cls(store, config, aliases=root / "aliases")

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
        """(scene, hit) for an upload; raises `SceneError` subclasses for refused uploads.
        A self-contained file (`ALIASED`) that was ingested before is served by its bytes'
        digest (`_file_alias`) without parsing it again (the CLI's `--scene` on every run)."""
        alias = self._file_alias(paths, up_axis, scale)
        if alias is not None:
            scene = self._aliased(alias)
            if scene is not None:
                return scene, True
        from models.scene.ingest import ingest  # trimesh, libigl: only to build

        mesh = ingest(paths, self.config, up_axis=up_axis, scale=scale)
        out = self.get_or_build_mesh(mesh)
        if alias is not None:
            path = self._alias_path(alias)
            path.parent.mkdir(parents=True, exist_ok=True)
            staged = path.with_suffix(f".{os.getpid()}.part")
            staged.write_text(mesh.key)
            os.replace(staged, path)
        return out

    def _alias_path(self, alias: str) -> Path:
        assert self.aliases is not None
        return self.aliases / alias[:2] / alias

    def _file_alias(self, paths: Path | list[Path], up_axis: str, scale: float) -> str | None:
        """The alias key of one self-contained mesh file: sha256 over its bytes, the ingest
        parameters and the build fingerprint (what the content address itself depends on)."""
        path = paths[0] if isinstance(paths, list) and len(paths) == 1 else paths
        if self.aliases is None or not isinstance(path, Path):
            return None
        if path.suffix.lower() not in ALIASED or not path.is_file():
            return None
        h = hashlib.sha256(
            f"goalmotion-file-alias|{self.config.fingerprint()}|{up_axis}|{scale!r}|".encode()
        )
        with open(path, "rb") as f:
            h.update(hashlib.file_digest(f, "sha256").digest())
        return h.hexdigest()

    def _aliased(self, alias: str) -> Scene | None:
        """The built scene an alias names, if both are still in the store."""
        try:
            key = self._alias_path(alias).read_text().strip()
            return self.load(key) if len(key) == 64 else None
        except (OSError, CacheCorrupt):  # gone or damaged: ingest and build as if new
            return None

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
