"""/v1/scenes: upload (streamed, validated, content-addressed), read, delete.

The upload is parsed and validated in the API (size 413, format 415, mesh checks 422 - the
cheap part of ingest: parse, weld, hash), which also gives the content address. Building the
SDF grid, floor and BPS basis (seconds) happens on a worker: the new resource is `processing`
until it is `ready` (or `failed`). The same geometry uploaded again returns the existing
resource (200) instead of creating one (201).
"""

from __future__ import annotations

import math
from pathlib import PurePosixPath

import anyio
from fastapi import APIRouter, Depends, Request, Response

from jobs.scenes import mesh_blob_key
from jobs.state import text
from service import problems
from service.auth import Caller, caller
from service.context import Ctx, ListLimit, ServiceContext
from service.limits import count_upload
from service.ownership import is_shared, release_scene
from service.problems import ProblemError
from service.scenes import (
    SCENE_LINKS,
    ingest_mesh,
    register_scene,
    scene_resource,
    visible_scene,
)
from service.schemas import SceneList, SceneResource
from service.upload import receive_upload

FILE_FIELD = (
    "The mesh: .obj .ply .stl .glb .gltf, or a .zip; repeat the field for the files a mesh "
    "references (a .gltf's .bin buffers and its textures: `-F file=@x.gltf -F file=@x.bin`). "
    "Referenced files are found by their path relative to the mesh, else by base name; "
    "textures may be left out (materials are not used), buffers may not. Every mesh file (or "
    "zip) of one upload is part of the one scene, like the meshes in a zip."
)

router = APIRouter(prefix="/v1/scenes", tags=["scenes"], dependencies=[Depends(caller)])

UPLOAD_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["file"],
                "properties": {
                    "file": {
                        "type": "array",
                        "minItems": 1,
                        "items": {"type": "string", "format": "binary"},
                        "description": FILE_FIELD,
                    },
                    "up_axis": {
                        "type": "string",
                        "enum": ["y", "z"],
                        "default": "y",
                        "description": "Up axis of the file; Z-up is rotated to +Y up.",
                    },
                    "scale": {
                        "type": "number",
                        "default": 1.0,
                        "exclusiveMinimum": 0,
                        "description": "Multiplies coordinates to get meters (0.01 for cm).",
                    },
                },
            },
        }
    },
}


def _missing_file_hint(missing: list[str]) -> str:
    parts = " ".join(f"-F file=@{PurePosixPath(m).name}" for m in missing)
    what = "them as more `file` parts" if len(missing) > 1 else "it as another `file` part"
    return f"; add {what} of the upload ({parts}), or upload a zip of the folder"


def _parse_fields(fields: dict[str, str]) -> tuple[str, float]:
    up_axis = fields.get("up_axis", "y").strip().lower() or "y"
    if up_axis not in ("y", "z"):
        raise ProblemError(
            422, "validation_error", f"up_axis must be 'y' or 'z', not {up_axis!r}", field="up_axis"
        )
    raw = fields.get("scale", "1").strip() or "1"
    try:
        scale = float(raw)
    except ValueError:
        scale = math.nan
    if not (math.isfinite(scale) and scale > 0):
        raise ProblemError(
            422, "validation_error", f"scale must be a positive number, not {raw!r}", field="scale"
        )
    return up_axis, scale


