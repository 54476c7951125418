"""A job's record and event stream as both sides write them (sync Redis client): the worker's
transitions (start, progress, success, failure, cancel, requeue), the API's cancel request,
and the progress fraction of a stage step (`STAGE_SPAN`, also served by `GET /v1/tasks`).

Every transition is one MULTI/EXEC; the two that read before they write (`JobRecord.begin`,
`request_cancel`) run under WATCH through redis-py's `transaction()`, which retries them when
the record changed in between.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any, TypeVar, cast

from redis import Redis
from redis.client import Pipeline

from jobs.problems import problem_body
from jobs.settings import JobSettings
from jobs.state import (
    TERMINAL,
    Keys,
    decode_record,
    encode_fields,
    encode_motion,
    event_fields,
    now,
    observe,
    text,
)

T = TypeVar("T")

# share of a job's progress each sampler stage covers: (start, end)
STAGE_SPAN: dict[str, tuple[float, float]] = {
    "stage1": (0.0, 0.35),
    "stage2": (0.35, 0.95),
    "metrics": (0.95, 1.0),
}


def fraction(stage: str, step: int, total: int) -> float:
    """Overall fraction done at `step` of `total` in `stage` (0..1)."""
    lo, hi = STAGE_SPAN.get(stage, (0.0, 1.0))
    return round(lo + (hi - lo) * (step / total if total else 0.0), 4)


def _transaction(r: Redis, func: Callable[[Pipeline], T], *watches: str) -> T:
    """`r.transaction(func, *watches, value_from_callable=True)`: what `func` returned."""
    # redis-py types `func` as returning None and the result as EXEC's, which is what it is
    # without value_from_callable only
    value = r.transaction(func, *watches, value_from_callable=True)  # type: ignore[arg-type]
    return cast(T, value)


class JobRecord:
    """Sync writer of one job's record and event stream."""

    def __init__(self, r: Redis, keys: Keys, job_id: str, settings: JobSettings) -> None:
        self.r, self.keys, self.id, self.settings = r, keys, job_id, settings
        self.key, self.events = keys.job(job_id), keys.events(job_id)
        self._last_cancel_check = 0.0
        self._cancel = False
        self.attempt: int | None = None  # set by begin(): the attempt this writer runs

    def read(self) -> dict[str, Any]:
        return decode_record(self.r.hgetall(self.key))

    def _xadd(self, pipe: Pipeline, event: str, data: dict) -> None:
        pipe.xadd(
            self.events,
            event_fields(event, data),
            maxlen=self.settings.events_maxlen,
            approximate=True,
        )

    def begin(self, worker_name: str) -> tuple[str, dict[str, Any]]:
        """queued/running -> running, atomically with the cancel flag. Returns (outcome,
        record) with outcome 'run', 'canceled' (a cancel came first) or 'gone'."""

        def start(p: Pipeline) -> tuple[str, dict[str, Any]]:
            rec = decode_record(p.hgetall(self.key))
            if not rec or rec.get("status") in TERMINAL:
                return "gone", rec
            t = now()
            p.multi()
            if rec.get("cancel_requested") == "1":
                self._terminal(p, "canceled", {"finished_at": t})
                return "canceled", rec
            attempts = int(rec.get("attempts", 0)) + 1
            p.hset(
                self.key,
                mapping=encode_fields(
                    {
                        "status": "running",
                        "started_at": t,
                        "worker": worker_name,
                        "attempts": attempts,
                        "stage": "stage1",
                        "step": 0,
                        "total": 0,
                    }
                ),
            )
            wait = t - float(rec.get("created_at", t))
            if attempts == 1:
                observe(p, self.keys, "queue_wait_seconds", wait)
            self._xadd(
                p,
                "started",
                {
                    "status": "running",
                    "attempts": attempts,
                    "worker": worker_name,
                    "queue_wait_s": round(wait, 4),
                },
            )
            rec.update(status="running", started_at=t, attempts=attempts)
            self.attempt = attempts
            return "run", rec

        return _transaction(self.r, start, self.key)

    def _finish(self, write: Callable[[Pipeline], None]) -> bool:
        """Run `write` (a terminal transition, under WATCH) only while this attempt still owns
        the job: not terminal yet, and not taken over by a later attempt (a worker whose lease
        ran out while it was stalled, finishing after its job was run again). So a job is
        recorded finished once, whatever dies or stalls when. True if it was written."""

        def fn(p: Pipeline) -> bool:
            status, attempts = p.hmget(self.key, ["status", "attempts"])
            if status is None or text(status) in TERMINAL:
                return False
            if self.attempt is not None and int(attempts or 0) != self.attempt:
                return False
            p.multi()
            write(p)
            return True

        return _transaction(self.r, fn, self.key)

    def progress(self, stage: str, step: int, total: int, preview: dict | None) -> None:
        frac = fraction(stage, step, total)
        with self.r.pipeline(transaction=False) as p:
            p.hset(self.key, mapping=encode_fields({"stage": stage, "step": step, "total": total}))
            data = {"stage": stage, "step": step, "total": total, "fraction": frac}
            self._xadd(p, "progress", data)
            if preview is not None:
                self._xadd(p, "preview", {"stage": stage, "key_joints": preview})
            p.execute()

    def cancel_requested(self) -> bool:
        """Checked before every sampler step (one HGET, at most every 20 ms)."""
        t = time.monotonic()
        if not self._cancel and t - self._last_cancel_check > 0.02:
            self._last_cancel_check = t
            self._cancel = self.r.hget(self.key, "cancel_requested") == b"1"
        return self._cancel

    def _terminal(self, p: Pipeline, status: str, fields: dict, data: dict | None = None) -> None:
        ttl = self.settings.result_ttl_s
        p.hset(self.key, mapping=encode_fields({"status": status, **fields}))
        self._xadd(p, status, {"status": status, **(data or {})})
        p.expire(self.key, ttl)
        p.expire(self.events, ttl)
        p.expire(self.keys.gone(self.id), ttl + self.settings.tombstone_ttl_s)  # set on submit
        p.hincrby(self.keys.stats(), status, 1)

    def succeed(self, rec: dict, motions: list[dict], seconds: dict[str, float]) -> None:
        t = now()
        ttl = self.settings.result_ttl_s
        wait = float(rec.get("started_at", t)) - float(rec.get("created_at", t))
        secs = {**{k: round(float(v), 4) for k, v in seconds.items()}, "queue_wait": round(wait, 4)}
        samples = [
            {"index": i, "seed": m.get("seed"), "metrics": m.get("metrics", {})}
            for i, m in enumerate(motions)
        ]

        def write(p: Pipeline) -> None:
            for i, m in enumerate(motions):
                p.set(self.keys.result(self.id, i), encode_motion(m), ex=ttl)
            fields = {
                "finished_at": t,
                "stage": "done",
                "samples": len(motions),
                "metrics": samples[0]["metrics"] if samples else {},
                "samples_metrics": samples,
                "seconds": secs,
            }
            self._terminal(p, "succeeded", fields, {"metrics": fields["metrics"], "seconds": secs})
            observe(p, self.keys, "job_seconds", float(seconds.get("total", 0.0)))
            for stage in ("stage1", "stage2", "metrics"):
                if stage in seconds:
                    observe(p, self.keys, f"sampler_seconds:{stage}", float(seconds[stage]))

        self._finish(write)

    def fail(self, status: int, code: str, detail: str, field: str | None = None) -> None:
        error = problem_body(status, code, detail, title="Job failed", field=field)
        self._finish(
            lambda p: self._terminal(
                p, "failed", {"finished_at": now(), "error": error}, {"error": error}
            )
        )

    def canceled(self, stage: str | None) -> None:
        self._finish(
            lambda p: self._terminal(p, "canceled", {"finished_at": now()}, {"stage": stage})
        )

    def requeued(self, reason: str, retries_left: int) -> None:
        with self.r.pipeline() as p:
            p.hset(
                self.key,
                mapping=encode_fields(
                    {"status": "queued", "stage": "queued", "step": 0, "total": 0}
                ),
            )
            self._xadd(
                p, "requeued", {"status": "queued", "reason": reason, "retries_left": retries_left}
            )
            p.execute()


