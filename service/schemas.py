"""Response models of the HTTP API (pydantic v2), with descriptions and examples.

The job request body is the pipeline's own `JobRequest` and motion.json is `Motion` (both in
`models/request.py`), so the service validates exactly what the sampler accepts.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from models.tasks import GoalFrames, TaskName
from service.problems import Problem

JobStatus = Literal["queued", "running", "succeeded", "failed", "canceled"]
SceneStatus = Literal["processing", "ready", "failed"]
Stage = Literal["queued", "stage1", "stage2", "metrics", "done"]


def iso(ts: float | None) -> datetime | None:
    return None if ts is None else datetime.fromtimestamp(ts, UTC)


# ---------------------------------------------------------------------------------- scenes
class SceneLinks(BaseModel):
    self: str = Field(description="This scene.")


class SceneSource(BaseModel):
    model_config = ConfigDict(extra="allow")
    files: list[str] = Field(description="Uploaded file name(s).")
    formats: list[str] = Field(description="Detected formats (`zip:` prefix inside a zip).")
    raw_triangles: int = Field(description="Triangles before welding / clean-up.")
    triangles: int = Field(description="Triangles after canonicalization.")
    vertices: int = Field(description="Vertices after welding.")
    up_axis: Literal["y", "z"] = Field(description="Up axis of the upload.")
    scale: float = Field(description="Scale applied to get meters.")


class SceneFloor(BaseModel):
    y: float = Field(description="Floor height (m).")
    kind: str = Field(description="`mesh` (a detected floor) or `implicit` (a plane).")
    coverage: float = Field(description="Fraction of the footprint the floor covers.")


class SceneGrid(BaseModel):
    model_config = ConfigDict(extra="allow")
    origin: list[float] = Field(description="World position of grid point (0, 0, 0) (m).")
    voxel: float = Field(description="Grid spacing (m).")
    shape: list[int] = Field(description="Grid points along x, y, z.")
    voxel_coarsened: bool = Field(description="True if the cell cap forced a coarser voxel.")


class SceneResource(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": "3f9c0c5e...",
                    "status": "ready",
                    "created_at": "2026-11-02T10:00:00Z",
                    "triangles": 84,
                    "bounds": [[-2.5, 0.0, -2.5], [2.5, 2.6, 2.5]],
                    "floor": {"y": 0.0, "kind": "mesh", "coverage": 1.0},
                    "links": {"self": "/v1/scenes/3f9c0c5e..."},
                }
            ]
        }
    )

    id: str = Field(description="Content address (sha256 of the canonical geometry).")
    status: SceneStatus = Field(
        description="`processing` while a worker builds the SDF grid, "
        "walkable map and BPS basis; then `ready` or `failed`."
    )
    created_at: datetime | None = Field(None, description="When it was first uploaded.")
    source: SceneSource | None = Field(None, description="What was uploaded.")
    triangles: int | None = Field(None, description="Triangles of the canonical mesh.")
    bounds: list[list[float]] | None = Field(
        None, description="[[min x, y, z], [max x, y, z]] in meters, +Y up."
    )
    floor: SceneFloor | None = Field(None, description="Detected floor (when ready).")
    grid: SceneGrid | None = Field(None, description="SDF grid (when ready).")
    error: Problem | None = Field(None, description="Why the build failed (when failed).")
    shared: bool = Field(
        False,
        description="A sample scene: every API key can read it and use it, none can delete it.",
    )
    links: SceneLinks


class SceneList(BaseModel):
    scenes: list[SceneResource] = Field(description="Newest first.")


# ------------------------------------------------------------------------------------ jobs
class Progress(BaseModel):
    stage: Stage = Field(
        description="Where the job is: `queued`, `stage1` (key joints), "
        "`stage2` (full body), `metrics`, `done`."
    )
    step: int = Field(0, description="Sampler step within the stage.")
    total: int = Field(0, description="Sampler steps of the stage.")
    fraction: float = Field(0.0, description="Rough overall fraction done, 0..1.")


class JobLinks(BaseModel):
    self: str = Field(description="This job.")
    events: str = Field(description="Server-Sent Events of this job.")
    cancel: str = Field(description="POST here to cancel.")
    motion_json: str | None = Field(None, description="Best motion, DESIGN.md JSON (succeeded).")
    motion_bvh: str | None = Field(None, description="Best motion as BVH (succeeded).")
    motion_glb: str | None = Field(None, description="Best motion as glTF binary (succeeded).")
    motion_npz: str | None = Field(None, description="Best motion as AMASS-style npz (succeeded).")


class SampleSummary(BaseModel):
    index: int = Field(description="Sample index, best first (`?sample=` of the result routes).")
    seed: int | None = Field(None, description="Seed of this sample.")
    metrics: dict[str, Any] = Field(
        description="dist_to_goal_m, max_penetration_m, "
        "collision_frame_ratio, foot_skating_ratio, seconds."
    )


class JobResource(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": "0b6f1c...",
                    "status": "running",
                    "scene_id": "3f9c0c5e...",
                    "task": "reach",
                    "created_at": "2026-11-02T10:00:00Z",
                    "attempts": 1,
                    "progress": {"stage": "stage2", "step": 12, "total": 50, "fraction": 0.46},
                    "links": {
                        "self": "/v1/jobs/0b6f1c...",
                        "events": "/v1/jobs/0b6f1c.../events",
                        "cancel": "/v1/jobs/0b6f1c.../cancel",
                    },
                }
            ]
        }
    )

    id: str = Field(description="Job id.")
    status: JobStatus = Field(description="queued | running | succeeded | failed | canceled.")
    scene_id: str = Field(description="Scene the motion is placed in.")
    task: str = Field(description="reach | climb | contact | sit.")
    created_at: datetime = Field(description="Submission time.")
    started_at: datetime | None = Field(None, description="When a worker started it (last try).")
    finished_at: datetime | None = Field(None, description="When it reached a final state.")
    attempts: int = Field(0, description="Workers that started it (over 1 after a worker died).")
    cancel_requested: bool = Field(False, description="A cancel was asked for.")
    progress: Progress
    metrics: dict[str, Any] | None = Field(None, description="Metrics of the best sample.")
    samples: list[SampleSummary] | None = Field(None, description="Every sample, best first.")
    seconds: dict[str, float] | None = Field(
        None,
        description="Time per stage and in total (stage1, stage2, metrics, total, queue_wait).",
    )
    error: Problem | None = Field(None, description="Why it failed (status failed).")
    links: JobLinks


# ----------------------------------------------------------------------------------- tasks
class TaskInfo(BaseModel):
    name: TaskName = Field(description="The task (a job's `task`).")
    key_joints: list[str] = Field(
        description="Stage 1's key joints, in feature order (the joints of a `preview` event)."
    )
    goal_joints: list[str] = Field(description="Joints a goal of this task may name.")
    goal_frames: GoalFrames = Field(
        description="When its goals apply: `last` frame, "
        "`first_and_last`, or `any` frame a goal names."
    )
    path_joint: str | None = Field(
        description="The joint whose suggestive path (A*) conditions Stage 1, if the task has one."
    )
    summary: str = Field(description="What the task does, for a person.")
    stage1_steps: int = Field(
        description="Stage 1's denoising steps for a job that does not set `options.stage1_steps`."
    )
    available: bool = Field(
        description="A trained model serves it here; a job for a task that is not available "
        "is refused 422 `task_unavailable`."
    )


class TaskCatalog(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "tasks": [
                        {
                            "name": "reach",
                            "key_joints": ["pelvis", "right_wrist"],
                            "goal_joints": ["right_wrist"],
                            "goal_frames": "last",
                            "path_joint": "right_wrist",
                            "summary": "Walk to and put the right hand on a point.",
                            "stage1_steps": 8,
                            "available": True,
                        }
                    ],
                    "stage_spans": {
                        "stage1": [0.0, 0.35],
                        "stage2": [0.35, 0.95],
                        "metrics": [0.95, 1.0],
                    },
                }
            ]
        }
    )

    tasks: list[TaskInfo] = Field(description="Every task of the task table.")
    stage_spans: dict[str, tuple[float, float]] = Field(
        description="The share of a job's progress each sampler stage covers, [start, end]: "
        "step k of n in a stage is `start + (end - start) * k / n` (a progress `fraction`)."
    )


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    status: Literal["ready"] = "ready"
    redis: bool = Field(description="Redis answered PING.")
    workers: int = Field(description="Workers with a recent heartbeat.")
    mode: Literal["embedded", "redis"] = Field(description="Embedded (in-process) or Redis.")


class JobList(BaseModel):
    jobs: list[JobResource] = Field(description="Newest first.")
