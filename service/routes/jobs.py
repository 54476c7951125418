"""/v1/jobs: submit (validated against the task table and the scene before queueing), list,
status, cancel, Server-Sent Events. Every route answers only for the caller's own jobs.

A job's record is one Redis hash written by the worker as it goes, so a status poll is one
HGETALL. Submission order: the key (401 / 403) -> parse (422) -> the caller's Idempotency-Key
replay -> frames x samples (422) -> scene lookup, the caller's or shared (422 / 409; an evicted
scene's rebuild is queued) -> the validator (`models.validation`, no torch: 422 with the field
and reason) -> queue depth (503) -> the key's jobs in flight (429) -> record + `queued` event +
owner index + RQ job in one MULTI/EXEC -> 202 with `Location`.
"""

from __future__ import annotations

import re
import time
import uuid
from collections.abc import AsyncIterable
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, cast

import anyio
from fastapi import APIRouter, Depends, Header
from fastapi.responses import JSONResponse
from fastapi.sse import EventSourceResponse, ServerSentEvent
from rq import Retry
from rq.job import Callback

from jobs.records import STAGE_SPAN, fraction, request_cancel
from jobs.runtime import release_memory
from jobs.state import (
    TERMINAL,
    decode_record,
    encode_fields,
    event_fields,
    now,
    request_hash,
    text,
)
from models.request import JobRequest, PipelineError
from service import problems
from service.auth import Caller, caller
from service.context import Ctx, ListLimit, ServiceContext
from service.limits import admit_job, forget_job
from service.ownership import may_read_job
from service.problems import ProblemError
from service.scenes import enqueue_build, visible_scene
from service.schemas import JobList, JobResource

if TYPE_CHECKING:
    from models.scene.scene import Scene

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(caller)])
JOB_ID = re.compile(r"^[0-9a-f]{32}$")
STREAM_ID = re.compile(r"^\d+-\d+$")
XREAD_BLOCK_MAX_S = 2.0
# the RQ functions (by name: the API does not import worker/)
RUN_JOB, ON_JOB_FAILURE = "worker.jobs.run_job", "worker.jobs.on_job_failure"

JOB_LINK = {
    "GetJob": {
        "operationId": "get_job",
        "parameters": {"job_id": "$response.body#/id"},
        "description": "The job's status, progress, metrics and result links.",
    },
    "JobEvents": {
        "operationId": "job_events",
        "parameters": {"job_id": "$response.body#/id"},
        "description": "Follow the job as Server-Sent Events.",
    },
    "CancelJob": {
        "operationId": "cancel_job",
        "parameters": {"job_id": "$response.body#/id"},
        "description": "Cancel it.",
    },
    **{
        f"Motion{ext.capitalize()}": {
            "operationId": f"get_motion_{ext}",
            "parameters": {"job_id": "$response.body#/id"},
            "description": f"The motion as {ext} (once it has succeeded).",
        }
        for ext in ("json", "bvh", "glb", "npz")
    },
}


def _iso(ts: float | None) -> str | None:
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, UTC).isoformat().replace("+00:00", "Z")


def job_resource(rec: dict) -> dict:
    """The `JobResource` JSON of a record, built directly: a status poll is the hot path, so
    no model validation round-trip (tests check it against the model)."""
    job_id = rec["id"]
    base = f"/v1/jobs/{job_id}"
    status = rec.get("status", "queued")
    links = {"self": base, "events": f"{base}/events", "cancel": f"{base}/cancel"}
    if status == "succeeded":
        links |= {
            "motion_json": f"{base}/motion.json",
            "motion_bvh": f"{base}/motion.bvh",
            "motion_glb": f"{base}/motion.glb",
            "motion_npz": f"{base}/motion.npz",
        }
    stage = rec.get("stage", "queued")
    step, total = int(rec.get("step", 0)), int(rec.get("total", 0))
    if status == "queued":
        stage, frac = "queued", 0.0
    elif status == "succeeded":
        stage, frac = "done", 1.0
    elif stage in STAGE_SPAN:
        frac = fraction(stage, step, total)
    else:
        stage, frac = ("done" if stage == "done" else "queued"), 0.0
    out = {
        "id": job_id,
        "status": status,
        "scene_id": rec.get("scene_id", ""),
        "task": rec.get("task", ""),
        "created_at": _iso(rec.get("created_at", 0.0)),
        "started_at": _iso(rec.get("started_at")),
        "finished_at": _iso(rec.get("finished_at")),
        "attempts": int(rec.get("attempts", 0)),
        "cancel_requested": rec.get("cancel_requested") == "1",
        "progress": {"stage": stage, "step": step, "total": total, "fraction": frac},
        "metrics": rec.get("metrics"),
        "samples": rec.get("samples_metrics"),
        "seconds": rec.get("seconds"),
        "error": rec.get("error"),
        "links": links,
    }
    return {k: v for k, v in out.items() if v is not None}


