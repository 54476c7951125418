"""RQ workers that keep the pipeline loaded: no fork per job (torch has run in this process, and
forking after that is unsafe and would reload the checkpoints each time).

`GoalmotionWorker` is RQ's `SimpleWorker` (jobs run in the worker's own process) plus a lease:
while a job runs, a heartbeat thread renews the job's entry in RQ's StartedJobRegistry every
`heartbeat_s` for `heartbeat_s + heartbeat_grace_s`. If the process dies, the entry expires
that long after its last renewal and the next maintenance pass of any other worker (every
`maintenance_interval_s`; an idle worker wakes every `worker_ttl_s - 15` s) finds it abandoned
and puts it back on the queue (RQ `Retry`). With the defaults (5 + 10 s lease, 10 s maintenance,
15 s wake-up) a killed worker's job is running again elsewhere within about 30-40 s.

`ThreadWorker` runs in a thread of the API process (the embedded mode): timer-based job timeout
instead of SIGALRM, no signal handlers; `WorkerThreads` starts and stops a few of them (the
embedded backend and the service tests).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Self

from redis import Redis
from redis.exceptions import RedisError
from rq import Queue, SimpleWorker
from rq.job import Job
from rq.timeouts import TimerDeathPenalty

from jobs.runtime import get_pipeline
from jobs.settings import JobSettings, queue_names
from worker import jobs

log = logging.getLogger(__name__)


class GoalmotionWorker(SimpleWorker):
    def __init__(self, queues, *, settings: JobSettings, **kwargs) -> None:
        kwargs.setdefault("worker_ttl", settings.worker_ttl_s)
        kwargs.setdefault("maintenance_interval", settings.maintenance_interval_s)
        kwargs.setdefault("job_monitoring_interval", settings.heartbeat_s)
        super().__init__(queues, **kwargs)
        self.settings = settings

    @classmethod
    def for_settings(cls, settings: JobSettings, connection: Redis, **kwargs) -> Self:
        queues = [Queue(n, connection=connection) for n in queue_names(settings)]
        return cls(queues, settings=settings, connection=connection, **kwargs)

    def get_heartbeat_ttl(self, job: Job) -> int:
        return int(self.settings.heartbeat_s + self.settings.heartbeat_grace_s)

    def execute_job(self, job: Job, queue: Queue) -> None:
        stop = threading.Event()
        beat = threading.Thread(
            target=self._lease, args=(job, stop), daemon=True, name=f"lease-{job.id[:8]}"
        )
        beat.start()
        try:
            super().execute_job(job, queue)
        finally:
            stop.set()
            beat.join(timeout=5)

    def _lease(self, job: Job, stop: threading.Event) -> None:
        while not stop.wait(self.settings.heartbeat_s):
            try:
                self.maintain_heartbeats(job)
            except Exception:  # a missed beat is retried next time; the lease has slack
                log.warning("heartbeat for job %s failed", job.id, exc_info=True)


def work_until_stopped(
    settings: JobSettings,
    connect: Callable[[], Redis],
    name: str,
    *,
    burst: bool = False,
    max_jobs: int | None = None,
    logging_level: str = "INFO",
) -> None:
    """Run a worker; when RQ's loop quits on an error (Redis went away mid-job or between
    jobs: RQ only retries the dequeue itself) rather than on a stop request, wait for Redis
    and start a new worker (`<name>.<n>`). The job it was running is in RQ's started registry
    with a lease that runs out, so maintenance requeues it (`requeued`, then run again)."""
    generation = 0
    while True:
        conn = connect()
        w = GoalmotionWorker.for_settings(
            settings, conn, name=name if generation == 0 else f"{name}.{generation}"
        )
        try:
            done = w.work(burst=burst, max_jobs=max_jobs, logging_level=logging_level)
        except RedisError:  # RQ's teardown (register_death) raises while Redis is away
            done = False
        if w._stop_requested or burst or (max_jobs is not None and done):
            return
        log.warning("worker %s stopped on an error; restarting it once Redis answers", w.name)
        wait_for_redis(conn)
        generation += 1


def wait_for_redis(conn: Redis, max_wait_s: float = 5.0) -> None:
    """Block until Redis answers PING (backing off up to `max_wait_s` between tries)."""
    delay = 0.2
    while True:
        try:
            conn.ping()
            return
        except RedisError:
            time.sleep(delay)
            delay = min(delay * 2, max_wait_s)


class ThreadWorker(GoalmotionWorker):
    """For a worker thread inside the API process (embedded mode)."""

    death_penalty_class = TimerDeathPenalty

    def _install_signal_handlers(self) -> None:
        pass

    def procline(self, message: str) -> None:  # do not retitle the API process
        pass

    def stop(self) -> None:
        """Ask the thread to finish: after the running job, or within one dequeue timeout."""
        self._stop_requested = True

    def dequeue_job_and_maintain_ttl(self, timeout, max_idle_time=None):
        # RQ's idle loop only ends on a signal; a thread has none, so come up for air after
        # every dequeue timeout and look at the stop flag.
        while not self._stop_requested:
            result = super().dequeue_job_and_maintain_ttl(timeout, max_idle_time=timeout or 1)
            if result is not None:
                return result
        return None


class WorkerThreads:
    """`count` `ThreadWorker`s on daemon threads of this process, each with its own connection
    from `connect`; named `<prefix>-<i>`. With `preload`, a thread loads the pipeline before
    it takes jobs (a failure is logged; its jobs fail until the pipeline loads)."""

    def __init__(
        self,
        settings: JobSettings,
        connect: Callable[[], Redis],
        count: int,
        *,
        prefix: str = "embedded",
        preload: bool = False,
    ) -> None:
        self.settings, self.connect, self.count = settings, connect, count
        self.prefix, self.preload = prefix, preload
        self.workers: list[ThreadWorker] = []
        self.threads: list[threading.Thread] = []

    def start(self) -> None:
        jobs.configure(self.settings)
        for i in range(self.count):
            w = ThreadWorker.for_settings(self.settings, self.connect(), name=f"{self.prefix}-{i}")
            t = threading.Thread(
                target=self._run, args=(w,), daemon=True, name=f"{self.prefix}-worker-{i}"
            )
            self.workers.append(w)
            self.threads.append(t)
            t.start()

    def _run(self, w: ThreadWorker) -> None:
        if self.preload:
            try:
                get_pipeline(self.settings)
            except Exception:
                log.exception("the pipeline failed to load; jobs will fail until it does")
        w.work(logging_level="WARNING")

    def stop(self, timeout: float = 0.1) -> None:
        """Ask every thread to finish and wait up to `timeout` s for each."""
        for w in self.workers:
            w.stop()
        for t in self.threads:
            t.join(timeout=timeout)
