"""/v1/jobs mechanics on real Redis with the stub pipeline: SSE (order, resume, heartbeats),
results, cancel (queued and running), idempotency, TTL expiry (410), validation errors,
backpressure, readiness and metrics."""

from __future__ import annotations

import time

import pytest

from service.schemas import JobResource
from tests.service.conftest import (
    GOAL,
    INSIDE_OBSTACLE,
    idle_room,
    iter_sse,
    job_body,
    read_sse,
    upload,
    wait_job,
    wait_ready,
)

PROBLEM = "application/problem+json"


def _problem(r, status: int, code: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM), r.headers
    body = r.json()
    assert body["status"] == status and body["detail"] and body["title"], body
    if code is not None:
        assert body["code"] == code, body
    return body


def test_job_runs_and_streams_its_events(room, monkeypatch):
    client, scene_id = room
    r = client.post("/v1/jobs", json=job_body(scene_id, samples=2))
    assert r.status_code == 202, r.text
    job = r.json()
    assert JobResource.model_validate(job).model_dump(mode="json", exclude_none=True) == job
    assert r.headers["location"] == f"/v1/jobs/{job['id']}" == job["links"]["self"]
    assert job["status"] == "queued" and job["progress"]["stage"] == "queued"

    with client.stream("GET", job["links"]["events"]) as st:
        assert st.headers["content-type"].startswith("text/event-stream")
        events = [e for e in read_sse(st) if "event" in e]
    names = [e["event"] for e in events]
    assert names[0] == "queued" and names[1] == "started" and names[-1] == "succeeded"
    progress = [e["data"] for e in events if e["event"] == "progress"]
    stages = [p["stage"] for p in progress]
    assert stages.index("stage2") > stages.index("stage1")
    assert [p["step"] for p in progress if p["stage"] == "stage1"][:3] == [1, 2, 3]
    fractions = [p["fraction"] for p in progress]
    assert fractions == sorted(fractions) and 0 < fractions[-1] <= 1
    preview = [e["data"] for e in events if e["event"] == "preview"]
    assert len(preview) == 1 and "right_wrist" in preview[0]["key_joints"]
    ids = [e["id"] for e in events]
    assert len(set(ids)) == len(ids)

    # resume after the 3rd event: exactly the rest, same ids
    with client.stream("GET", job["links"]["events"], headers={"Last-Event-ID": ids[2]}) as st:
        rest = [e for e in read_sse(st) if "event" in e]
    assert [e["id"] for e in rest] == ids[3:]
    # after the final event the stream ends at once
    with client.stream("GET", job["links"]["events"], headers={"Last-Event-ID": ids[-1]}) as st:
        assert [e for e in read_sse(st) if "event" in e] == []
    _problem(client.get(job["links"]["events"], headers={"Last-Event-ID": "nope"}), 422)

    done = client.get(job["links"]["self"]).json()
    assert JobResource.model_validate(done).model_dump(mode="json", exclude_none=True) == done
    assert done["status"] == "succeeded" and done["attempts"] == 1
    assert done["progress"] == {
        "stage": "done",
        "step": done["progress"]["step"],
        "total": done["progress"]["total"],
        "fraction": 1.0,
    }
    assert done["metrics"]["dist_to_goal_m"] == [0.01]
    assert [s["index"] for s in done["samples"]] == [0, 1]
    assert done["seconds"]["total"] > 0 and "queue_wait" in done["seconds"]

    motion = client.get(done["links"]["motion_json"])
    assert motion.status_code == 200 and motion.headers["content-type"] == "application/json"
    m = motion.json()
    assert m["frames"] == 120 and len(m["positions"]) == 120 and len(m["positions"][0]) == 22
    assert client.get(done["links"]["motion_json"] + "?sample=1").json()["seed"] == 1
    _problem(client.get(done["links"]["motion_json"] + "?sample=2"), 404, "sample_not_found")
    _problem(client.get(done["links"]["motion_json"] + "?sample=-1"), 422)
    glb = client.get(done["links"]["motion_glb"])
    assert glb.status_code == 200 and glb.content[:4] == b"glTF"
    bvh = client.get(done["links"]["motion_bvh"])
    if bvh.status_code == 404:  # the BVH writer is another issue's; until then a problem
        assert bvh.json()["code"] == "writer_unavailable"
    else:
        assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")

    # already finished: cancel is a conflict
    _problem(client.post(done["links"]["cancel"]), 409, "job_finished")


