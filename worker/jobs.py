"""The functions RQ runs: `run_job(job_id)` (a motion job) and `build_scene(scene_id)`.

Both read what they need from the service's records in Redis (the job's request, the staged
scene mesh in the blob store) and write their progress and results back there; RQ only carries
the call. Every outcome of a job - succeeded, failed (a refused request, a sampler error, the
job timeout), canceled - is recorded by `run_job` itself, which then returns normally, so RQ's
retry is left for one case only: a worker that died (its lease ran out, see `worker.worker`),
handled by `on_job_failure`.

The module keeps a per-process context (`configure`): the settings, the scene cache and the
scene LRU; the pipeline comes from `worker.runtime.get_pipeline` (loaded once per process).
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np
from redis import Redis, WatchError
from rq import get_current_job
from rq.timeouts import JobTimeoutException

from service.settings import ServiceSettings, get_service_settings
from service.state import (
    TERMINAL,
    Keys,
    decode_record,
    encode_fields,
    encode_motion,
    event_fields,
    now,
    observe,
)
from worker.runtime import SceneLRU, get_pipeline, make_scene_cache

log = logging.getLogger(__name__)

STAGE_SPAN = {"stage1": (0.0, 0.35), "stage2": (0.35, 0.95), "metrics": (0.95, 1.0)}


@dataclass
class WorkerContext:
    settings: ServiceSettings
    keys: Keys
    scenes: SceneLRU


_ctx: WorkerContext | None = None


def configure(settings: ServiceSettings) -> WorkerContext:
    """Set this process's context (the worker command and the embedded mode call it)."""
    global _ctx
    cache = make_scene_cache(settings)
    _ctx = WorkerContext(settings, Keys(settings.key_prefix), SceneLRU(cache, settings.scene_lru))
    return _ctx


def context() -> WorkerContext:
    return _ctx if _ctx is not None else configure(get_service_settings())


def _connection() -> Redis:
    job = get_current_job()
    if job is None:
        raise RuntimeError("worker.jobs functions run inside an RQ job")
    return job.connection


def mesh_blob_key(scene_id: str) -> str:
    """Blob-store key of the canonical mesh staged for a scene build (hex, as keys must be)."""
    import hashlib

    return hashlib.sha256(f"goalmotion-staged-mesh|{scene_id}".encode()).hexdigest()


def fraction(stage: str, step: int, total: int) -> float:
    lo, hi = STAGE_SPAN.get(stage, (0.0, 1.0))
    return round(lo + (hi - lo) * (step / total if total else 0.0), 4)


