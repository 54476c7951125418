"""What the routes share: settings, Redis clients, RQ queues, the scene cache, the pipeline."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import anyio
from fastapi import Request
from rq import Queue, Worker

from service.settings import ServiceSettings
from service.state import Keys
from worker.runtime import SceneLRU, get_pipeline, make_scene_cache
from worker.worker import queue_names


@dataclass
class ServiceContext:
    settings: ServiceSettings
    backend: object
    aredis: object  # redis.asyncio.Redis or fakeredis.FakeAsyncRedis
    keys: Keys = field(init=False)
    jobs_queue: Queue = field(init=False)
    scenes_queue: Queue = field(init=False)
    scenes: SceneLRU = field(init=False)
    _workers_seen: tuple[float, int] = (0.0, 0)

    def __post_init__(self) -> None:
        s = self.settings
        self.keys = Keys(s.key_prefix)
        scenes_q, jobs_q = queue_names(s)
        self.jobs_queue = Queue(jobs_q, connection=self.backend.sync)
        self.scenes_queue = Queue(scenes_q, connection=self.backend.sync)
        self.scenes = SceneLRU(make_scene_cache(s), s.scene_lru)

    @property
    def mode(self) -> str:
        return self.backend.mode

    @property
    def store(self):
        return self.scenes.cache.store

    async def pipeline(self):
        """The loaded pipeline (job validation needs its models); 503 if it cannot load."""
        from service.problems import ProblemError

        try:
            return await anyio.to_thread.run_sync(get_pipeline, self.settings)
        except Exception as e:
            raise ProblemError(503, "pipeline_unavailable", "the motion models failed to load "
                               f"({type(e).__name__}: {e}); see the server log",
                               headers={"Retry-After": "30"}) from None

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
