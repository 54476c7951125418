"""The functions RQ runs: `run_job(job_id)` (a motion job) and `build_scene(scene_id)`.

Both read what they need from the service's records in Redis (the job's request, the staged
scene mesh in the blob store) and write their progress and results back there; RQ only carries
the call. Every outcome of a job - succeeded, failed (a refused request, a sampler error, the
job timeout), canceled - is recorded by `run_job` itself, which then returns normally, so RQ's
retry is left for one case only: a worker that died (its lease ran out, see `worker.worker`),
handled by `on_job_failure`.

The module keeps a per-process context (`configure`): the settings, the scene cache and the
scene LRU; the pipeline comes from `jobs.runtime.get_pipeline` (loaded once per process).
"""

from __future__ import annotations

import logging
import traceback
from dataclasses import dataclass
from typing import TYPE_CHECKING

from redis import Redis
from redis.exceptions import RedisError
from rq import get_current_job
from rq.timeouts import JobTimeoutException

from jobs.problems import problem_body
from jobs.records import JobRecord
from jobs.runtime import SceneLRU, get_pipeline, make_scene_lru, release_memory
from jobs.scenes import load_staged_mesh, scene_summary
from jobs.settings import JobSettings, get_job_settings
from jobs.state import TERMINAL, Keys, encode_fields, now
from models.request import JobCanceled, JobRequest, PipelineError

if TYPE_CHECKING:
    from models.pipeline import ProgressEvent

log = logging.getLogger(__name__)


@dataclass
class WorkerContext:
    settings: JobSettings
    keys: Keys
    scenes: SceneLRU


_ctx: WorkerContext | None = None


def configure(settings: JobSettings) -> WorkerContext:
    """Set this process's context (the worker command and the embedded mode call it)."""
    global _ctx
    _ctx = WorkerContext(settings, Keys(settings.key_prefix), make_scene_lru(settings))
    return _ctx


def context() -> WorkerContext:
    return _ctx if _ctx is not None else configure(get_job_settings())


def _connection() -> Redis:
    job = get_current_job()
    if job is None:
        raise RuntimeError("worker.jobs functions run inside an RQ job")
    return job.connection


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

    stage = {"name": "stage1"}
    try:
        req = JobRequest.model_validate(rec["request"])
        scene_id = rec["scene_id"]
        if scene_deleted(r, ctx.keys, scene_id, rec.get("owner", "")):
            rec_w.fail(
                422,
                "scene_deleted",
                f"scene {scene_id} was deleted after this job was submitted",
                "scene_id",
            )
            return "failed"
        scene = ctx.scenes.get(scene_id)
        if scene is None:  # evicted from the cache (or damaged): build it from its mesh again
            scene = ctx.scenes.rebuild(scene_id)
        if scene is None:
            rec_w.fail(
                422,
                "scene_not_found",
                f"scene {scene_id}: neither its built entry nor its stored mesh is in the "
                "scene cache any more; upload it again and resubmit",
                "scene_id",
            )
            return "failed"
        pipe = get_pipeline(ctx.settings)

        def on_progress(ev: ProgressEvent) -> None:
            stage["name"] = ev.stage
            rec_w.progress(ev.stage, int(ev.step), int(ev.total), ev.preview)

        result = pipe.generate(scene, req, progress=on_progress, cancel=rec_w.cancel_requested)
        rec_w.succeed(rec, list(result.motions), dict(result.seconds))
        return "succeeded"
    except JobCanceled:
        rec_w.canceled(stage["name"])
        return "canceled"
    except PipelineError as e:
        rec_w.fail(422, e.code, e.detail, e.field)
        return "failed"
    except JobTimeoutException:
        limit = getattr(rq_job, "timeout", None) or ctx.settings.job_timeout_s
        rec_w.fail(500, "timeout", f"the job ran past the job timeout of {limit} s")
        return "failed"
    except RedisError:  # the job store went away: not the job's fault; RQ's Retry runs it again
        raise
    except Exception as e:  # a sampler bug: recorded, not retried (it would fail again)
        log.error("job %s failed:\n%s", job_id, traceback.format_exc())
        rec_w.fail(500, "internal_error", f"the sampler failed: {type(e).__name__}: {e}")
        return "failed"
    finally:
        release_memory()


def on_job_failure(job, connection, exc_type, exc_value, tb) -> None:
    """RQ failure callback. Runs for jobs abandoned by a dead worker (before RQ retries them
    or gives up) and for exceptions that escaped `run_job` (e.g. Redis lost mid-write)."""
    ctx = context()
    job_id = job.id
    rec_w = JobRecord(connection, ctx.keys, job_id, ctx.settings)
    rec = rec_w.read()
    if not rec or rec.get("status") in TERMINAL:
        return
    reason = (
        "the worker running it stopped responding"
        if exc_type is not None and exc_type.__name__ == "AbandonedJobError"
        else f"{getattr(exc_type, '__name__', '?')}"
    )
    left = int(job.retries_left or 0)
    if left > 0:
        rec_w.requeued(reason, left - 1)
    else:
        rec_w.fail(
            500, "worker_lost", f"{reason}; tried {rec.get('attempts', 0)} time(s), no retries left"
        )


def scene_deleted(r: Redis, keys: Keys, scene_id: str, owner: str) -> bool:
    """The scene's record is gone, or the job's owner deleted their copy of it (a shared
    sample scene, or a record without owners (the open mode, `goalmotion scene ingest`), is
    not anyone's to delete)."""
    status, shared = r.hmget(keys.scene(scene_id), ["status", "shared"])
    if status is None:
        return True
    if shared == b"1" or not owner:
        return False
    owners = keys.scene_owners(scene_id)
    return bool(r.exists(owners)) and not r.sismember(owners, owner)


# ------------------------------------------------------------------------------ scenes
def build_scene(scene_id: str) -> str:
    """Build a staged scene into the cache (SDF grid, floor, walkable map, BPS basis)."""
    from models.scene.errors import SceneError

    ctx = context()
    r = _connection()
    key = ctx.keys.scene(scene_id)
    try:
        mesh = load_staged_mesh(ctx.scenes.meshes, scene_id) if ctx.scenes.meshes else None
        if mesh is None:
            scene = ctx.scenes.cache.load(scene_id)
            if scene is None:
                raise SceneError("the uploaded mesh was lost before it was built; upload again")
        else:
            scene, _ = ctx.scenes.cache.get_or_build_mesh(mesh)
        if not r.exists(key):  # deleted while it was built
            ctx.scenes.cache.store.delete(scene_id)
            return "deleted"
        r.hset(
            key,
            mapping=encode_fields({"status": "ready", "ready_at": now(), **scene_summary(scene)}),
        )
        return "ready"
    except SceneError as e:
        err = problem_body(e.status, e.code, e.detail, title="Scene failed")
    except Exception as e:
        log.error("scene %s failed:\n%s", scene_id, traceback.format_exc())
        err = problem_body(
            500,
            "internal_error",
            f"building the scene failed: {type(e).__name__}: {e}",
            title="Scene failed",
        )
    if r.exists(key):
        r.hset(key, mapping=encode_fields({"status": "failed", "error": err}))
    return "failed"
