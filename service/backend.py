"""Where Redis is: a real server (`REDIS_URL`) or the embedded in-process fakeredis server.

A backend hands out a sync client (RQ enqueueing, workers) and, inside the running event loop,
an async client for the API's reads and writes; both talk to the same data. The embedded
backend also runs a worker thread, so `goalmotion serve` with no Redis is a whole service.
"""

from __future__ import annotations

import logging
import threading
from typing import Literal

import redis
import redis.asyncio as aredis

from service.settings import ServiceSettings

log = logging.getLogger(__name__)


class RedisBackend:
    mode: Literal["embedded", "redis"] = "redis"

    def __init__(self, url: str) -> None:
        self.url = url
        self.sync = redis.Redis.from_url(url)

    def make_async(self) -> aredis.Redis:
        return aredis.Redis.from_url(self.url)

    def start(self, settings: ServiceSettings) -> None:
        pass

    def stop(self) -> None:
        self.sync.close()


class EmbeddedBackend:
    """fakeredis's in-process server shared by the API and `workers` worker threads."""

    mode: Literal["embedded", "redis"] = "embedded"

    def __init__(self, workers: int = 1) -> None:
        import fakeredis

        self.server = fakeredis.FakeServer()
        self.sync = fakeredis.FakeRedis(server=self.server)
        self.n_workers = workers
        self.workers: list = []
        self.threads: list[threading.Thread] = []

    def make_async(self):
        import fakeredis

        return fakeredis.FakeAsyncRedis(server=self.server)

    def start(self, settings: ServiceSettings) -> None:
        import fakeredis

        from worker import jobs
        from worker.worker import ThreadWorker

        jobs.configure(settings)
        for i in range(self.n_workers):
            conn = fakeredis.FakeRedis(server=self.server)
            w = ThreadWorker.for_settings(settings, conn, name=f"embedded-{i}")
            t = threading.Thread(target=self._run, args=(w, settings), daemon=True,
                                 name=f"embedded-worker-{i}")
            self.workers.append(w)
            self.threads.append(t)
            t.start()

    @staticmethod
    def _run(w, settings: ServiceSettings) -> None:
        if settings.preload_pipeline:
            from worker.runtime import get_pipeline

            try:
                get_pipeline(settings)
            except Exception:
                log.exception("the pipeline failed to load; jobs will fail until it does")
        w.work(logging_level="WARNING")

    def stop(self) -> None:
        for w in self.workers:
            w.stop()
        for t in self.threads:
            t.join(timeout=0.1)


def backend_for(settings: ServiceSettings, workers: int = 1):
    return RedisBackend(settings.redis_url) if settings.redis_url else EmbeddedBackend(workers)
