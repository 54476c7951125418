"""The job record transitions the worker and the API's cancel route write (`jobs.records`), and
the worker's problem JSON, on fakeredis: no API, no pipeline."""

from __future__ import annotations

import json

import fakeredis
import pytest
from rq import Queue, SimpleWorker

from jobs.records import JobRecord, request_cancel
from jobs.settings import JobSettings, queue_names
from jobs.state import Keys, decode_record, encode_fields, now


@pytest.fixture
def store(tmp_path):
    r = fakeredis.FakeRedis()
    settings = JobSettings(
        redis_url=None, key_prefix="t", queue_name="t", scene_cache_dir=tmp_path / "scenes"
    )
    return r, Keys(settings.key_prefix), settings


def _queued(r, keys: Keys, job_id: str, **fields) -> None:
    r.hset(
        keys.job(job_id),
        mapping=encode_fields(
            {"id": job_id, "status": "queued", "created_at": now(), "attempts": 0, **fields}
        ),
    )
    r.set(keys.gone(job_id), "someone")  # the tombstone, as a submission writes it


def _events(r, keys: Keys, job_id: str) -> list[tuple[str, dict]]:
    return [
        (f[b"event"].decode(), json.loads(f[b"data"])) for _, f in r.xrange(keys.events(job_id))
    ]


def test_begin_runs_a_queued_job_once(store):
    r, keys, settings = store
    _queued(r, keys, "a")
    rec_w = JobRecord(r, keys, "a", settings)
    outcome, rec = rec_w.begin("w1")
    assert outcome == "run" and rec["status"] == "running" and rec["attempts"] == 1
    stored = rec_w.read()
    assert stored["status"] == "running" and stored["worker"] == "w1" and stored["step"] == 0
    assert [e for e, _ in _events(r, keys, "a")] == ["started"]
    rec_w.succeed(rec, [{"seed": 0, "metrics": {"dist_to_goal_m": [0.01]}}], {"total": 1.0})
    assert rec_w.read()["status"] == "succeeded"
    assert JobRecord(r, keys, "a", settings).begin("w2") == ("gone", rec_w.read())
    assert JobRecord(r, keys, "nope", settings).begin("w2") == ("gone", {})


def test_a_queued_cancel_wins_over_a_worker(store):
    r, keys, settings = store
    _queued(r, keys, "b")
    assert request_cancel(r, keys, settings, "b") == "queued"  # no RQ job: nothing to dequeue
    rec = decode_record(r.hgetall(keys.job("b")))
    assert rec["status"] == "canceled" and rec["cancel_requested"] == "1"
    assert _events(r, keys, "b") == [("canceled", {"status": "canceled", "stage": "queued"})]
    assert request_cancel(r, keys, settings, "b") == "canceled"  # a no-op
    assert JobRecord(r, keys, "b", settings).begin("w")[0] == "gone"
    assert request_cancel(r, keys, settings, "missing") is None


def test_a_running_job_gets_the_flag_and_a_requeued_one_is_canceled_on_start(store):
    r, keys, settings = store
    _queued(r, keys, "c")
    rec_w = JobRecord(r, keys, "c", settings)
    rec_w.begin("w")
    assert not rec_w.cancel_requested()
    assert request_cancel(r, keys, settings, "c") == "running"
    assert rec_w.read()["status"] == "running"
    rec_w._last_cancel_check = 0.0
    assert rec_w.cancel_requested()
    assert request_cancel(r, keys, settings, "c") == "running"  # flagged once
    rec_w.requeued("the worker running it stopped responding", 1)
    assert JobRecord(r, keys, "c", settings).begin("w2")[0] == "canceled"
    names = [e for e, _ in _events(r, keys, "c")]
    assert names == ["started", "cancel_requested", "requeued", "canceled"]


def test_a_failed_job_records_a_problem(store):
    r, keys, settings = store
    _queued(r, keys, "d")
    rec_w = JobRecord(r, keys, "d", settings)
    rec_w.begin("w")
    rec_w.fail(422, "scene_not_found", "scene x is gone", "scene_id")
    error = {
        "type": "https://goalmotion.dev/problems/scene_not_found",
        "title": "Job failed",
        "status": 422,
        "detail": "scene x is gone",
        "code": "scene_not_found",
        "field": "scene_id",
    }
    assert rec_w.read()["error"] == error
    assert _events(r, keys, "d")[-1] == ("failed", {"status": "failed", "error": error})
    assert r.ttl(keys.job("d")) > 0 and r.get(keys.gone("d")) == b"someone"
    assert 0 < r.ttl(keys.gone("d")) <= settings.result_ttl_s + settings.tombstone_ttl_s
    assert r.hget(keys.stats(), "failed") == b"1"


def test_a_job_is_recorded_finished_once(store):
    """A stalled worker whose job was run again by another must not record it a second time;
    nor may anything finish a job that is already terminal."""
    r, keys, settings = store
    _queued(r, keys, "e")
    stalled = JobRecord(r, keys, "e", settings)
    stalled.begin("w1")
    JobRecord(r, keys, "e", settings).requeued("the worker stopped responding", 1)
    rerun = JobRecord(r, keys, "e", settings)
    assert rerun.begin("w2")[0] == "run" and rerun.attempt == 2
    stalled.succeed({"created_at": now()}, [{"seed": 0, "metrics": {}}], {"total": 1.0})
    assert rerun.read()["status"] == "running"  # the stale attempt wrote nothing
    assert r.get(keys.result("e", 0)) is None
    rerun.succeed({"created_at": now()}, [{"seed": 0, "metrics": {}}], {"total": 1.0})
    rerun.fail(500, "internal_error", "late")  # already terminal: ignored
    JobRecord(r, keys, "e", settings).canceled("stage1")
    assert rerun.read()["status"] == "succeeded"
    names = [e for e, _ in _events(r, keys, "e")]
    assert names.count("succeeded") == 1 and "failed" not in names and "canceled" not in names
    assert r.hget(keys.stats(), "succeeded") == b"1"


def test_a_scene_build_without_its_mesh_fails_with_a_problem(store):
    from worker import jobs

    r, keys, settings = store
    jobs.configure(settings)
    scene_id = "ab" * 32
    r.hset(keys.scene(scene_id), "status", "processing")
    scenes_q, _ = queue_names(settings)
    q = Queue(scenes_q, connection=r)
    q.enqueue_call("worker.jobs.build_scene", args=(scene_id,))
    SimpleWorker([q], connection=r).work(burst=True)
    rec = decode_record(r.hgetall(keys.scene(scene_id)))
    assert rec["status"] == "failed"
    assert rec["error"]["title"] == "Scene failed" and rec["error"]["status"] == 422
    assert "upload again" in rec["error"]["detail"]
    assert rec["error"]["type"] == "https://goalmotion.dev/problems/" + rec["error"]["code"]
