"""Typed Python client of the goalmotion HTTP API (v1), on httpx.

    from goalmotion_client import GoalMotionClient

    with GoalMotionClient("http://127.0.0.1:8000") as gm:
        scene = gm.upload_scene("room.glb")                 # waits until the scene is ready
        # a glTF with its .bin and textures: several files, or the folder that holds them
        shelf = gm.upload_scene(["shelf.gltf", "shelf.bin", "textures/wood.jpg"])
        shelf = gm.upload_scene("scenes/shelf/")
        job = gm.submit(scene.id, "reach", start=([0, 0, 0], 0.0),
                        goals=[("right_wrist", [0.4, 1.0, 0.6])], seconds=4)
        for event in gm.events(job.id):                     # Server-Sent Events
            print(event.event, event.data.get("fraction"))
        job = gm.wait(job.id)                               # raises JobFailed on failure
        gm.download(job.id, "glb", "motion.glb")

The tasks a job may name, the joints their goals may use and the progress span of each
sampler stage are the service's (`gm.tasks()`, `gm.stage_spans()`: `GET /v1/tasks`).

Errors from the API (RFC 9457 problem+json) raise `ApiError` with the problem's `detail`,
`code` and `field`.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypedDict

import httpx

Task = str  # a task name: `GoalMotionClient.tasks()` lists the service's
Format = Literal["json", "bvh", "glb", "npz"]
FORMATS = ("json", "bvh", "glb", "npz")
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".zip")
# files a mesh references (glTF buffers and textures, OBJ materials): sent along with it
SIDE_SUFFIXES = (
    ".bin",
    ".png",
    ".jpg",
    ".jpeg",
    ".webp",
    ".ktx2",
    ".dds",
    ".tga",
    ".bmp",
    ".gif",
    ".mtl",
)
TERMINAL = frozenset({"succeeded", "failed", "canceled"})
FPS = 30

__all__ = [
    "ApiError",
    "Event",
    "GoalMotionClient",
    "GoalSpec",
    "Job",
    "JobFailed",
    "Scene",
    "StartSpec",
    "TaskInfo",
    "upload_parts",
]


class GoalSpec(TypedDict, total=False):
    joint: str
    position: list[float]
    frame: int | None


class StartSpec(TypedDict, total=False):
    position: list[float]
    facing_deg: float


class ApiError(Exception):
    """A problem+json answer: `status`, `code`, `detail`, `field` and the whole `problem`."""

    def __init__(self, status: int, problem: dict[str, Any]) -> None:
        self.status = status
        self.problem = problem
        self.code: str = str(problem.get("code", ""))
        self.detail: str = str(problem.get("detail") or problem.get("title") or f"HTTP {status}")
        self.field: str | None = problem.get("field")
        where = f" [{self.field}]" if self.field else ""
        super().__init__(f"{status} {self.code}{where}: {self.detail}")


class JobFailed(Exception):
    """`wait` on a job that failed or was canceled; `job.error` says why."""

    def __init__(self, job: Job) -> None:
        self.job = job
        detail = (job.error or {}).get("detail", "")
        super().__init__(f"job {job.id} {job.status}" + (f": {detail}" if detail else ""))


@dataclass(frozen=True)
class Scene:
    id: str
    status: str
    triangles: int | None = None
    bounds: list[list[float]] | None = None
    floor: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Scene:
        return cls(
            d["id"],
            d.get("status", "processing"),
            d.get("triangles"),
            d.get("bounds"),
            d.get("floor"),
            d.get("error"),
            d,
        )


@dataclass(frozen=True)
class Job:
    id: str
    status: str
    progress: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] | None = None
    samples: list[dict[str, Any]] | None = None
    seconds: dict[str, float] | None = None
    error: dict[str, Any] | None = None
    links: dict[str, str] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def done(self) -> bool:
        return self.status in TERMINAL

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Job:
        return cls(
            d["id"],
            d.get("status", "queued"),
            d.get("progress") or {},
            d.get("metrics"),
            d.get("samples"),
            d.get("seconds"),
            d.get("error"),
            d.get("links") or {},
            d,
        )


@dataclass(frozen=True)
class TaskInfo:
    """One task of the service's task table (`GET /v1/tasks`)."""

    name: str
    key_joints: tuple[str, ...]  # Stage 1's key joints (the joints of a `preview` event)
    goal_joints: tuple[str, ...]  # joints a goal of this task may name
    goal_frames: str  # when its goals apply: last | first_and_last | any
    path_joint: str | None
    summary: str
    available: bool = True  # a trained model serves it (else jobs get `task_unavailable`)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TaskInfo:
        return cls(
            d["name"],
            tuple(d.get("key_joints", ())),
            tuple(d.get("goal_joints", ())),
            d.get("goal_frames", "last"),
            d.get("path_joint"),
            d.get("summary", ""),
            bool(d.get("available", True)),
        )