def test_sse_sends_heartbeats_while_idle(make_client, room_file):
    client, scene_id = idle_room(make_client, room_file, sse_heartbeat_s=0.2)
    job = client.post("/v1/jobs", json=job_body(scene_id)).json()
    seen = []
    with client.stream("GET", job["links"]["events"]) as st:
        for e in iter_sse(st):
            seen.append(e)
            if sum(1 for x in seen if "comment" in x) >= 2:
                break
    assert seen[0]["event"] == "queued"
    assert [x["comment"] for x in seen if "comment" in x][:2] == ["heartbeat", "heartbeat"], seen
    # queued job, cancel: canceled at once and off the RQ queue
    r = client.post(job["links"]["cancel"])
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    assert r.json()["cancel_requested"] is True
    assert client.post(job["links"]["cancel"]).json()["status"] == "canceled"  # no-op
    with client.stream("GET", job["links"]["events"]) as st:
        names = [e["event"] for e in read_sse(st) if "event" in e]
    assert names == ["queued", "canceled"]
    _problem(client.get(job["links"]["self"] + "/motion.json"), 409, "job_not_succeeded")
    assert client.app.state.svc.jobs_queue.count == 0


def test_a_stream_idle_past_the_redis_socket_timeout_lives_on(make_client, room_file):
    """A job waiting longer than redis-py's 5 s socket timeout with no event (a long queue):
    its stream stays open (blocking reads are shorter than that timeout) and delivers the
    terminal event when it comes. Before, the stream died of a read timeout after 5 s."""
    import threading
    import time

    client, scene_id = idle_room(make_client, room_file, sse_heartbeat_s=20.0)
    job = client.post("/v1/jobs", json=job_body(scene_id)).json()
    from jobs.records import request_cancel

    svc = client.app.state.svc  # (the cancel route's own call: the TestClient is busy streaming)
    cancel = threading.Timer(
        6.5, request_cancel, (svc.backend.sync, svc.keys, svc.settings, job["id"])
    )
    cancel.start()
    t0 = time.monotonic()
    with client.stream("GET", job["links"]["events"]) as st:
        names = [e["event"] for e in read_sse(st) if "event" in e]
    cancel.join()
    assert names == ["queued", "canceled"] and time.monotonic() - t0 > 6


def test_cancel_stops_a_running_job_within_a_step(room, monkeypatch):
    client, scene_id = room
    monkeypatch.setenv("GOALMOTION_STUB_STEP_S", "0.05")
    body = job_body(scene_id, options={"stage1_steps": 200, "stage2_steps": 10})
    job = client.post("/v1/jobs", json=body).json()
    running = wait_job(client, job["id"], ("running",))
    while client.get(job["links"]["self"]).json()["progress"]["step"] < 3:
        time.sleep(0.02)
    r = client.post(running["links"]["cancel"])
    assert r.status_code == 200 and r.json()["cancel_requested"] is True
    done = wait_job(client, job["id"], timeout=5)
    assert done["status"] == "canceled"
    assert done["progress"]["stage"] == "stage1" and done["progress"]["step"] < 200
    with client.stream("GET", job["links"]["events"]) as st:
        names = [e["event"] for e in read_sse(st) if "event" in e]
    assert names[-2:] == ["cancel_requested", "canceled"] or names[-1] == "canceled"
    assert "cancel_requested" in names and "succeeded" not in names


