"""/v1/jobs/{id}/motion.json | motion.bvh | motion.glb | motion.npz: the results of a succeeded
job.

`?sample=i` picks a sample (0 = best). JSON is the stored DESIGN.md motion; BVH, glTF and the
AMASS-style npz are written from it on request (`models.export.motion_to_bvh`,
`models.gltf.motion_to_glb`, `models.amass.motion_to_npz`), each in a child process
(`service.exports`); a writer that is not installed in this build answers 404 with a problem
detail.
"""

from __future__ import annotations

from typing import Annotated, cast

import anyio
import numpy as np
from fastapi import APIRouter, Depends, Query
from fastapi.responses import Response

from jobs.state import decode_motion_bytes
from models.request import Motion
from service import problems
from service.auth import caller
from service.context import Ctx, ServiceContext
from service.problems import ProblemError
from service.routes.jobs import ExistingJob

router = APIRouter(prefix="/v1/jobs", tags=["results"], dependencies=[Depends(caller)])

SampleIndex = Annotated[int, Query(ge=0, le=7, description="Sample index, 0 = best.")]


async def _motion_bytes(ctx: ServiceContext, rec: dict, sample: int) -> bytes:
    job_id, status = rec["id"], rec.get("status")
    if status != "succeeded":
        raise ProblemError(
            409,
            "job_not_succeeded",
            f"job {job_id} is {status}; results exist "
            "once it has succeeded" + (" (see its error)" if status == "failed" else ""),
        )
    n = int(rec.get("samples", 1))
    if sample >= n:
        raise ProblemError(
            404,
            "sample_not_found",
            f"job {job_id} has {n} sample(s); sample {sample} does not exist",
            field="sample",
        )
    blob = await ctx.aredis.get(ctx.keys.result(job_id, sample))
    if blob is None:
        raise ProblemError(410, "job_expired", f"the results of job {job_id} have expired")
    return decode_motion_bytes(cast(bytes, blob))  # no decode_responses: bytes


def _attachment(data: str | bytes, media_type: str, rec: dict, sample: int, ext: str) -> Response:
    """A download named after the job and sample."""
    name = f"{rec['id']}-{sample}.{ext}"
    return Response(
        data,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


MOTION_JSON_RESPONSES = {
    200: {"description": "The motion (DESIGN.md motion JSON).", "model": Motion},
    **problems.responses(404, 409, 410, 422),
}


@router.get(
    "/{job_id}/motion.json",
    operation_id="get_motion_json",
    summary="Motion JSON",
    response_class=Response,
    responses=MOTION_JSON_RESPONSES,
)
async def motion_json(rec: ExistingJob, ctx: Ctx, sample: SampleIndex = 0):
    body = await _motion_bytes(ctx, rec, sample)
    return Response(body, media_type="application/json")


@router.get(
    "/{job_id}/motion.bvh",
    operation_id="get_motion_bvh",
    summary="Motion as BVH",
    response_class=Response,
    responses={
        200: {"description": "BVH text.", "content": {"text/plain": {}}},
        **problems.responses(404, 409, 410, 422),
    },
)
async def motion_bvh(rec: ExistingJob, ctx: Ctx, sample: SampleIndex = 0):
    body = await _motion_bytes(ctx, rec, sample)
    text = await ctx.exporter.write("bvh", body)
    return _attachment(text, "text/plain; charset=utf-8", rec, sample, "bvh")


@router.get(
    "/{job_id}/motion.glb",
    operation_id="get_motion_glb",
    summary="Motion as glTF",
    response_class=Response,
    responses={
        200: {
            "description": "Binary glTF 2.0: skinned body, animation, goal markers.",
            "content": {"model/gltf-binary": {}},
        },
        **problems.responses(404, 409, 410, 422),
    },
)
async def motion_glb(
    rec: ExistingJob,
    ctx: Ctx,
    sample: SampleIndex = 0,
    include_scene: Annotated[bool, Query(description="Embed the scene mesh.")] = False,
    markers: Annotated[bool, Query(description="Goal spheres and key-joint paths.")] = True,
):
    body = await _motion_bytes(ctx, rec, sample)
    ctx.exporter.check("glb")
    scene = None
    if include_scene:
        scene_id = rec.get("scene_id", "")
        loaded = await anyio.to_thread.run_sync(
            lambda: ctx.scenes.get(scene_id) or ctx.scenes.rebuild(scene_id)
        )
        if loaded is None:
            raise ProblemError(
                404,
                "scene_not_found",
                f"scene {rec.get('scene_id')} is no longer in the cache; ask without include_scene",
            )
        scene = (np.asarray(loaded.vertices), np.asarray(loaded.faces))  # to the writer
    data = await ctx.exporter.write(
        "glb", body, scene=scene, include_scene=include_scene, markers=markers
    )
    return _attachment(data, "model/gltf-binary", rec, sample, "glb")


@router.get(
    "/{job_id}/motion.npz",
    operation_id="get_motion_npz",
    summary="Motion as AMASS-style npz",
    response_class=Response,
    responses={
        200: {
            "description": "numpy .npz in the AMASS / SMPL style: `poses` (F, 66) "
            "local axis-angle of the 22 joints (joint 0 global), `root_orient`, "
            "`pose_body`, `trans` (F, 3) the pelvis (m, Y-up), `mocap_framerate`, "
            "`up_axis`, `joint_names`, `parents`, `offsets` (our rest offsets, m); no "
            "`betas` (the body is not SMPL).",
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            },
        },
        **problems.responses(404, 409, 410, 422),
    },
)
async def motion_npz(rec: ExistingJob, ctx: Ctx, sample: SampleIndex = 0):
    body = await _motion_bytes(ctx, rec, sample)
    data = await ctx.exporter.write("npz", body)
    return _attachment(data, "application/octet-stream", rec, sample, "npz")