async def load_job(ctx: ServiceContext, job_id: str, owner: str) -> dict:
    """The job record if `owner` submitted it, or a 404 / 410 problem (another key's job is as
    absent as one that never existed). A malformed id is a 404 before it touches Redis."""
    if JOB_ID.match(job_id):
        rec = decode_record(await ctx.aredis.hgetall(ctx.keys.job(job_id)))
        if rec:
            if may_read_job(ctx, rec, owner):
                return rec
            raise ProblemError(404, "job_not_found", f"no job {job_id}")
        gone = await ctx.aredis.get(ctx.keys.gone(job_id))
        if gone is not None and may_read_job(ctx, {"owner": text(gone)}, owner):
            raise ProblemError(
                410,
                "job_expired",
                f"job {job_id} finished more than "
                f"{ctx.settings.result_ttl_s} s ago; its results were deleted",
            )
    raise ProblemError(404, "job_not_found", f"no job {job_id}")


async def existing_job(job_id: str, ctx: Ctx, owner: Caller) -> dict[str, Any]:
    return await load_job(ctx, job_id, owner)


# the record of the caller's job; 404 / 410 if none
ExistingJob = Annotated[dict[str, Any], Depends(existing_job)]

IdempotencyKey = Annotated[
    str | None,
    Header(
        alias="Idempotency-Key",
        min_length=1,
        max_length=255,
        description="Retrying a POST with the same key returns the job the first one created "
        "(for `idempotency_ttl_s`); the same key with a different body is a 422.",
    ),
]


def _validate(validator: Any, scene: Scene, body: JobRequest) -> None:
    """The validator's checks, then the freed heap back to the OS: the first validation on a
    scene builds its planner and walkable maps (tens of MB of short-lived arrays) that glibc
    would otherwise keep in the API process."""
    try:
        validator.validate(scene, body)
    finally:
        release_memory()


async def _validated_scene(ctx: ServiceContext, req: JobRequest, owner: str) -> Scene:
    if not req.scene_id:
        raise ProblemError(
            422,
            "validation_error",
            "scene_id is required: upload a scene with POST /v1/scenes and pass its id",
            field="scene_id",
        )
    rec = await visible_scene(ctx, req.scene_id, owner)
    if rec is None:
        raise ProblemError(
            422,
            "scene_not_found",
            f"scene_id: no scene {req.scene_id}; upload it with POST /v1/scenes",
            field="scene_id",
        )
    if rec.get("status") == "processing":
        raise ProblemError(
            409,
            "scene_processing",
            f"scene {req.scene_id} is still being "
            "built; submit when GET /v1/scenes/{id} says ready",
            field="scene_id",
            headers={"Retry-After": "2"},
        )
    if rec.get("status") == "failed":
        detail = (rec.get("error") or {}).get("detail", "its build failed")
        raise ProblemError(
            422, "scene_failed", f"scene {req.scene_id} failed: {detail}", field="scene_id"
        )
    scene = await anyio.to_thread.run_sync(ctx.scenes.get, req.scene_id)
    if scene is None:
        await _rebuild(ctx, req.scene_id)
    return scene


async def _rebuild(ctx: ServiceContext, scene_id: str) -> NoReturn:
    """A ready scene whose built entry was evicted (or damaged): queue a build from its stored
    mesh and answer 409 (retry shortly), or 422 if the mesh is gone too."""
    if not await anyio.to_thread.run_sync(ctx.scenes.has_mesh, scene_id):
        raise ProblemError(
            422,
            "scene_not_found",
            f"scene {scene_id} is no longer in the scene cache and its mesh is gone; upload "
            "it again",
            field="scene_id",
        )
    await ctx.aredis.hset(ctx.keys.scene(scene_id), "status", "processing")
    await anyio.to_thread.run_sync(enqueue_build, ctx, scene_id)
    raise ProblemError(
        409,
        "scene_processing",
        f"scene {scene_id} is being rebuilt (its cache entry was evicted); submit when GET "
        "/v1/scenes/{id} says ready",
        field="scene_id",
        headers={"Retry-After": "5"},
    )


def _replay(rec: dict) -> JSONResponse:
    return JSONResponse(
        job_resource(rec),
        status_code=202,
        headers={"Location": f"/v1/jobs/{rec['id']}", "Idempotent-Replayed": "true"},
    )


