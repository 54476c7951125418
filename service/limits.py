"""Per-key limits and the request-body limit.

- `admit_job`: at most `max_jobs_in_flight` queued or running jobs per key (429 + Retry-After).
  The key's `active` set is pruned of finished jobs when it is read; a job is added first and
  counted after, so concurrent submissions can refuse one another but never overshoot.
- `count_upload`: at most `max_uploads_per_hour` scene registrations per key per UTC hour
  (a fixed window; 429 with the seconds left in the hour).
- `BodyLimit`: bodies other than a scene upload (which streams to disk under its own limit)
  are read up to `max_request_bytes`; past it the answer is 413 before any route runs.
"""

from __future__ import annotations

import json
import time
from typing import cast

from jobs.state import TERMINAL, text
from service.context import ServiceContext
from service.problems import PROBLEM_JSON, ProblemError, problem_body

UNREGISTERED_GRACE_S = 60  # an active entry without a record yet is a submission in progress


async def admit_job(ctx: ServiceContext, owner: str, job_id: str) -> None:
    s, r = ctx.settings, ctx.aredis
    key = ctx.keys.owner_active(owner)
    t = time.time()
    entries = cast("list[tuple[bytes, float]]", await r.zrange(key, 0, -1, withscores=True))
    if entries:
        async with r.pipeline(transaction=False) as p:
            for member, _ in entries:
                p.hget(ctx.keys.job(text(member)), "status")
            statuses = await p.execute()
        done = [
            m
            for (m, score), st in zip(entries, statuses, strict=True)
            if (st is not None and text(st) in TERMINAL)
            or (st is None and t - score > UNREGISTERED_GRACE_S)
        ]
        if done:
            await r.zrem(key, *done)
    async with r.pipeline(transaction=True) as p:
        p.zadd(key, {job_id: t})
        p.zcard(key)
        p.expire(key, s.job_timeout_s * (s.job_retries + 1) + UNREGISTERED_GRACE_S)
        _, n, _ = await p.execute()
    if n > s.max_jobs_in_flight:
        await r.zrem(key, job_id)
        raise ProblemError(
            429,
            "too_many_jobs",
            f"this key has {s.max_jobs_in_flight} jobs queued or running (the limit); submit "
            "more when one has finished",
            headers={"Retry-After": "5"},
        )


async def forget_job(ctx: ServiceContext, owner: str, job_id: str) -> None:
    """A submission admitted but not queued (refused later, e.g. the queue is full)."""
    await ctx.aredis.zrem(ctx.keys.owner_active(owner), job_id)


async def count_upload(ctx: ServiceContext, owner: str) -> None:
    limit = ctx.settings.max_uploads_per_hour
    t = time.time()
    hour = int(t // 3600)
    key = ctx.keys.owner_uploads(owner, hour)
    async with ctx.aredis.pipeline(transaction=True) as p:
        p.incr(key)
        p.expire(key, 3700)
        n, _ = await p.execute()
    if n > limit:
        left = max(1, int((hour + 1) * 3600 - t) + 1)
        raise ProblemError(
            429,
            "too_many_uploads",
            f"this key has made {limit} scene uploads this hour (the limit); retry in {left} s",
            headers={"Retry-After": str(left)},
        )


class BodyLimit:
    """ASGI middleware: bodies past `limit` bytes get 413 (scene uploads are exempt)."""

    def __init__(self, app, limit: int, exempt: tuple[tuple[str, str], ...]) -> None:
        self.app, self.limit, self.exempt = app, limit, exempt

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or (scope["method"], scope["path"]) in self.exempt:
            return await self.app(scope, receive, send)
        if scope["method"] in ("GET", "HEAD", "OPTIONS", "DELETE"):
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or ()).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await self._too_large(scope, send)
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.limit:
                return await self._too_large(scope, send)
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body, sent = b"".join(chunks), False

        async def replay():
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)

    async def _too_large(self, scope, send) -> None:
        payload = json.dumps(
            problem_body(
                413,
                "payload_too_large",
                f"the request body is larger than {self.limit:,} bytes (the limit)",
                instance=scope["path"],
            )
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", PROBLEM_JSON.encode()),
                    (b"content-length", str(len(payload)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": payload})