@dataclass(frozen=True)
class Event:
    """One Server-Sent Event: `event` name, `id` (resume point) and JSON `data`."""

    event: str
    id: str | None
    data: dict[str, Any]


def _sse(lines: Iterator[str]) -> Iterator[tuple[str, str | None, str]]:
    """Parse an SSE stream (W3C EventSource rules): yields (event, id, data)."""
    event, data, last_id = "message", [], None
    for raw in lines:
        line = raw.rstrip("\r")
        if not line:
            if data:
                yield event, last_id, "\n".join(data)
            event, data = "message", []
            continue
        if line.startswith(":"):
            continue  # comment / heartbeat
        name, _, value = line.partition(":")
        value = value[1:] if value.startswith(" ") else value
        if name == "event":
            event = value
        elif name == "data":
            data.append(value)
        elif name == "id":
            last_id = value
    if data:
        yield event, last_id, "\n".join(data)


def upload_parts(path: str | Path | Sequence[str | Path]) -> list[tuple[str, Path]]:
    """(part file name, path) of each file an upload sends. Of several files, one under the
    folder of the first mesh file is named by its path relative to that folder (so a glTF's
    `textures/wood.jpg` arrives as such), any other by its base name (the service then matches
    references by base name). A folder sends its mesh and side files (`MESH_SUFFIXES`,
    `SIDE_SUFFIXES`; other files, e.g. a LICENSE, are left out) named relative to it."""
    paths = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
    if not paths:
        raise ValueError("no file to upload")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        found = sorted(
            p
            for p in folder.rglob("*")
            if p.is_file() and p.suffix.lower() in MESH_SUFFIXES + SIDE_SUFFIXES
        )
        if not any(p.suffix.lower() in MESH_SUFFIXES for p in found):
            raise ValueError(f"{folder} holds no mesh file ({', '.join(MESH_SUFFIXES)})")
        return [(p.relative_to(folder).as_posix(), p) for p in found]
    for p in paths:
        if not p.is_file():
            raise FileNotFoundError(p)
    meshes = [p for p in paths if p.suffix.lower() in MESH_SUFFIXES]
    home = (meshes or paths)[0].resolve().parent
    return [
        (
            p.resolve().relative_to(home).as_posix()
            if p.resolve().is_relative_to(home)
            else p.name,
            p,
        )
        for p in paths
    ]