@router.post(
    "",
    status_code=202,
    operation_id="create_job",
    response_model=JobResource,
    response_model_exclude_none=True,
    summary="Submit a motion job",
    responses={
        202: {
            "description": "Accepted and queued.",
            "links": JOB_LINK,
            "headers": {
                "Location": {"schema": {"type": "string"}, "description": "The job's URL."}
            },
        },
        **problems.responses(409, 410, 413, 422, 429, 503),
    },
)
async def create_job(
    body: JobRequest, ctx: Ctx, owner: Caller, idempotency_key: IdempotencyKey = None
):
    s, r = ctx.settings, ctx.aredis
    payload = body.model_dump(mode="json")
    digest = request_hash(payload)
    ikey = ctx.keys.idempotency(idempotency_key, owner) if idempotency_key else None
    if ikey:
        seen = await r.get(ikey)
        if seen is not None:
            if await _landed(ctx, text(seen)):
                return await _idempotent(ctx, text(seen), digest, owner)
            await r.delete(ikey)  # its submission failed (Redis went away): a fresh start

    if body.frames * body.samples > s.max_frame_samples:
        raise ProblemError(
            422,
            "job_too_large",
            f"frames x samples is {body.frames} x {body.samples} = "
            f"{body.frames * body.samples}; this server takes at most {s.max_frame_samples}",
            field="samples",
        )
    scene = await _validated_scene(ctx, body, owner)
    validator = await ctx.validator()
    try:
        await anyio.to_thread.run_sync(_validate, validator, scene, body)
    except PipelineError as e:
        raise ProblemError(422, e.code, e.detail, field=e.field) from None

    if await r.llen(ctx.jobs_queue.key) >= s.max_queued_jobs:
        raise ProblemError(
            503,
            "queue_full",
            f"{s.max_queued_jobs} jobs are waiting; retry later",
            headers={"Retry-After": "10"},
        )
    job_id = uuid.uuid4().hex
    await admit_job(ctx, owner, job_id)  # 429 past the key's jobs in flight
    if ikey and not await r.set(ikey, f"{job_id}:{digest}", nx=True, ex=s.idempotency_ttl_s):
        await forget_job(ctx, owner, job_id)
        return await _idempotent(ctx, text(await r.get(ikey) or b""), digest, owner)

    t = now()
    keep = s.result_ttl_s + s.job_timeout_s * (s.job_retries + 1)
    rec = {
        "id": job_id,
        "owner": owner,
        "status": "queued",
        "created_at": t,
        "scene_id": body.scene_id,
        "task": body.task,
        "request": payload,
        "attempts": 0,
        "stage": "queued",
        "samples": body.samples,
    }
    await anyio.to_thread.run_sync(_submit, ctx, rec, owner, keep)
    return JSONResponse(
        job_resource(rec), status_code=202, headers={"Location": f"/v1/jobs/{job_id}"}
    )


def _submit(ctx: ServiceContext, rec: dict[str, Any], owner: str, keep: int) -> None:
    """The record, its `queued` event, the owner's index and the RQ job in one MULTI/EXEC: a
    submission that fails (Redis gone) leaves nothing behind, one that succeeds is queued."""
    s, job_id, k = ctx.settings, rec["id"], ctx.keys
    with ctx.backend.sync.pipeline(transaction=True) as p:
        p.multi()  # explicit, so that RQ's enqueue adds to this transaction
        p.hset(k.job(job_id), mapping=encode_fields(rec))
        p.xadd(k.events(job_id), event_fields("queued", {"status": "queued"}))
        p.expire(k.job(job_id), keep)
        p.expire(k.events(job_id), keep)
        p.set(k.gone(job_id), owner, ex=s.result_ttl_s * 2 + s.tombstone_ttl_s)
        p.zadd(k.owner_jobs(owner), {job_id: rec["created_at"]})
        p.expire(k.owner_jobs(owner), keep)
        ctx.jobs_queue.enqueue_call(
            RUN_JOB,
            args=(job_id,),
            job_id=job_id,
            timeout=s.job_timeout_s,
            result_ttl=600,
            failure_ttl=s.result_ttl_s,
            retry=Retry(max=s.job_retries) if s.job_retries > 0 else None,
            on_failure=Callback(ON_JOB_FAILURE),
            pipeline=p,
        )
        p.execute()


async def _landed(ctx: ServiceContext, seen: str) -> bool:
    """Whether the job an Idempotency-Key maps to was queued (its tombstone is written with
    it); a submission that failed after claiming the key left none."""
    job_id = seen.partition(":")[0]
    return bool(JOB_ID.match(job_id)) and bool(await ctx.aredis.exists(ctx.keys.gone(job_id)))


async def _idempotent(ctx: ServiceContext, seen: str, digest: str, owner: str) -> JSONResponse:
    job_id, _, first_digest = seen.partition(":")
    if first_digest != digest:
        raise ProblemError(
            422,
            "idempotency_key_reused",
            "this Idempotency-Key was used for a "
            "different request body; use a new key for a new job",
            field="Idempotency-Key",
        )
    return _replay(await load_job(ctx, job_id, owner))