# ------------------------------------------------------------------------------ records
class JobRecord:
    """Sync writer of one job's record and event stream (the worker side)."""

    def __init__(self, r: Redis, keys: Keys, job_id: str, settings: ServiceSettings) -> None:
        self.r, self.keys, self.id, self.settings = r, keys, job_id, settings
        self.key, self.events = keys.job(job_id), keys.events(job_id)
        self._last_cancel_check = 0.0
        self._cancel = False

    def read(self) -> dict[str, Any]:
        return decode_record(self.r.hgetall(self.key))

    def _xadd(self, pipe, event: str, data: dict) -> None:
        pipe.xadd(self.events, event_fields(event, data), maxlen=self.settings.events_maxlen,
                  approximate=True)

    def begin(self, worker_name: str) -> tuple[str, dict[str, Any]]:
        """queued/running -> running, atomically with the cancel flag. Returns (outcome,
        record) with outcome 'run', 'canceled' (a cancel came first) or 'gone'."""
        with self.r.pipeline() as p:
            while True:
                try:
                    p.watch(self.key)
                    rec = decode_record(p.hgetall(self.key))
                    if not rec or rec.get("status") in TERMINAL:
                        p.reset()
                        return "gone", rec
                    t = now()
                    p.multi()
                    if rec.get("cancel_requested") == "1":
                        self._terminal(p, "canceled", {"finished_at": t}, rec)
                        p.execute()
                        return "canceled", rec
                    attempts = int(rec.get("attempts", 0)) + 1
                    p.hset(self.key, mapping=encode_fields({
                        "status": "running", "started_at": t, "worker": worker_name,
                        "attempts": attempts, "stage": "stage1", "step": 0, "total": 0,
                    }))
                    wait = t - float(rec.get("created_at", t))
                    if attempts == 1:
                        observe(p, self.keys, "queue_wait_seconds", wait)
                    self._xadd(p, "started", {
                        "status": "running", "attempts": attempts, "worker": worker_name,
                        "queue_wait_s": round(wait, 4)})
                    p.execute()
                    rec.update(status="running", started_at=t, attempts=attempts)
                    return "run", rec
                except WatchError:
                    continue

    def progress(self, stage: str, step: int, total: int, preview: dict | None) -> None:
        frac = fraction(stage, step, total)
        with self.r.pipeline(transaction=False) as p:
            p.hset(self.key, mapping=encode_fields({"stage": stage, "step": step, "total": total}))
            data = {"stage": stage, "step": step, "total": total, "fraction": frac}
            self._xadd(p, "progress", data)
            if preview is not None:
                self._xadd(p, "preview", {"stage": stage, "key_joints": preview})
            p.execute()

    def cancel_requested(self) -> bool:
        """Checked before every sampler step (one HGET, at most every 20 ms)."""
        t = time.monotonic()
        if not self._cancel and t - self._last_cancel_check > 0.02:
            self._last_cancel_check = t
            self._cancel = self.r.hget(self.key, "cancel_requested") == b"1"
        return self._cancel

    def _terminal(self, p, status: str, fields: dict, rec: dict, data: dict | None = None) -> None:
        ttl = self.settings.result_ttl_s
        p.hset(self.key, mapping=encode_fields({"status": status, **fields}))
        self._xadd(p, status, {"status": status, **(data or {})})
        p.expire(self.key, ttl)
        p.expire(self.events, ttl)
        p.set(self.keys.gone(self.id), "1", ex=ttl + self.settings.tombstone_ttl_s)
        p.hincrby(self.keys.stats(), status, 1)

    def succeed(self, rec: dict, motions: list[dict], seconds: dict[str, float]) -> None:
        t = now()
        ttl = self.settings.result_ttl_s
        wait = float(rec.get("started_at", t)) - float(rec.get("created_at", t))
        secs = {**{k: round(float(v), 4) for k, v in seconds.items()},
                "queue_wait": round(wait, 4)}
        samples = [{"index": i, "seed": m.get("seed"), "metrics": m.get("metrics", {})}
                   for i, m in enumerate(motions)]
        with self.r.pipeline() as p:
            for i, m in enumerate(motions):
                p.set(self.keys.result(self.id, i), encode_motion(m), ex=ttl)
            fields = {"finished_at": t, "stage": "done", "samples": len(motions),
                      "metrics": samples[0]["metrics"] if samples else {},
                      "samples_metrics": samples, "seconds": secs}
            self._terminal(p, "succeeded", fields, rec,
                           {"metrics": fields["metrics"], "seconds": secs})
            observe(p, self.keys, "job_seconds", float(seconds.get("total", 0.0)))
            for stage in ("stage1", "stage2", "metrics"):
                if stage in seconds:
                    observe(p, self.keys, f"sampler_seconds:{stage}", float(seconds[stage]))
            p.execute()

    def fail(self, rec: dict, status: int, code: str, detail: str, field: str | None = None,
             ) -> None:
        error = {"type": f"https://goalmotion.dev/problems/{code}", "title": "Job failed",
                 "status": status, "code": code, "detail": detail}
        if field:
            error["field"] = field
        with self.r.pipeline() as p:
            self._terminal(p, "failed", {"finished_at": now(), "error": error}, rec,
                           {"error": error})
            p.execute()

    def canceled(self, rec: dict, stage: str | None) -> None:
        with self.r.pipeline() as p:
            self._terminal(p, "canceled", {"finished_at": now()}, rec, {"stage": stage})
            p.execute()

    def requeued(self, reason: str, retries_left: int) -> None:
        with self.r.pipeline() as p:
            p.hset(self.key, mapping=encode_fields({"status": "queued", "stage": "queued",
                                                    "step": 0, "total": 0}))
            self._xadd(p, "requeued", {"status": "queued", "reason": reason,
                                       "retries_left": retries_left})
            p.execute()


