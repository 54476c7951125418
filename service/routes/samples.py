"""Sample scenes (the meshes shipped in `../shared/data/scenes/`) and scene meshes for viewers.

- `GET /v1/sample-scenes`: the sample scenes a client can pick.
- `POST /v1/sample-scenes/{name}`: make a sample a scene resource, exactly as if its file had
  been uploaded to `POST /v1/scenes` (same content address, same build on a worker).
- `GET /v1/scenes/{scene_id}/mesh.glb`: the scene's canonical geometry (meters, +Y up, after
  ingest) as a small binary glTF, decimated if large: what the web client draws and picks on.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

import anyio
from fastapi import APIRouter, Depends, Path
from fastapi.responses import Response
from pydantic import BaseModel, Field

from jobs.scenes import load_staged_mesh
from service import problems
from service.auth import Caller, caller
from service.context import Ctx
from service.limits import count_upload
from service.problems import ProblemError
from service.scenes import SCENE_LINKS, ingest_mesh, register_scene, visible_scene
from service.schemas import SceneResource

if TYPE_CHECKING:
    from models.scene.formats import SceneMesh
    from models.scene.scene import Scene

router = APIRouter(tags=["scenes"], dependencies=[Depends(caller)])
GLB_MEDIA_TYPE = "model/gltf-binary"


@dataclass(frozen=True)
class Sample:
    folder: str
    file: str
    title: str
    good_for: str
    up_axis: str = "y"
    generated: bool = False  # made by committed code (`models.scene.climbing_wall`), not shared


SAMPLES: tuple[Sample, ...] = (
    Sample(
        "polyhaven_wooden_table_02",
        "wooden_table_02_1k.gltf",
        "Wooden table",
        "reach onto / across a table",
    ),
    Sample("polyhaven_sofa_03", "sofa_03_1k.gltf", "Sofa", "sit; hands on armrests"),
    Sample("habitat_chair", "chair.glb", "Chair", "sit (no armrests)"),
    Sample(
        "polyhaven_painted_wooden_stool",
        "painted_wooden_stool_1k.gltf",
        "Stool",
        "sit without backrest, step up",
    ),
    Sample(
        "polyhaven_wooden_bookshelf_worn",
        "wooden_bookshelf_worn_1k.gltf",
        "Bookshelf",
        "hand to a point on a shelf",
    ),
    Sample(
        "polyhaven_painted_wooden_cabinet",
        "painted_wooden_cabinet_1k.gltf",
        "Cabinet",
        "reach top / handles",
    ),
    Sample(
        "polyhaven_painted_wooden_cabinet_02",
        "painted_wooden_cabinet_02_1k.gltf",
        "Tall cabinet",
        "overhead reach (top out of reach)",
    ),
    Sample("habitat_fridge", "fridge_assembled_closed_yup.glb", "Fridge", "reach handles / top"),
    Sample(
        "adept_kitchen",
        "adept_kitchen_assembled_visual_yup.glb",
        "Kitchen",
        "reach in clutter: wall cabinets, microwave, counter",
    ),
    Sample(
        "drake_furnished_living_room_composite",
        "furnished_living_room_geometry_yup.glb",
        "Furnished living room",
        "reach in clutter, sit",
    ),
    Sample(
        "drake_living_room_shell", "living_room.gltf", "Living room (walls)", "walls, door, ceiling"
    ),
    Sample(
        "habitat_simple_room",
        "simple_room.glb",
        "Simple room (Z-up source)",
        "smoke test",
        up_axis="z",
    ),
    Sample(
        "recast_nav_test", "nav_test.obj", "Navigation test level", "stairs, ramps, ledges (large)"
    ),
    Sample("recast_dungeon", "dungeon.obj", "Dungeon", "many staircases (large)"),
    Sample(
        "climbing_wall",
        "climbing_wall.glb",
        "Climbing wall (procedural)",
        "climb: hands and feet on holds",
        generated=True,
    ),
)
BY_NAME = {s.folder: s for s in SAMPLES}


class SampleScene(BaseModel):
    name: str = Field(description="Folder name under the shared scenes directory; POST it.")
    title: str = Field(description="A short human title.")
    good_for: str = Field(description="What the scene is good for.")
    file: str = Field(description="The mesh file that is ingested.")
    up_axis: str = Field(description="Up axis the file is ingested with.")
    available: bool = Field(description="The file exists on this server.")


def _path(sample: Sample):
    from models.settings import get_settings

    if sample.generated:
        from models.scene.climbing_wall import VERSION

        stem, ext = sample.file.rsplit(".", 1)
        return _generated(get_settings().cache_dir / "samples" / f"{stem}-v{VERSION}.{ext}")
    return get_settings().scenes_dir / sample.folder / sample.file


def _generated(path):
    """The procedural climbing wall's GLB, written once (atomically) where the server caches."""
    if not path.exists():
        from models.scene.climbing_wall import climbing_wall

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.glb")
        climbing_wall().export(tmp)
        os.replace(tmp, path)
    return path


