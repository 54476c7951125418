"""/v1/scenes: upload (streamed, validated, content-addressed), read, delete.

The upload is parsed and validated in the API (size 413, format 415, mesh checks 422 - the
cheap part of ingest: parse, weld, hash), which also gives the content address. Building the
SDF grid, floor and BPS basis (seconds) happens on a worker: the new resource is `processing`
until it is `ready` (or `failed`). The same geometry uploaded again returns the existing
resource (200) instead of creating one (201).
"""

from __future__ import annotations

import math
import re

import anyio
from fastapi import APIRouter, Depends, Request, Response
from fastapi.responses import JSONResponse

from models.scene.errors import SceneError
from models.scene.ingest import ingest
from service import problems
from service.context import ServiceContext, get_ctx
from service.problems import ProblemError
from service.schemas import SceneResource, iso
from service.state import decode_record, encode_fields, now
from service.upload import receive_upload
from worker.jobs import scene_summary, stage_mesh

router = APIRouter(prefix="/v1/scenes", tags=["scenes"])
SCENE_ID = re.compile(r"^[0-9a-f]{64}$")

UPLOAD_BODY = {
    "required": True,
    "content": {"multipart/form-data": {"schema": {
        "type": "object", "required": ["file"],
        "properties": {
            "file": {"type": "string", "format": "binary", "description":
                     "The mesh: .obj .ply .stl .glb .gltf, or a .zip (glTF with its .bin and "
                     "textures, or several meshes that form one scene)."},
            "up_axis": {"type": "string", "enum": ["y", "z"], "default": "y",
                        "description": "Up axis of the file; Z-up is rotated to +Y up."},
            "scale": {"type": "number", "default": 1.0, "exclusiveMinimum": 0,
                      "description": "Multiplies coordinates to get meters (0.01 for cm)."},
        },
    }}},
}


def scene_resource(scene_id: str, rec: dict) -> dict:
    out = {"id": scene_id, "status": rec.get("status", "processing"),
           "created_at": iso(rec.get("created_at")), "links": {"self": f"/v1/scenes/{scene_id}"}}
    for k in ("source", "triangles", "bounds", "floor", "grid", "error"):
        if rec.get(k) is not None:
            out[k] = rec[k]
    return SceneResource.model_validate(out).model_dump(mode="json", exclude_none=True)


async def load_scene_record(ctx: ServiceContext, scene_id: str) -> dict | None:
    """The scene's record; a scene that is in the cache without one (built by `goalmotion
    scene ingest`) gets a `ready` record made from its metadata."""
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


def _parse_fields(fields: dict[str, str]) -> tuple[str, float]:
    up_axis = fields.get("up_axis", "y").strip().lower() or "y"
    if up_axis not in ("y", "z"):
        raise ProblemError(422, "validation_error", f"up_axis must be 'y' or 'z', not {up_axis!r}",
                           field="up_axis")
    raw = fields.get("scale", "1").strip() or "1"
    try:
        scale = float(raw)
    except ValueError:
        scale = math.nan
    if not (math.isfinite(scale) and scale > 0):
        raise ProblemError(422, "validation_error",
                           f"scale must be a positive number, not {raw!r}", field="scale")
    return up_axis, scale


@router.post(
    "", status_code=201, operation_id="create_scene", response_model=SceneResource,
    response_model_exclude_none=True, summary="Upload a scene mesh",
    openapi_extra={"requestBody": UPLOAD_BODY},
    responses={
        200: {"description": "The same geometry was uploaded before: the existing scene.",
              "model": SceneResource},
        201: {"description": "Created; a worker builds it (`processing`, then `ready`).",
              "headers": {"Location": {"schema": {"type": "string"},
                                       "description": "The scene's URL."}}},
        **problems.responses(400, 413, 415, 422),
    },
)
async def create_scene(request: Request, ctx: ServiceContext = Depends(get_ctx)):
    """Multipart upload: the mesh in `file`, optional `up_axis` (`y` | `z`) and `scale`.
    The scene id is the content address of the canonical geometry."""
    s = ctx.settings
    spool = s.upload_dir or (s.scene_root() / "tmp")
    up = await receive_upload(request, spool, s.max_upload_bytes)
    try:
        up_axis, scale = _parse_fields(up.fields)
        try:
            mesh = await anyio.to_thread.run_sync(ingest, up.path, ctx.scenes.cache.config,
                                                  up_axis, scale)
        except SceneError as e:
            raise ProblemError(e.status, e.code, e.detail, field="file") from None
    finally:
        up.cleanup()
    scene_id = mesh.key
    key = ctx.keys.scene(scene_id)
    existing = await load_scene_record(ctx, scene_id)
    if existing and existing.get("status") in ("processing", "ready"):
        return JSONResponse(scene_resource(scene_id, existing), status_code=200,
                            headers={"Location": f"/v1/scenes/{scene_id}"})
    created = await ctx.aredis.hsetnx(key, "status", "processing")
    if not created and not existing:  # a concurrent upload of the same scene won
        rec = decode_record(await ctx.aredis.hgetall(key))
        return JSONResponse(scene_resource(scene_id, rec), status_code=200,
                            headers={"Location": f"/v1/scenes/{scene_id}"})
    rec = {"status": "processing", "created_at": now(), "source": mesh.source,
           "triangles": len(mesh.faces), "bounds": mesh.bounds.round(5).tolist()}
    await ctx.aredis.hdel(key, "error")
    await ctx.aredis.hset(key, mapping=encode_fields(rec))
    await anyio.to_thread.run_sync(stage_mesh, ctx.store, mesh)
    await anyio.to_thread.run_sync(lambda: ctx.scenes_queue.enqueue_call(
        "worker.jobs.build_scene", args=(scene_id,), job_id=f"scene-{scene_id}",
        timeout=s.job_timeout_s, result_ttl=60, failure_ttl=24 * 3600))
    return JSONResponse(scene_resource(scene_id, rec), status_code=201,
                        headers={"Location": f"/v1/scenes/{scene_id}"})


@router.get(
    "/{scene_id}", operation_id="get_scene", response_model=SceneResource,
    response_model_exclude_none=True, summary="A scene and its build status",
    responses=problems.responses(404),
)
async def get_scene(scene_id: str, ctx: ServiceContext = Depends(get_ctx)):
    rec = await load_scene_record(ctx, scene_id)
    if rec is None:
        raise ProblemError(404, "scene_not_found", f"no scene {scene_id}; upload it with "
                           "POST /v1/scenes")
    return scene_resource(scene_id, rec)


@router.delete(
    "/{scene_id}", status_code=204, operation_id="delete_scene", summary="Delete a scene",
    responses=problems.responses(404), response_class=Response,
)
async def delete_scene(scene_id: str, ctx: ServiceContext = Depends(get_ctx)):
    """Removes the record and the cache entry; jobs already running keep their loaded copy."""
    rec = await load_scene_record(ctx, scene_id)
    if rec is None:
        raise ProblemError(404, "scene_not_found", f"no scene {scene_id}")
    await ctx.aredis.delete(ctx.keys.scene(scene_id))
    ctx.scenes.forget(scene_id)
    await anyio.to_thread.run_sync(ctx.store.delete, scene_id)
    return Response(status_code=204)
