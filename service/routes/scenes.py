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
from fastapi import APIRouter, Request, Response

from service import problems
from service.context import Ctx
from service.problems import ProblemError
from service.scenes import ingest_mesh, load_scene_record, register_scene, scene_resource
from service.schemas import SceneResource
from service.upload import receive_upload

FILE_FIELD = (
    "The mesh: .obj .ply .stl .glb .gltf, or a .zip; repeat the field for the files a mesh "
    "references (a .gltf's .bin buffers and its textures: `-F file=@x.gltf -F file=@x.bin`). "
    "Referenced files are found by their path relative to the mesh, else by base name; "
    "textures may be left out (materials are not used), buffers may not. Every mesh file (or "
    "zip) of one upload is part of the one scene, like the meshes in a zip."
)

router = APIRouter(prefix="/v1/scenes", tags=["scenes"])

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
            "description": "The same geometry was uploaded before: the existing scene.",
            "model": SceneResource,
        },
        201: {
            "description": "Created; a worker builds it (`processing`, then `ready`).",
            "headers": {
                "Location": {"schema": {"type": "string"}, "description": "The scene's URL."}
            },
        },
        **problems.responses(400, 413, 415, 422),
    },
)
async def create_scene(request: Request, ctx: Ctx):
    """Multipart upload: the mesh in `file` (repeated for a glTF's .bin and textures),
    optional `up_axis` (`y` | `z`) and `scale`. The scene id is the content address of the
    canonical geometry (the same files, sent as parts or in a zip, give the same id)."""
    s = ctx.settings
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
    return await register_scene(ctx, mesh)


@router.get(
    "/{scene_id}",
    operation_id="get_scene",
    response_model=SceneResource,
    response_model_exclude_none=True,
    summary="A scene and its build status",
    responses=problems.responses(404),
)
async def get_scene(scene_id: str, ctx: Ctx):
    rec = await load_scene_record(ctx, scene_id)
    if rec is None:
        raise ProblemError(
            404, "scene_not_found", f"no scene {scene_id}; upload it with POST /v1/scenes"
        )
    return scene_resource(scene_id, rec)


@router.delete(
    "/{scene_id}",
    status_code=204,
    operation_id="delete_scene",
    summary="Delete a scene",
    responses=problems.responses(404),
    response_class=Response,
)
async def delete_scene(scene_id: str, ctx: Ctx):
    """Removes the record and the cache entry; jobs already running keep their loaded copy."""
    rec = await load_scene_record(ctx, scene_id)
    if rec is None:
        raise ProblemError(404, "scene_not_found", f"no scene {scene_id}")
    await ctx.aredis.delete(ctx.keys.scene(scene_id))
    ctx.scenes.forget(scene_id)
    await anyio.to_thread.run_sync(ctx.store.delete, scene_id)
    return Response(status_code=204)