@router.get(
    "/v1/sample-scenes",
    operation_id="list_sample_scenes",
    response_model=list[SampleScene],
    summary="Sample scenes shipped with the server",
)
async def list_sample_scenes(ctx: Ctx):
    """The meshes in the shared scenes folder that `POST /v1/sample-scenes/{name}` turns into
    scene resources. Only those whose file exists on this server are listed."""
    out = []
    for s in SAMPLES:
        path = _path(s)
        if path.exists():
            out.append(
                SampleScene(
                    name=s.folder,
                    title=s.title,
                    good_for=s.good_for,
                    file=s.file,
                    up_axis=s.up_axis,
                    available=True,
                )
            )
    return out


@router.post(
    "/v1/sample-scenes/{name}",
    status_code=201,
    operation_id="use_sample_scene",
    response_model=SceneResource,
    response_model_exclude_none=True,
    summary="Make a sample scene a scene resource",
    responses={
        200: {
            "description": "Already a scene: the existing resource.",
            "model": SceneResource,
            "links": SCENE_LINKS,
        },
        201: {"description": "Registered; a worker builds it.", "links": SCENE_LINKS},
        **problems.responses(404, 422, 429),
    },
)
async def use_sample_scene(
    name: Annotated[
        str,
        Path(
            description="A sample's name (GET /v1/sample-scenes lists those on this server).",
            json_schema_extra={"enum": [s.folder for s in SAMPLES]},
        ),
    ],
    ctx: Ctx,
    owner: Caller,
):
    """Ingest a sample scene as if its file had been uploaded: 201 with a `processing` scene
    (a worker builds it), or 200 with the existing resource. Sample scenes are shared: every
    key can read and use them, none can delete them."""
    sample = BY_NAME.get(name)
    path = _path(sample) if sample else None
    if sample is None or path is None or not path.exists():
        raise ProblemError(
            404,
            "sample_scene_not_found",
            f"no sample scene {name!r}; GET /v1/sample-scenes lists them",
            field="scene",
        )
    await count_upload(ctx, owner)
    mesh = await ingest_mesh(ctx, path, sample.up_axis, 1.0, field="scene")
    return await register_scene(
        ctx, mesh, owner, source={**mesh.source, "sample": name}, shared=True
    )


@router.get(
    "/v1/scenes/{scene_id}/mesh.glb",
    operation_id="get_scene_mesh",
    summary="The scene's canonical mesh as binary glTF",
    response_class=Response,
    responses={
        200: {"content": {GLB_MEDIA_TYPE: {}}, "description": "Binary glTF 2.0."},
        **problems.responses(404),
    },
)
async def get_scene_mesh(scene_id: str, ctx: Ctx, owner: Caller):
    """Geometry after ingest (meters, +Y up; decimated to at most 60,000 triangles), for
    display and picking. Available while the scene is still `processing` (or rebuilding)."""
    rec = await visible_scene(ctx, scene_id, owner)
    if rec is None:
        raise ProblemError(
            404, "scene_not_found", f"no scene {scene_id}; upload it with POST /v1/scenes"
        )

    def build() -> bytes | None:
        from models.gltf import scene_to_glb

        # the stored mesh is there from upload to DELETE; the built entry is the fallback for
        # scenes built by `goalmotion scene ingest` (no stored mesh). Both loaders answer None
        # for files that a concurrent DELETE removes under them.
        mesh: SceneMesh | Scene | None = load_staged_mesh(ctx.meshes, scene_id)
        if mesh is None:
            mesh = ctx.scenes.get(scene_id)
        return scene_to_glb(mesh) if mesh is not None else None

    data = await anyio.to_thread.run_sync(build)
    if data is None:
        raise ProblemError(
            404,
            "scene_not_found",
            f"the mesh of scene {scene_id} is gone (deleted meanwhile, or its build failed); "
            "upload it again",
        )
    return Response(
        data,
        media_type=GLB_MEDIA_TYPE,
        headers={"Cache-Control": "private, max-age=86400, immutable"},
    )