# ------------------------------------------------------------------------------ jobs
def run_job(job_id: str) -> str:
    """Run one motion job end to end; returns the final status (also in the record)."""
    ctx = context()
    r = _connection()
    rec_w = JobRecord(r, ctx.keys, job_id, ctx.settings)
    rq_job = get_current_job()
    worker_name = (rq_job.worker_name if rq_job is not None else None) or "worker"
    outcome, rec = rec_w.begin(worker_name)
    if outcome != "run":
        return outcome if outcome == "canceled" else rec.get("status", "gone")

    from models.pipeline import JobCanceled, JobRequest, PipelineError

    stage = {"name": "stage1"}
    try:
        req = JobRequest.model_validate(rec["request"])
        scene = ctx.scenes.get(rec["scene_id"])
        if scene is None:
            rec_w.fail(rec, 422, "scene_not_found",
                       f"scene {rec['scene_id']} is no longer in the scene cache; upload it "
                       "again and resubmit", "scene_id")
            return "failed"
        pipe = get_pipeline(ctx.settings)

        def on_progress(ev) -> None:
            stage["name"] = ev.stage
            rec_w.progress(ev.stage, int(ev.step), int(ev.total), ev.preview)

        result = pipe.generate(scene, req, progress=on_progress, cancel=rec_w.cancel_requested)
        rec_w.succeed(rec, list(result.motions), dict(result.seconds))
        return "succeeded"
    except JobCanceled:
        rec_w.canceled(rec, stage["name"])
        return "canceled"
    except PipelineError as e:
        rec_w.fail(rec, 422, e.code, e.detail, e.field)
        return "failed"
    except JobTimeoutException:
        limit = getattr(rq_job, "timeout", None) or ctx.settings.job_timeout_s
        rec_w.fail(rec, 500, "timeout", f"the job ran past the job timeout of {limit} s")
        return "failed"
    except Exception as e:  # a sampler bug: recorded, not retried (it would fail again)
        log.error("job %s failed:\n%s", job_id, traceback.format_exc())
        rec_w.fail(rec, 500, "internal_error", f"the sampler failed: {type(e).__name__}: {e}")
        return "failed"


def on_job_failure(job, connection, exc_type, exc_value, tb) -> None:
    """RQ failure callback. Runs for jobs abandoned by a dead worker (before RQ retries them
    or gives up) and for exceptions that escaped `run_job` (e.g. Redis lost mid-write)."""
    ctx = context()
    job_id = job.id
    rec_w = JobRecord(connection, ctx.keys, job_id, ctx.settings)
    rec = rec_w.read()
    if not rec or rec.get("status") in TERMINAL:
        return
    reason = "the worker running it stopped responding" if exc_type is not None and \
        exc_type.__name__ == "AbandonedJobError" else f"{getattr(exc_type, '__name__', '?')}"
    left = int(job.retries_left or 0)
    if left > 0:
        rec_w.requeued(reason, left - 1)
    else:
        rec_w.fail(rec, 500, "worker_lost",
                   f"{reason}; tried {rec.get('attempts', 0)} time(s), no retries left")


# ------------------------------------------------------------------------------ scenes
def stage_mesh(store, mesh) -> None:
    """Write a canonical `SceneMesh` to the blob store for `build_scene` (API side)."""
    key = mesh_blob_key(mesh.key)
    staged = store.staging_path(key)
    try:
        with open(staged, "wb") as f:
            np.savez(f, vertices=mesh.vertices, faces=mesh.faces,
                     source=np.frombuffer(json.dumps(mesh.source).encode(), dtype=np.uint8))
        store.put(key, staged)
    finally:
        staged.unlink(missing_ok=True)


