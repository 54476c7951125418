"""Where Redis is: a real server (`REDIS_URL`) or the embedded in-process fakeredis server.

A backend hands out a sync client (RQ enqueueing, cancel requests) and, inside the running
event loop, an async client for the API's reads and writes; both talk to the same data. The
embedded backend also runs worker threads, so `goalmotion serve` with no Redis is a whole
service: `EmbeddedBackend.start` is the one place in `service/` that imports `worker/`.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Literal, Protocol

import redis
import redis.asyncio as aredis

from service.settings import ServiceSettings

if TYPE_CHECKING:
    from worker.worker import WorkerThreads

log = logging.getLogger(__name__)

Mode = Literal["embedded", "redis"]


class Backend(Protocol):
    """What the app needs from where Redis is."""

    mode: Mode
    sync: redis.Redis

    def make_async(self) -> aredis.Redis:
        """A new async client (call inside the running event loop)."""
        ...

    def start(self, settings: ServiceSettings) -> None:
        """On app startup (the embedded backend starts its worker threads)."""
        ...

    def stop(self) -> None:
        """On app shutdown."""
        ...


class RedisBackend:
    mode: Mode = "redis"

    def __init__(self, url: str) -> None:
        self.url = url
        self.sync: redis.Redis = redis.Redis.from_url(url)

    def make_async(self) -> aredis.Redis:
        return aredis.Redis.from_url(self.url)

    def start(self, settings: ServiceSettings) -> None:
        pass

    def stop(self) -> None:
        self.sync.close()


class EmbeddedBackend:
    """fakeredis's in-process server shared by the API and `workers` worker threads."""

    mode: Mode = "embedded"

    def __init__(self, workers: int = 1) -> None:
        import fakeredis

        self.server = fakeredis.FakeServer()
        self.sync: redis.Redis = fakeredis.FakeRedis(server=self.server)
        self.n_workers = workers
        self.threads: WorkerThreads | None = None

    def make_async(self) -> aredis.Redis:
        import fakeredis

        return fakeredis.FakeAsyncRedis(server=self.server)

    def start(self, settings: ServiceSettings) -> None:
        import fakeredis

        from worker.worker import WorkerThreads

        self.threads = WorkerThreads(
            settings,
            lambda: fakeredis.FakeRedis(server=self.server),
            self.n_workers,
            prefix="embedded",
            preload=settings.preload_pipeline,
        )
        self.threads.start()

    def stop(self) -> None:
        if self.threads is not None:
            self.threads.stop(timeout=0.1)


def backend_for(settings: ServiceSettings, workers: int = 1) -> Backend:
    return RedisBackend(settings.redis_url) if settings.redis_url else EmbeddedBackend(workers)
