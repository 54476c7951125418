"""Scenes that go away under queued jobs: deleted (the jobs fail, `scene_deleted`), evicted
from the cache or damaged (rebuilt from the stored mesh: the jobs succeed; a submission while
the entry is missing gets 409 + Retry-After and queues the rebuild); mesh.glb while scenes are
deleted and registered again answers 200 or 404, never 5xx. Each test has its own scene cache."""

from __future__ import annotations

import threading

from models.scene.container import read_container
from tests.service.conftest import idle_room, job_body, upload, wait_job, wait_ready


def _setup(make_client, room_file, tmp_path):
    """(api client without workers, scene id), with a scene cache of the test's own."""
    return idle_room(make_client, room_file, scene_cache_dir=tmp_path / "cache")


def _worker(make_client, api):
    return make_client(
        workers=1,
        key_prefix=api.settings.key_prefix,
        queue_name=api.settings.queue_name,
        scene_cache_dir=api.settings.scene_cache_dir,
    )


def _evict(api, scene: str) -> None:
    """What the cache's size budget does: the built entry goes (and from memory, too)."""
    import worker.jobs

    api.app.state.svc.store.delete(scene)
    api.app.state.svc.scenes.forget(scene)
    worker.jobs.context().scenes.forget(scene)


def test_deleted_scene_fails_its_queued_jobs(make_client, room_file, tmp_path):
    api, scene = _setup(make_client, room_file, tmp_path)
    ids = [api.post("/v1/jobs", json=job_body(scene, seed=i)).json()["id"] for i in range(3)]
    assert api.delete(f"/v1/scenes/{scene}").status_code == 204
    assert api.get(f"/v1/scenes/{scene}/mesh.glb").status_code == 404
    _worker(make_client, api)
    for j in ids:
        done = wait_job(api, j)
        assert done["status"] == "failed" and done["error"]["code"] == "scene_deleted", done
        assert "deleted" in done["error"]["detail"]


def test_evicted_scene_is_rebuilt_from_its_mesh(make_client, room_file, tmp_path):
    api, scene = _setup(make_client, room_file, tmp_path)
    svc = api.app.state.svc
    queued = api.post("/v1/jobs", json=job_body(scene)).json()["id"]
    _evict(api, scene)
    assert svc.store.fetch(scene) is None
    assert api.get(f"/v1/scenes/{scene}/mesh.glb").status_code == 200  # from the stored mesh
    worker = _worker(make_client, api)
    assert wait_job(api, queued)["status"] == "succeeded"  # the worker rebuilt it first
    assert svc.store.fetch(scene) is not None
    worker.app.state.svc.backend.threads.stop(timeout=5)

    # submitting while the entry is missing: 409 with Retry-After, and the rebuild is queued
    _evict(api, scene)
    r = api.post("/v1/jobs", json=job_body(scene, seed=1))
    assert r.status_code == 409 and r.json()["code"] == "scene_processing", r.text
    assert int(r.headers["retry-after"]) > 0 and "rebuilt" in r.json()["detail"]
    assert api.get(f"/v1/scenes/{scene}").json()["status"] == "processing"
    assert api.get(f"/v1/scenes/{scene}/mesh.glb").status_code == 200  # during the rebuild
    _worker(make_client, api)
    assert wait_ready(api, scene)["status"] == "ready"
    after = api.post("/v1/jobs", json=job_body(scene, seed=2))
    assert after.status_code == 202, after.text
    assert wait_job(api, after.json()["id"])["status"] == "succeeded"


def test_a_damaged_cache_entry_is_detected_and_rebuilt(make_client, room_file, tmp_path):
    api, scene = _setup(make_client, room_file, tmp_path)
    svc = api.app.state.svc
    path = svc.store.fetch(scene)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: the checksum no longer matches
    path.write_bytes(bytes(data))
    _evict_memory_only(api, scene)

    r = api.post("/v1/jobs", json=job_body(scene))
    assert r.status_code == 409 and r.json()["code"] == "scene_processing", r.text
    _worker(make_client, api)
    assert wait_ready(api, scene)["status"] == "ready"
    read_container(svc.store.fetch(scene))  # a valid entry again (raises if not)
    ok = api.post("/v1/jobs", json=job_body(scene))
    assert ok.status_code == 202 and wait_job(api, ok.json()["id"])["status"] == "succeeded"


def _evict_memory_only(api, scene: str) -> None:
    import worker.jobs

    api.app.state.svc.scenes.forget(scene)
    worker.jobs.context().scenes.forget(scene)


def test_mesh_glb_while_scenes_are_deleted_and_registered_again(make_client, room_file, tmp_path):
    api, scene = _setup(make_client, room_file, tmp_path)
    _worker(make_client, api)
    path, up = room_file
    stop = threading.Event()
    codes: list[int] = []

    def churn() -> None:
        while not stop.is_set():
            api.delete(f"/v1/scenes/{scene}")
            upload(api, path, up)

    t = threading.Thread(target=churn, daemon=True)
    t.start()
    try:
        for _ in range(60):
            r = api.get(f"/v1/scenes/{scene}/mesh.glb")
            codes.append(r.status_code)
            if r.status_code != 200:
                assert r.json()["code"] == "scene_not_found" and r.json()["detail"]
    finally:
        stop.set()
        t.join(timeout=30)
    assert set(codes) <= {200, 404}, codes
    assert 200 in codes