def load_staged_mesh(store, scene_id: str):
    from models.scene.ingest import SceneMesh

    path = store.fetch(mesh_blob_key(scene_id))
    if path is None:
        return None
    with np.load(io.BytesIO(path.read_bytes())) as z:
        source = json.loads(z["source"].tobytes().decode())
        return SceneMesh(vertices=z["vertices"], faces=z["faces"], key=scene_id, source=source)


def scene_summary(scene) -> dict[str, Any]:
    meta = scene.meta
    g = meta["grid"]
    return {
        "triangles": meta["triangles"], "bounds": np.round(meta["bounds"], 5).tolist(),
        "floor": meta["floor"],
        "grid": {"origin": np.round(g["origin"], 5).tolist(), "voxel": g["voxel"],
                 "shape": g["shape"],
                 "voxel_coarsened": bool(g.get("voxel_coarsened", False))},
        "source": meta.get("source"),
    }


def build_scene(scene_id: str) -> str:
    """Build a staged scene into the cache (SDF grid, floor, walkable map, BPS basis)."""
    from models.scene.errors import SceneError

    ctx = context()
    r = _connection()
    key = ctx.keys.scene(scene_id)
    store = ctx.scenes.cache.store
    try:
        mesh = load_staged_mesh(store, scene_id)
        if mesh is None:
            scene = ctx.scenes.cache.load(scene_id)
            if scene is None:
                raise SceneError("the uploaded mesh was lost before it was built; upload again")
        else:
            scene, _ = ctx.scenes.cache.get_or_build_mesh(mesh)
        r.hset(key, mapping=encode_fields({"status": "ready", "ready_at": now(),
                                           **scene_summary(scene)}))
        store.delete(mesh_blob_key(scene_id))
        return "ready"
    except SceneError as e:
        err = {"type": f"https://goalmotion.dev/problems/{e.code}", "title": "Scene failed",
               "status": e.status, "code": e.code, "detail": e.detail}
    except Exception as e:
        log.error("scene %s failed:\n%s", scene_id, traceback.format_exc())
        err = {"type": "https://goalmotion.dev/problems/internal_error", "title": "Scene failed",
               "status": 500, "code": "internal_error",
               "detail": f"building the scene failed: {type(e).__name__}: {e}"}
    r.hset(key, mapping=encode_fields({"status": "failed", "error": err}))
    return "failed"


# ------------------------------------------------------------------------------ cancel
def request_cancel(r: Redis, keys: Keys, settings: ServiceSettings, job_id: str) -> str | None:
    """Cancel a job (API side, sync client). A queued job is canceled at once (and taken off
    the RQ queue); a running one gets the flag that its sampler checks every step. Returns the
    status before the request, or None if there is no such job."""
    rec_w = JobRecord(r, keys, job_id, settings)
    with r.pipeline() as p:
        while True:
            try:
                p.watch(rec_w.key)
                rec = decode_record(p.hgetall(rec_w.key))
                if not rec:
                    p.reset()
                    return None
                status = rec.get("status")
                if status in TERMINAL or rec.get("cancel_requested") == "1":
                    p.reset()
                    return status
                p.multi()
                p.hset(rec_w.key, "cancel_requested", "1")
                if status == "queued":
                    rec_w._terminal(p, "canceled", {"finished_at": now()}, rec,
                                    {"stage": "queued"})
                else:
                    rec_w._xadd(p, "cancel_requested", {"status": status})
                p.execute()
                break
            except WatchError:
                continue
    if status == "queued":
        from rq.exceptions import InvalidJobOperation, NoSuchJobError
        from rq.job import Job

        # if a worker took it meanwhile, its begin() sees the cancel
        with contextlib.suppress(NoSuchJobError, InvalidJobOperation):
            Job.fetch(job_id, connection=r).cancel()
    return status