def test_idempotency_key(room):
    client, scene_id = room
    body = job_body(scene_id, seed=7)
    first = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "abc-1"})
    again = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "abc-1"})
    assert first.status_code == again.status_code == 202
    assert again.json()["id"] == first.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    assert again.headers["location"] == first.headers["location"]
    other = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "abc-2"})
    assert other.json()["id"] != first.json()["id"]
    no_key = client.post("/v1/jobs", json=body)
    assert no_key.json()["id"] not in (first.json()["id"], other.json()["id"])
    changed = client.post(
        "/v1/jobs", json=job_body(scene_id, seed=8), headers={"Idempotency-Key": "abc-1"}
    )
    _problem(changed, 422, "idempotency_key_reused")


def test_results_expire_after_the_ttl(room):
    client, scene_id = room
    short = client.app.state.svc.settings
    short.result_ttl_s = 1  # the worker thread reads the same settings object
    try:
        job = client.post("/v1/jobs", json=job_body(scene_id)).json()
        done = wait_job(client, job["id"])
        assert done["status"] == "succeeded"
        assert client.get(done["links"]["motion_json"]).status_code == 200
        time.sleep(2.2)
        _problem(client.get(done["links"]["self"]), 410, "job_expired")
        _problem(client.get(done["links"]["motion_json"]), 410, "job_expired")
        _problem(client.get(done["links"]["events"]), 410, "job_expired")
        _problem(client.get("/v1/jobs/" + "0" * 32), 404, "job_not_found")
        _problem(client.get("/v1/jobs/whatever"), 404, "job_not_found")
    finally:
        short.result_ttl_s = 24 * 3600


@pytest.mark.parametrize(
    ("change", "status", "code", "field", "words"),
    [
        (
            {"goals": [{"joint": "right_wrist", "position": INSIDE_OBSTACLE}]},
            422,
            "inside_obstacle",
            "goals[0].position",
            "inside an obstacle",
        ),
        (
            {"goals": [{"joint": "right_wrist", "position": [0.0, 1.0, 40.0]}]},
            422,
            "outside_scene",
            "goals[0].position",
            "outside the scene",
        ),
        (
            {"goals": [{"joint": "left_foot", "position": GOAL}]},
            422,
            "invalid_goal",
            "goals[0].joint",
            "not a key joint",
        ),
        (
            {"start": {"position": [2.5, 1.5]}},
            422,
            "inside_obstacle",
            "start.position",
            "inside an obstacle",
        ),
        ({"start": {"position": [30.0, 0.0]}}, 422, "outside_scene", "start.position", "outside"),
        ({"task": "sit"}, 422, "task_unavailable", "task", "sit"),
        ({"task": "dance"}, 422, "validation_error", "task", "reach"),
        ({"frames": 1000}, 422, "validation_error", "frames", "360"),
        ({"samples": 9}, 422, "validation_error", "samples", "8"),
        ({"seed": -1}, 422, "validation_error", "seed", "0"),
        ({"goals": []}, 422, "validation_error", "goals", "at least 1"),
        ({"body": {"height_m": 3.0}}, 422, "validation_error", "body.height_m", "2.2"),
        (
            {"goals": [{"joint": "right_wrist", "position": [1, 2]}]},
            422,
            "validation_error",
            "goals[0].position",
            "3",
        ),
        ({"scene_id": "f" * 64}, 422, "scene_not_found", "scene_id", "upload"),
        ({"scene_id": None}, 422, "validation_error", "scene_id", "required"),
        ({"extra": 1}, 422, "validation_error", "extra", "not permitted"),
    ],
)
def test_validation_errors(shared_room, change, status, code, field, words):
    client, scene_id = shared_room
    request = job_body(scene_id)
    request.update(change)
    body = _problem(client.post("/v1/jobs", json=request), status, code)
    assert body["field"] == field, body
    assert words in body["detail"], body
    assert client.app.state.svc.jobs_queue.count == 0  # nothing was queued


def test_malformed_json_and_processing_scene(make_client, room_file):
    client = make_client(workers=0)
    _problem(
        client.post("/v1/jobs", content=b"{nope", headers={"content-type": "application/json"}),
        422,
        "validation_error",
    )
    r = client.app.state.svc.backend.sync
    scene_id = "e" * 64
    r.hset(client.app.state.svc.keys.scene(scene_id), "status", "processing")
    body = _problem(client.post("/v1/jobs", json=job_body(scene_id)), 409, "scene_processing")
    assert body["field"] == "scene_id"