@router.get(
    "",
    operation_id="list_jobs",
    response_model=JobList,
    response_model_exclude_none=True,
    summary="The jobs this key submitted",
)
async def list_jobs(
    ctx: Ctx,
    owner: Caller,
    limit: ListLimit = 50,
):
    """Newest first, while their records last (`result_ttl_s` after they finished)."""
    r, index = ctx.aredis, ctx.keys.owner_jobs(owner)
    ids = [text(i) for i in cast("list[bytes]", await r.zrevrange(index, 0, limit - 1))]
    async with r.pipeline(transaction=False) as p:
        for job_id in ids:
            p.hgetall(ctx.keys.job(job_id))
        raws = await p.execute() if ids else []
    out, expired = [], []
    for job_id, raw in zip(ids, raws, strict=True):
        rec = decode_record(raw)
        if rec and may_read_job(ctx, rec, owner):
            out.append(job_resource(rec))
        else:
            expired.append(job_id)
    if expired:
        await r.zrem(index, *expired)
    return JSONResponse({"jobs": out})


@router.get(
    "/{job_id}",
    operation_id="get_job",
    response_model=JobResource,
    response_model_exclude_none=True,
    summary="Job status, progress, metrics, links",
    responses=problems.responses(404, 410),
)
async def get_job(rec: ExistingJob):
    return JSONResponse(job_resource(rec))


@router.post(
    "/{job_id}/cancel",
    operation_id="cancel_job",
    response_model=JobResource,
    response_model_exclude_none=True,
    summary="Cancel a job",
    responses=problems.responses(404, 409, 410),
)
async def cancel_job(job_id: str, ctx: Ctx, owner: Caller, _: ExistingJob):
    """A queued job is canceled at once; a running one stops within one sampler step
    (`cancel_requested` is true until then). Canceling a canceled job is a no-op."""
    before = await anyio.to_thread.run_sync(
        request_cancel, ctx.backend.sync, ctx.keys, ctx.settings, job_id
    )
    rec = await load_job(ctx, job_id, owner)
    if before in ("succeeded", "failed"):
        raise ProblemError(409, "job_finished", f"job {job_id} already {before}; nothing to cancel")
    return JSONResponse(job_resource(rec))


async def _cursor(
    last_event_id: Annotated[
        str | None,
        Header(alias="Last-Event-ID", description="Resume after this event id (stream id)."),
    ] = None,
) -> str:
    """Checked before the stream starts, so a bad id is a plain 422."""
    if last_event_id is not None and not STREAM_ID.match(last_event_id.strip()):
        raise ProblemError(
            422,
            "validation_error",
            "Last-Event-ID must be an event id of this stream, like 1767000000000-0",
            field="Last-Event-ID",
        )
    return (last_event_id or "0-0").strip()


@router.get(
    "/{job_id}/events",
    response_class=EventSourceResponse,
    operation_id="job_events",
    summary="Server-Sent Events of a job",
    responses=problems.responses(404, 410, 422),
)
async def job_events(
    job_id: str,
    ctx: Ctx,
    _: ExistingJob,
    cursor: Annotated[str, Depends(_cursor)],
) -> AsyncIterable[ServerSentEvent]:
    """Events: `queued`, `started`, `progress` (every sampler step: stage, step, total,
    fraction), `preview` (Stage 1 key joints, world positions), `cancel_requested`,
    `requeued` (its worker died), and one final `succeeded` | `failed` | `canceled`, after
    which the stream ends. Each event's id is its Redis stream id: reconnect with
    `Last-Event-ID` to resume. Idle streams carry a comment line every `sse_heartbeat_s`."""
    key = ctx.keys.events(job_id)
    heartbeat_s = ctx.settings.sse_heartbeat_s
    # a blocking read shorter than the Redis client's socket timeout (redis-py: 5 s), or an
    # idle stream (a job waiting in a long queue) dies of a read timeout
    block_ms = max(1, int(min(heartbeat_s, XREAD_BLOCK_MAX_S) * 1000))
    beat = time.monotonic()
    while True:
        # RESP2 without decode_responses: [[stream, [(id, {field: value}), ...]]], all bytes
        got = cast(
            "list[tuple[bytes, list[tuple[bytes, dict[bytes, bytes]]]]]",
            await ctx.aredis.xread({key: cursor}, count=200, block=block_ms),
        )
        if not got:
            status = await ctx.aredis.hget(ctx.keys.job(job_id), "status")
            if status is None or text(status) in TERMINAL:
                return
            if time.monotonic() - beat >= heartbeat_s:
                beat = time.monotonic()
                yield ServerSentEvent(comment="heartbeat")
            continue
        beat = time.monotonic()
        for _name, entries in got:
            for sid, fields in entries:
                cursor = sid.decode()
                event = fields[b"event"].decode()
                yield ServerSentEvent(event=event, id=cursor, raw_data=fields[b"data"].decode())
                if event in TERMINAL:
                    return
