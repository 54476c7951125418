"""Scene resources on the API side: the record a client reads, and `register_scene`, the one
way an ingested mesh becomes a scene (an upload, `POST /v1/scenes`, or a sample scene,
`POST /v1/sample-scenes/{name}`): an existing scene is returned as it is (200); a new one gets
a `processing` record, its canonical mesh is staged in the blob store and a build is queued
for a worker (201).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import anyio
from fastapi.responses import JSONResponse

from jobs.scenes import mesh_blob_key, scene_summary, write_mesh
from jobs.state import decode_record, encode_fields, now
from models.scene.errors import SceneError
from models.scene.store import BlobStore
from service.context import ServiceContext
from service.ownership import claim_scene, may_read_scene
from service.problems import ProblemError
from service.schemas import SceneResource, iso

if TYPE_CHECKING:
    from models.scene.formats import SceneMesh

SCENE_ID = re.compile(r"^[0-9a-f]{64}$")
BUILD_SCENE = "worker.jobs.build_scene"  # the RQ function (by name: no import of worker/)


# OpenAPI links of a scene-creating response (clients and stateful fuzzers follow them)
SCENE_LINKS = {
    "GetScene": {
        "operationId": "get_scene",
        "parameters": {"scene_id": "$response.body#/id"},
        "description": "The scene and its build status.",
    },
    "SceneMesh": {
        "operationId": "get_scene_mesh",
        "parameters": {"scene_id": "$response.body#/id"},
        "description": "The scene's canonical mesh as binary glTF.",
    },
    "DeleteScene": {
        "operationId": "delete_scene",
        "parameters": {"scene_id": "$response.body#/id"},
        "description": "Delete it (this key's copy).",
    },
    "CreateJob": {
        "operationId": "create_job",
        "requestBody": {"scene_id": "$response.body#/id"},
        "description": "Submit a motion job in this scene (once it is ready).",
    },
}


def scene_resource(scene_id: str, rec: dict) -> dict:
    out = {
        "id": scene_id,
        "status": rec.get("status", "processing"),
        "created_at": iso(rec.get("created_at")),
        "links": {"self": f"/v1/scenes/{scene_id}"},
    }
    for k in ("source", "triangles", "bounds", "floor", "grid", "error"):
        if rec.get(k) is not None:
            out[k] = rec[k]
    out["shared"] = rec.get("shared") == "1"
    return SceneResource.model_validate(out).model_dump(mode="json", exclude_none=True)


async def load_scene_record(ctx: ServiceContext, scene_id: str) -> dict | None:
    """The scene's record, whoever owns it; a scene that is in the cache without one (built by
    `goalmotion scene ingest`, or its record lost with Redis's data) gets a `ready` record
    from its metadata, with no owners: the open mode sees it, a key once it uploads it. A
    malformed id is None before it touches Redis or the disk."""
    if not SCENE_ID.match(scene_id):
        return None
    rec = decode_record(await ctx.aredis.hgetall(ctx.keys.scene(scene_id)))
    if rec:
        return rec
    scene = await anyio.to_thread.run_sync(ctx.scenes.get, scene_id)
    if scene is None:
        return None
    rec = {"status": "ready", "created_at": now(), **scene_summary(scene)}
    await ctx.aredis.hset(ctx.keys.scene(scene_id), mapping=encode_fields(rec))
    return rec


async def visible_scene(ctx: ServiceContext, scene_id: str, owner: str) -> dict | None:
    """The scene's record if `owner` may read it (theirs, or shared), else None."""
    rec = await load_scene_record(ctx, scene_id)
    if rec is None or not await may_read_scene(ctx, scene_id, rec, owner):
        return None
    return rec


async def ingest_mesh(
    ctx: ServiceContext, path: Path | list[Path], up_axis: str, scale: float, field: str
) -> SceneMesh:
    """Parse, weld and hash a mesh file, or a mesh with the files it references (the cheap
    part of ingest), in a child process (`service.parsing`); a refused mesh is a problem on
    `field` (with the error's extras, e.g. `missing`: the files a glTF needs that were not
    given)."""
    try:
        return await ctx.parser.parse(path, ctx.scenes.cache.config, up_axis, scale)
    except SceneError as e:
        extra: dict[str, Any] = dict(e.extra)
        raise ProblemError(e.status, e.code, e.detail, field=field, **extra) from None


def stage_mesh(store: BlobStore, mesh: SceneMesh) -> None:
    """Write a canonical mesh to the mesh store: what the worker's `build_scene` builds from,
    and rebuilds from when the built entry was evicted or damaged."""
    key = mesh_blob_key(mesh.key)
    staged = store.staging_path(key)
    try:
        with open(staged, "wb") as f:
            write_mesh(f, mesh)
        store.put(key, staged)
    finally:
        staged.unlink(missing_ok=True)


async def register_scene(
    ctx: ServiceContext,
    mesh: SceneMesh,
    owner: str,
    source: dict[str, Any] | None = None,
    shared: bool = False,
) -> JSONResponse:
    """The scene resource of an ingested mesh for `owner`: 200 with the scene that has its
    content address if `owner` had it already, else 201 (a new claim on an existing scene, or
    a new `processing` scene whose build is queued). `source` replaces the mesh's own source
    description; `shared` marks a sample scene (every key reads it, none deletes it)."""
    scene_id = mesh.key
    key = ctx.keys.scene(scene_id)
    headers = {"Location": f"/v1/scenes/{scene_id}"}
    existing = await load_scene_record(ctx, scene_id)
    if existing and existing.get("status") in ("processing", "ready"):
        if shared and existing.get("shared") != "1":
            await ctx.aredis.hset(key, "shared", "1")
            existing["shared"] = "1"
        new = False if shared else await claim_scene(ctx, scene_id, owner)
        return JSONResponse(
            scene_resource(scene_id, existing), status_code=201 if new else 200, headers=headers
        )
    if not await ctx.aredis.hsetnx(key, "status", "processing") and not existing:
        rec = await load_scene_record(ctx, scene_id)  # a concurrent request won
        if not shared:
            await claim_scene(ctx, scene_id, owner)
        return JSONResponse(scene_resource(scene_id, rec or {}), status_code=200, headers=headers)
    rec = {
        "status": "processing",
        "created_at": now(),
        "source": source or mesh.source,
        "triangles": len(mesh.faces),
        "bounds": mesh.bounds.round(5).tolist(),
        "shared": "1" if shared else None,
    }
    await ctx.aredis.hdel(key, "error")
    await ctx.aredis.hset(key, mapping=encode_fields(rec))
    if not shared:
        await claim_scene(ctx, scene_id, owner)
    await anyio.to_thread.run_sync(stage_mesh, ctx.meshes, mesh)
    await anyio.to_thread.run_sync(enqueue_build, ctx, scene_id)
    return JSONResponse(scene_resource(scene_id, rec), status_code=201, headers=headers)


def enqueue_build(ctx: ServiceContext, scene_id: str) -> None:
    """Queue a worker's build of the scene from its stored mesh (sync: RQ)."""
    ctx.scenes_queue.enqueue_call(
        BUILD_SCENE,
        args=(scene_id,),
        job_id=f"scene-{scene_id}",
        timeout=ctx.settings.job_timeout_s,
        result_ttl=60,
        failure_ttl=24 * 3600,
    )