def test_queue_full_is_503_and_readiness_needs_a_worker(make_client, room_file):
    client = make_client(workers=0)
    body = _problem(client.get("/readyz"), 503, "no_worker")
    assert "goalmotion worker" in body["detail"]
    assert client.get("/healthz").json() == {"status": "ok"}
    path, up = room_file
    scene_id = upload(client, path, up).json()["id"]
    builder = make_client(
        workers=1, key_prefix=client.settings.key_prefix, queue_name=client.settings.queue_name
    )
    wait_ready(builder, scene_id)
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["workers"] >= 1
    builder.__exit__(None, None, None)

    client.app.state.svc.settings.max_queued_jobs = 2
    for _ in range(2):
        assert client.post("/v1/jobs", json=job_body(scene_id)).status_code == 202
    r = client.post("/v1/jobs", json=job_body(scene_id))
    _problem(r, 503, "queue_full")
    assert r.headers["retry-after"]
    text = client.get("/metrics").text
    assert 'goalmotion_jobs{state="queued"} 2.0' in text
    assert f'goalmotion_queue_depth{{queue="{client.settings.queue_name}"}} 2.0' in text


def test_metrics_count_finished_jobs(room):
    client, scene_id = room
    ids = [client.post("/v1/jobs", json=job_body(scene_id)).json()["id"] for _ in range(2)]
    for job_id in ids:
        assert wait_job(client, job_id)["status"] == "succeeded"
    text = client.get("/metrics").text
    assert 'goalmotion_jobs{state="succeeded"} 2.0' in text
    assert "goalmotion_job_seconds_count 2.0" in text
    assert 'goalmotion_sampler_seconds_count{stage="stage1"} 2.0' in text
    assert "goalmotion_queue_wait_seconds_count 2.0" in text
    assert "goalmotion_workers 1.0" in text


def test_a_job_past_its_timeout_fails(room, monkeypatch):
    client, scene_id = room
    client.app.state.svc.settings.job_timeout_s = 1  # enqueued with RQ's job timeout
    try:
        monkeypatch.setenv("GOALMOTION_STUB_STEP_S", "0.05")
        body = job_body(scene_id, options={"stage1_steps": 100, "stage2_steps": 10})
        job = client.post("/v1/jobs", json=body).json()
        done = wait_job(client, job["id"], timeout=30)
    finally:
        client.app.state.svc.settings.job_timeout_s = 600
    assert done["status"] == "failed", done
    assert done["error"]["code"] == "timeout" and "1 s" in done["error"]["detail"]
    _problem(client.get(done["links"]["self"] + "/motion.json"), 409, "job_not_succeeded")
    with client.stream("GET", job["links"]["events"]) as st:
        last = [e for e in read_sse(st) if "event" in e][-1]
    assert last["event"] == "failed" and last["data"]["error"]["code"] == "timeout"


def test_redis_down_and_models_missing_are_503(make_client, room, svc_settings):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.backend import RedisBackend

    down = svc_settings.model_copy(update={"redis_url": "redis://127.0.0.1:1/0"})
    with TestClient(create_app(down, RedisBackend(down.redis_url))) as c:
        _problem(c.get("/readyz"), 503, "redis_unavailable")
        r = c.get("/v1/jobs/" + "a" * 32)
        _problem(r, 503, "redis_unavailable")
        assert r.headers["retry-after"] == "5"

    client, scene_id = room
    client.app.state.svc.settings.pipeline_loader = "tests.service.no_such_module:load"
    try:
        body = _problem(
            client.post("/v1/jobs", json=job_body(scene_id)), 503, "pipeline_unavailable"
        )
        assert "ModuleNotFoundError" in body["detail"]
    finally:
        client.app.state.svc.settings.pipeline_loader = "tests.service.stub_pipeline:load"