@router.post(
    "",
    status_code=201,
    operation_id="create_scene",
    response_model=SceneResource,
    response_model_exclude_none=True,
    summary="Upload a scene mesh",
    openapi_extra={"requestBody": UPLOAD_BODY},
    responses={
        200: {
            "description": "This key uploaded the same geometry before: its scene.",
            "model": SceneResource,
            "links": SCENE_LINKS,
        },
        201: {
            "description": "Created; a worker builds it (`processing`, then `ready`).",
            "links": SCENE_LINKS,
            "headers": {
                "Location": {"schema": {"type": "string"}, "description": "The scene's URL."}
            },
        },
        **problems.responses(400, 413, 415, 422, 429),
    },
)
async def create_scene(request: Request, ctx: Ctx, owner: Caller):
    """Multipart upload: the mesh in `file` (repeated for a glTF's .bin and textures),
    optional `up_axis` (`y` | `z`) and `scale`. The scene id is the content address of the
    canonical geometry (the same files, sent as parts or in a zip, give the same id): a key
    that uploads geometry another key has uploaded gets the same scene (201, then 200)."""
    s = ctx.settings
    await count_upload(ctx, owner)
    spool = s.upload_dir or (s.scene_root() / "tmp")
    config = ctx.scenes.cache.config
    up = await receive_upload(
        request, spool, s.max_upload_bytes, max_files=config.max_archive_members
    )
    try:
        up_axis, scale = _parse_fields(up.fields)
        mesh = await ingest_mesh(ctx, up.files, up_axis, scale, field="file")
    except ProblemError as e:
        if e.extra.get("missing"):  # a glTF's buffer was not sent
            e.detail += _missing_file_hint(e.extra["missing"])
        raise
    finally:
        up.cleanup()
    return await register_scene(ctx, mesh, owner)


@router.get(
    "",
    operation_id="list_scenes",
    response_model=SceneList,
    response_model_exclude_none=True,
    summary="The scenes this key uploaded",
)
async def list_scenes(
    ctx: Ctx,
    owner: Caller,
    limit: ListLimit = 50,
):
    """Newest first. Sample scenes are listed at `GET /v1/sample-scenes`."""
    ids = sorted(text(i) for i in await ctx.aredis.smembers(ctx.keys.owner_scenes(owner)))
    out = []
    for scene_id in ids:
        rec = await visible_scene(ctx, scene_id, owner)
        if rec is None:  # deleted meanwhile
            await ctx.aredis.srem(ctx.keys.owner_scenes(owner), scene_id)
            continue
        out.append(scene_resource(scene_id, rec))
    out.sort(key=lambda r: r.get("created_at") or "", reverse=True)
    return {"scenes": out[:limit]}


async def owned_scene(ctx: ServiceContext, scene_id: str, owner: str) -> dict:
    """The scene's record if `owner` may read it, else 404 (another key's scene is as absent
    as one that never existed)."""
    rec = await visible_scene(ctx, scene_id, owner)
    if rec is None:
        raise ProblemError(
            404, "scene_not_found", f"no scene {scene_id}; upload it with POST /v1/scenes"
        )
    return rec


@router.get(
    "/{scene_id}",
    operation_id="get_scene",
    response_model=SceneResource,
    response_model_exclude_none=True,
    summary="A scene and its build status",
    responses=problems.responses(404),
)
async def get_scene(scene_id: str, ctx: Ctx, owner: Caller):
    return scene_resource(scene_id, await owned_scene(ctx, scene_id, owner))


@router.delete(
    "/{scene_id}",
    status_code=204,
    operation_id="delete_scene",
    summary="Delete a scene",
    responses=problems.responses(403, 404),
    response_class=Response,
)
async def delete_scene(scene_id: str, ctx: Ctx, owner: Caller):
    """Removes this key's scene. Another key that uploaded the same geometry keeps it; when no
    key has it any more the record, the built entry and the stored mesh go. Queued jobs on it
    then fail (`scene_deleted`); running ones keep their loaded copy. Sample scenes are shared
    and cannot be deleted (403)."""
    rec = await owned_scene(ctx, scene_id, owner)
    if is_shared(rec):
        raise ProblemError(
            403, "scene_read_only", f"scene {scene_id} is a shared sample scene; it stays"
        )
    if await release_scene(ctx, scene_id, owner) > 0:
        return Response(status_code=204)
    await ctx.aredis.delete(ctx.keys.scene(scene_id), ctx.keys.scene_owners(scene_id))
    ctx.scenes.forget(scene_id)

    def remove() -> None:
        ctx.store.delete(scene_id)
        ctx.meshes.delete(mesh_blob_key(scene_id))

    await anyio.to_thread.run_sync(remove)
    return Response(status_code=204)