def request_cancel(r: Redis, keys: Keys, settings: JobSettings, job_id: str) -> str | None:
    """Cancel a job (the API's cancel route). A queued job is canceled at once (and taken off
    the RQ queue); a running one gets the flag that its sampler checks every step. Returns the
    status before the request, or None if there is no such job."""
    rec_w = JobRecord(r, keys, job_id, settings)

    def flag(p: Pipeline) -> tuple[str | None, bool]:
        """(status before, whether this request canceled a queued job)."""
        rec = decode_record(p.hgetall(rec_w.key))
        if not rec:
            return None, False
        status = rec.get("status")
        if status in TERMINAL or rec.get("cancel_requested") == "1":
            return status, False
        p.multi()
        p.hset(rec_w.key, "cancel_requested", "1")
        if status == "queued":
            rec_w._terminal(p, "canceled", {"finished_at": now()}, {"stage": "queued"})
        else:
            rec_w._xadd(p, "cancel_requested", {"status": status})
        return status, status == "queued"

    status, dequeue = _transaction(r, flag, rec_w.key)
    if dequeue:
        from rq.exceptions import InvalidJobOperation, NoSuchJobError
        from rq.job import Job

        # if a worker took it meanwhile, its begin() sees the cancel
        with contextlib.suppress(NoSuchJobError, InvalidJobOperation):
            Job.fetch(job_id, connection=r).cancel()
    return status
