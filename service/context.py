"""What the routes share: settings, the API keys, Redis clients, RQ queues, the scene cache and
its stored meshes, the pipeline; `Ctx`, the dependency every route takes it by."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Annotated

import anyio
import redis.asyncio as aredis
from fastapi import Depends, Query, Request
from rq import Queue, Worker

from jobs.runtime import JobValidator, SceneLRU, get_validator, make_scene_lru
from jobs.settings import queue_names
from jobs.state import Keys
from models.scene.store import BlobStore
from service.auth import KeyTable
from service.backend import Backend, Mode
from service.exports import Exporter
from service.parsing import MeshParser
from service.problems import ProblemError
from service.settings import ServiceSettings


@dataclass
class ServiceContext:
    settings: ServiceSettings
    backend: Backend
    aredis: aredis.Redis  # redis.asyncio.Redis or fakeredis.FakeAsyncRedis
    auth: KeyTable = field(default_factory=KeyTable)  # no keys: the open mode
    keys: Keys = field(init=False)
    jobs_queue: Queue = field(init=False)
    scenes_queue: Queue = field(init=False)
    scenes: SceneLRU = field(init=False)
    parser: MeshParser = field(init=False)
    exporter: Exporter = field(init=False)
    _workers_seen: tuple[float, int] = (0.0, 0)

    def __post_init__(self) -> None:
        s = self.settings
        self.keys = Keys(s.key_prefix)
        scenes_q, jobs_q = queue_names(s)
        self.jobs_queue = Queue(jobs_q, connection=self.backend.sync)
        self.scenes_queue = Queue(scenes_q, connection=self.backend.sync)
        self.scenes = make_scene_lru(s)
        self.parser = MeshParser(s.mesh_parsers)
        self.exporter = Exporter(s.exporters)

    @property
    def mode(self) -> Mode:
        return self.backend.mode

    @property
    def store(self) -> BlobStore:
        """The built scenes (the scene cache's blob store)."""
        return self.scenes.cache.store

    @property
    def meshes(self) -> BlobStore:
        """The canonical meshes scenes are built (and rebuilt) from."""
        assert self.scenes.meshes is not None
        return self.scenes.meshes

    async def validator(self) -> JobValidator:
        """The loaded job validator (`jobs.runtime.get_validator`); 503 if it cannot load."""
        try:
            return await anyio.to_thread.run_sync(get_validator, self.settings)
        except Exception as e:
            raise ProblemError(
                503,
                "pipeline_unavailable",
                f"the job validator failed to load ({type(e).__name__}: {e}); see the server log",
                headers={"Retry-After": "30"},
            ) from None

    def live_workers(self) -> int:
        """Workers of our queues whose last heartbeat is recent (a positive count is cached
        for 1 s, so scrapes and probes cost little)."""
        t, n = self._workers_seen
        if n > 0 and time.monotonic() - t < 1.0:
            return n
        limit = self.settings.worker_ttl_s + 5
        n = 0
        for w in Worker.all(queue=self.jobs_queue):
            beat = w.last_heartbeat
            if beat is not None and (time.time() - beat.timestamp()) < limit:
                n += 1
        self._workers_seen = (time.monotonic(), n)
        return n


def get_ctx(request: Request) -> ServiceContext:
    return request.app.state.svc


Ctx = Annotated[ServiceContext, Depends(get_ctx)]

# the `limit` of the listing routes (GET /v1/jobs, GET /v1/scenes)
ListLimit = Annotated[int, Query(ge=1, le=200, description="At most this many.")]
