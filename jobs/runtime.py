"""Per-process singletons: the pipeline (checkpoints loaded once per process) and an LRU of
loaded scenes. The worker's job functions generate with them; the API validates jobs with the
torch-free validator (`get_validator`) and the scene LRU; in the embedded mode both run in one
process and share the scenes.

`MotionPipeline` is what both need from a pipeline: `models.pipeline.Pipeline` implements it,
and so do the test stubs (`tests/service/stub_pipeline.py`, `tests/clients/stub_pipeline.py`)
that `pipeline_loader` can point at.
"""

from __future__ import annotations

import ctypes
import importlib
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from models.scene.cache import SceneCache
from models.scene.errors import CacheCorrupt
from models.scene.scene import Scene
from models.scene.store import BlobStore, LocalBlobStore
from models.startup import loaded_once

if TYPE_CHECKING:
    from jobs.settings import JobSettings
    from models.pipeline import GenerateResult, ProgressEvent
    from models.request import JobRequest

log = logging.getLogger(__name__)


@runtime_checkable
class MotionPipeline(Protocol):
    """A loaded motion pipeline, as the service and the workers call it."""

    @property
    def tasks(self) -> Sequence[str]:
        """The tasks it has models for (`models.tasks.TASKS` names)."""
        ...

    @property
    def versions(self) -> Mapping[str, Any]:
        """Checkpoint names and commits (a motion's `model_versions`)."""
        ...

    def validate(self, scene: Scene, req: JobRequest) -> object:
        """Raise `PipelineError` (field and reason) for a request it would refuse."""
        ...

    def generate(
        self,
        scene: Scene,
        req: JobRequest,
        progress: Callable[[ProgressEvent], None] | None = None,
        cancel: Callable[[], bool] | None = None,
    ) -> GenerateResult:
        """The motions, best first; `progress` per sampler step, `JobCanceled` once `cancel()`
        says so."""
        ...


@runtime_checkable
class JobValidator(Protocol):
    """What the API checks a job with before queueing it: a `models.validation.Validator`
    (no torch) or a pipeline."""

    @property
    def tasks(self) -> Sequence[str]: ...

    def validate(self, scene: Scene, req: JobRequest) -> object:
        """Raise `PipelineError` (field and reason) for a request it would refuse."""
        ...


_lock = threading.Lock()
_loaded_by_path: dict[tuple[str, int], Any] = {}  # (loader, threads) -> what it loaded


def import_string(path: str) -> Any:
    """`package.module:attr.attr` -> the object."""
    module, _, attr = path.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def get_pipeline(settings: JobSettings) -> MotionPipeline:
    """The process's pipeline, loaded on first use (thread-safe; later calls are a dict hit)."""
    return _loaded(settings.pipeline_loader, settings.torch_threads, "pipeline")


def get_validator(settings: JobSettings) -> JobValidator:
    """The process's job validator (`JobSettings.validator_path`), loaded on first use; the
    pipeline itself where the two paths are one."""
    return _loaded(settings.validator_path(), settings.torch_threads, "validator")


def _loaded(path: str, threads: int, what: str) -> Any:
    key = (path, threads)
    obj = _loaded_by_path.get(key)
    if obj is not None:
        return obj
    with _lock:
        if key not in _loaded_by_path:
            t0 = time.perf_counter()
            with loaded_once():  # its modules and models live as long as the process
                _loaded_by_path[key] = import_string(path)(threads=threads)
            log.info("%s loaded in %.2f s (%s)", what, time.perf_counter() - t0, path)
        return _loaded_by_path[key]


def pipeline_loaded(settings: JobSettings) -> bool:
    return (settings.pipeline_loader, settings.torch_threads) in _loaded_by_path


def release_memory() -> None:
    """Give the freed heap back to the OS after a job (glibc's malloc_trim; elsewhere nothing).
    A job's metrics allocate ~0.3 GB of short-lived arrays that glibc otherwise keeps: a worker
    after 25 reach jobs on 3 scenes held 704 MB without this, 493 MB with it
    (`goalmotion bench process`)."""
    trim = _libc_malloc_trim()
    if trim is not None:
        trim(0)


@lru_cache(maxsize=1)
def _libc_malloc_trim() -> Callable[[int], int] | None:
    try:
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


def make_scene_cache(settings: JobSettings) -> SceneCache:
    config = settings.scene_config()
    store = LocalBlobStore(settings.scene_root(), config.cache_budget_bytes)
    return SceneCache(store, config)


MESH_STORE_BUDGET = 1 << 62  # meshes are the scenes' source of truth: only DELETE removes them


def make_mesh_store(settings: JobSettings) -> LocalBlobStore:
    """The canonical meshes of uploaded scenes (`<scene root>/meshes`), kept apart from the
    built entries so that the cache's eviction never takes them."""
    return LocalBlobStore(settings.scene_root() / "meshes", MESH_STORE_BUDGET)


def make_scene_lru(settings: JobSettings) -> SceneLRU:
    return SceneLRU(make_scene_cache(settings), settings.scene_lru, make_mesh_store(settings))


class SceneLRU:
    """Loaded `Scene` objects by id; a scene keeps its walkable maps and planner between jobs.

    `meshes` is the store of canonical meshes the scenes were built from: a scene whose cache
    entry was evicted (the cache's size budget) or damaged is rebuilt from it (`rebuild`)."""

    def __init__(self, cache: SceneCache, size: int, meshes: BlobStore | None = None) -> None:
        self.cache, self.size, self.meshes = cache, max(1, size), meshes
        self._items: OrderedDict[str, Scene] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, scene_id: str) -> Scene | None:
        """The scene if it is loaded or in the cache; None if absent (a damaged cache entry is
        deleted and counts as absent)."""
        with self._lock:
            scene = self._items.get(scene_id)
            if scene is not None:
                self._items.move_to_end(scene_id)
                return scene
        try:
            scene = self.cache.load(scene_id)
        except CacheCorrupt as e:
            log.warning("scene cache entry %s is damaged (%s); deleted", scene_id[:12], e)
            self.cache.store.delete(scene_id)
            return None
        if scene is None:
            return None
        release_memory()  # the entry's read and checksum buffers (an API keeps them otherwise)
        return self._keep(scene_id, scene)

    def has_mesh(self, scene_id: str) -> bool:
        from jobs.scenes import mesh_blob_key

        return self.meshes is not None and self.meshes.fetch(mesh_blob_key(scene_id)) is not None

    def rebuild(self, scene_id: str) -> Scene | None:
        """Build the scene again from its stored mesh (seconds); None if that is gone too."""
        from jobs.scenes import load_staged_mesh

        mesh = load_staged_mesh(self.meshes, scene_id) if self.meshes is not None else None
        if mesh is None:
            return None
        scene, _ = self.cache.get_or_build_mesh(mesh)
        return self._keep(scene_id, scene)

    def _keep(self, scene_id: str, scene: Scene) -> Scene:
        with self._lock:
            self._items[scene_id] = scene
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return scene

    def forget(self, scene_id: str) -> None:
        with self._lock:
            self._items.pop(scene_id, None)