class GoalMotionClient:
    """Client of one goalmotion service. Use as a context manager (or call `close`).
    `api_key` (default: the GOALMOTION_API_KEY environment variable) is sent as
    `Authorization: Bearer <key>` to a service that has keys configured."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        timeout: float = 30.0,
        transport: httpx.BaseTransport | None = None,
        headers: dict[str, str] | None = None,
        api_key: str | None = None,
    ) -> None:
        key = api_key if api_key is not None else os.environ.get("GOALMOTION_API_KEY")
        if key:
            headers = {"Authorization": f"Bearer {key}", **(headers or {})}
        self.http = httpx.Client(
            base_url=base_url.rstrip("/"), timeout=timeout, transport=transport, headers=headers
        )
        self._catalog: dict[str, Any] | None = None

    def __enter__(self) -> GoalMotionClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    # ------------------------------------------------------------------ plumbing
    def _check(self, resp: httpx.Response) -> httpx.Response:
        if resp.is_success:
            return resp
        try:
            problem = resp.json()
            if not isinstance(problem, dict):
                raise ValueError
        except ValueError:
            problem = {"detail": resp.text or resp.reason_phrase, "code": "http_error"}
        raise ApiError(resp.status_code, problem)

    def _json(self, method: str, url: str, **kw: Any) -> Any:
        return self._check(self.http.request(method, url, **kw)).json()

    # ------------------------------------------------------------------ tasks
    def _task_catalog(self) -> dict[str, Any]:
        if self._catalog is None:  # the task table is fixed for a running service
            self._catalog = self._json("GET", "/v1/tasks")
        return self._catalog

    def tasks(self) -> list[TaskInfo]:
        """The tasks a job may name, with their key joints and goal joints."""
        return [TaskInfo.from_json(t) for t in self._task_catalog().get("tasks", [])]

    def stage_spans(self) -> dict[str, tuple[float, float]]:
        """The share [start, end] of a job's progress each sampler stage covers."""
        spans = self._task_catalog().get("stage_spans", {})
        return {k: (float(v[0]), float(v[1])) for k, v in spans.items()}

    # ------------------------------------------------------------------ scenes
    def upload_scene(
        self,
        path: str | Path | Sequence[str | Path],
        up_axis: Literal["y", "z"] = "y",
        scale: float = 1.0,
        wait: bool = True,
        timeout: float = 300.0,
    ) -> Scene:
        """Upload a scene: a mesh file (OBJ, PLY, STL, GLB, glTF or zip), several files (a
        .gltf with its .bin buffers and textures, each a `file` part), or a folder (its mesh and
        side files, sent with their paths relative to it). With `wait`, return once the scene is
        built (`ready`). Raises ApiError for refused uploads or failed builds."""
        parts = upload_parts(path)
        handles = []
        try:
            files = []
            for name, p in parts:
                fh = p.open("rb")
                handles.append(fh)
                files.append(("file", (name, fh)))
            d = self._json(
                "POST", "/v1/scenes", files=files, data={"up_axis": up_axis, "scale": str(scale)}
            )
        finally:
            for fh in handles:
                fh.close()
        scene = Scene.from_json(d)
        return self.wait_scene(scene.id, timeout) if wait else scene

    def sample_scenes(self) -> list[dict[str, Any]]:
        """The sample scenes the server ships (name, title, good_for, ...)."""
        return self._json("GET", "/v1/sample-scenes")

    def use_sample_scene(self, name: str, wait: bool = True, timeout: float = 300.0) -> Scene:
        scene = Scene.from_json(self._json("POST", f"/v1/sample-scenes/{name}"))
        return self.wait_scene(scene.id, timeout) if wait else scene

    def get_scene(self, scene_id: str) -> Scene:
        return Scene.from_json(self._json("GET", f"/v1/scenes/{scene_id}"))

    def wait_scene(self, scene_id: str, timeout: float = 300.0, poll_s: float = 0.3) -> Scene:
        deadline = time.monotonic() + timeout
        while True:
            scene = self.get_scene(scene_id)
            if scene.status == "ready":
                return scene
            if scene.status == "failed":
                raise ApiError(422, scene.error or {"detail": "the scene build failed"})
            if time.monotonic() > deadline:
                raise TimeoutError(f"scene {scene_id} not ready after {timeout:.0f} s")
            time.sleep(poll_s)

    def delete_scene(self, scene_id: str) -> None:
        self._check(self.http.delete(f"/v1/scenes/{scene_id}"))

    # ------------------------------------------------------------------ jobs
    def submit(
        self,
        scene_id: str,
        task: Task,
        start: StartSpec | tuple[Sequence[float], float] | None,
        goals: Sequence[GoalSpec | tuple[str, Sequence[float]] | tuple[str, Sequence[float], int]],
        *,
        frames: int | None = None,
        seconds: float | None = None,
        height_m: float | None = None,
        samples: int = 1,
        seed: int = 0,
        options: dict[str, Any] | None = None,
        idempotency_key: str | None = None,
    ) -> Job:
        """Submit a motion job (202). `start` is {position, facing_deg} or (position, facing);
        None for a climb (its start pose is solved from its frame-0 goals). Goals are {joint,
        position, frame?} or (joint, position[, frame]). Length from `frames` or `seconds`
        (30 fps); default the service's (120 frames)."""
        if isinstance(start, tuple):
            start = {"position": [float(x) for x in start[0]], "facing_deg": float(start[1])}
        goal_list: list[dict[str, Any]] = []
        for g in goals:
            if isinstance(g, tuple):
                item: dict[str, Any] = {"joint": g[0], "position": [float(x) for x in g[1]]}
                if len(g) > 2:
                    item["frame"] = int(g[2])
                goal_list.append(item)
            else:
                goal_list.append(dict(g))
        body: dict[str, Any] = {
            "scene_id": scene_id,
            "task": task,
            "goals": goal_list,
            "samples": samples,
            "seed": seed,
        }
        if start is not None:
            body["start"] = dict(start)
        if seconds is not None and frames is None:
            frames = round(seconds * FPS)
        if frames is not None:
            body["frames"] = int(frames)
        if height_m is not None:
            body["body"] = {"height_m": float(height_m)}
        if options:
            body["options"] = options
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else None
        return Job.from_json(self._json("POST", "/v1/jobs", json=body, headers=headers))

    def get_job(self, job_id: str) -> Job:
        return Job.from_json(self._json("GET", f"/v1/jobs/{job_id}"))

    def cancel(self, job_id: str) -> Job:
        return Job.from_json(self._json("POST", f"/v1/jobs/{job_id}/cancel"))

    def events(
        self, job_id: str, last_event_id: str | None = None, reconnects: int = 5
    ) -> Iterator[Event]:
        """The job's Server-Sent Events until its final event (succeeded / failed /
        canceled). A dropped connection is resumed with `Last-Event-ID`."""
        tries = 0
        while True:
            headers = {"Accept": "text/event-stream"}
            if last_event_id:
                headers["Last-Event-ID"] = last_event_id
            try:
                with self.http.stream(
                    "GET",
                    f"/v1/jobs/{job_id}/events",
                    headers=headers,
                    timeout=httpx.Timeout(30.0, read=None),
                ) as resp:
                    if not resp.is_success:
                        resp.read()
                        self._check(resp)
                    for name, eid, data in _sse(resp.iter_lines()):
                        last_event_id = eid or last_event_id
                        try:
                            payload = json.loads(data)
                        except ValueError:
                            payload = {"raw": data}
                        yield Event(
                            name, eid, payload if isinstance(payload, dict) else {"value": payload}
                        )
                        if name in TERMINAL:
                            return
                return  # the server ended the stream
            except (httpx.RemoteProtocolError, httpx.ReadError, httpx.ConnectError):
                tries += 1
                if tries > reconnects:
                    raise
                time.sleep(min(2.0, 0.2 * tries))

    def wait(
        self,
        job_id: str,
        timeout: float = 900.0,
        on_event: Callable[[Event], None] | None = None,
    ) -> Job:
        """Follow the events until the job is final; returns the succeeded job, raises
        JobFailed for failed / canceled jobs and TimeoutError past `timeout`."""
        deadline = time.monotonic() + timeout
        for event in self.events(job_id):
            if on_event is not None:
                on_event(event)
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} not finished after {timeout:.0f} s")
        job = self.get_job(job_id)
        while not job.done:  # the stream ended early (server restart): poll
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} not finished after {timeout:.0f} s")
            time.sleep(0.5)
            job = self.get_job(job_id)
        if job.status != "succeeded":
            raise JobFailed(job)
        return job

    # ------------------------------------------------------------------ results
    def download(
        self, job_id: str, fmt: Format = "json", path: str | Path | None = None, sample: int = 0
    ) -> bytes | Path:
        """A result file (`json`, `bvh`, `glb` or `npz`: AMASS-style arrays) of sample `sample`
        (0 = best); written to `path` when given (returns the path), else returned as bytes."""
        if fmt not in FORMATS:
            raise ValueError(f"fmt must be one of {', '.join(FORMATS)}, not {fmt!r}")
        params = {"sample": sample} if sample else None
        resp = self._check(self.http.get(f"/v1/jobs/{job_id}/motion.{fmt}", params=params))
        if path is None:
            return resp.content
        out = Path(path)
        out.write_bytes(resp.content)
        return out

    def motion(self, job_id: str, sample: int = 0) -> dict[str, Any]:
        """The motion JSON (DESIGN.md schema) of a succeeded job."""
        return json.loads(self.download(job_id, "json", sample=sample))
