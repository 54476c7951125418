"""API keys, owners and per-key limits (real Redis, the stub pipeline).

Keys `alice` and `bob` (one from GOALMOTION_API_KEYS, one from a digest file): 401 without a
key, 403 with a wrong one; each key sees only its own scenes and jobs (404 for the other's),
shared sample scenes are readable by both and deletable by neither; the same geometry
uploaded by both is one scene that outlives one owner's delete; jobs in flight, uploads per
hour, body size and frames x samples are limited.
"""

from __future__ import annotations

import logging
import time

import pytest
from pydantic import SecretStr

from service.auth import KeyConfigError, KeyTable, hash_key, key_file_line, new_key
from service.settings import ServiceSettings
from tests.service.conftest import job_body, upload, wait_job, wait_ready

ALICE, BOB = new_key(), new_key()
A = {"Authorization": f"Bearer {ALICE}"}
B = {"Authorization": f"Bearer {BOB}"}


@pytest.fixture
def keyed(make_client, tmp_path):
    """make(**overrides) -> a client of a service with keys alice (env) and bob (file)."""
    keyfile = tmp_path / "keys.txt"
    keyfile.write_text("# the service's keys\n" + key_file_line("bob", BOB))

    def make(workers: int = 1, **overrides):
        return make_client(
            workers=workers,
            api_keys=SecretStr(f"alice={ALICE}"),
            api_keys_file=keyfile,
            **overrides,
        )

    return make


def _scene(client, room_file, headers) -> str:
    path, up = room_file
    with open(path, "rb") as f:
        r = client.post(
            "/v1/scenes", files={"file": (path.name, f)}, data={"up_axis": up}, headers=headers
        )
    assert r.status_code in (200, 201), r.text
    scene_id = r.json()["id"]
    for _ in range(600):
        body = client.get(f"/v1/scenes/{scene_id}", headers=headers).json()
        if body["status"] != "processing":
            break
        time.sleep(0.1)
    assert body["status"] == "ready", body
    return scene_id


def _problem(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["code"] == code, body
    return body


def test_key_table_reads_env_and_digest_file(tmp_path):
    f = tmp_path / "k.txt"
    f.write_text(f"# comment\n\nbob {hash_key('b-key')}\n")
    t = KeyTable.from_settings(
        ServiceSettings(api_keys=SecretStr("alice=a-key, carol=c-key"), api_keys_file=f)
    )
    assert t.owner_of("a-key") == "alice" and t.owner_of("c-key") == "carol"
    assert t.owner_of("b-key") == "bob" and t.owner_of("nope") is None
    assert "a-key" not in repr(t) and "b-key" not in f.read_text()  # digests only
    assert not KeyTable.from_settings(ServiceSettings()).enabled

    bad = [
        (dict(api_keys=SecretStr("no-equals-sign")), "not `name=key`"),
        (dict(api_keys=SecretStr("a=x,a=y")), "has a key already"),
        (dict(api_keys=SecretStr("anonymous=x")), "reserved"),
        (dict(api_keys=SecretStr("bad name=x")), "must match"),
        (dict(api_keys_file=tmp_path / "missing.txt"), "cannot be read"),
    ]
    f2 = tmp_path / "bad.txt"
    f2.write_text("bob not-a-digest\n")
    bad.append((dict(api_keys_file=f2), "line 1"))
    for kw, words in bad:
        with pytest.raises(KeyConfigError, match=words) as e:
            KeyTable.from_settings(ServiceSettings(**kw))
        assert "=x" not in str(e.value) and "no-equals-sign" not in str(e.value)


def test_keys_are_required_and_checked(keyed):
    client = keyed(workers=0)
    for path in ("/v1/tasks", "/v1/sample-scenes", "/v1/jobs", "/v1/scenes", "/metrics"):
        r = client.get(path)
        _problem(r, 401, "unauthorized")
        assert r.headers["www-authenticate"].startswith("Bearer")
        _problem(client.get(path, headers={"Authorization": "Basic eDp5"}), 401, "unauthorized")
        _problem(client.get(path, headers={"Authorization": "Bearer wrong"}), 403, "forbidden")
        assert client.get(path, headers=A).status_code == 200
        assert client.get(path, headers=B).status_code == 200
    _problem(client.post("/v1/jobs", json={}), 401, "unauthorized")
    _problem(client.get(f"/v1/jobs/{'a' * 32}"), 401, "unauthorized")
    assert client.get("/healthz").status_code == 200
    assert client.get("/readyz").status_code == 503  # no worker, but no key asked for


def test_each_key_sees_only_its_own(keyed, room_file, caplog):
    caplog.set_level(logging.INFO)
    client = keyed()
    scene = _scene(client, room_file, A)
    # bob cannot see, use, download or delete alice's scene
    _problem(client.get(f"/v1/scenes/{scene}", headers=B), 404, "scene_not_found")
    _problem(client.get(f"/v1/scenes/{scene}/mesh.glb", headers=B), 404, "scene_not_found")
    _problem(client.delete(f"/v1/scenes/{scene}", headers=B), 404, "scene_not_found")
    _problem(client.post("/v1/jobs", json=job_body(scene), headers=B), 422, "scene_not_found")
    assert client.get("/v1/scenes", headers=B).json() == {"scenes": []}
    assert [s["id"] for s in client.get("/v1/scenes", headers=A).json()["scenes"]] == [scene]
    assert client.get(f"/v1/scenes/{scene}/mesh.glb", headers=A).status_code == 200

    job = client.post("/v1/jobs", json=job_body(scene), headers=A)
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    for path in ("", "/events", "/motion.json", "/motion.glb"):
        _problem(client.get(f"/v1/jobs/{job_id}{path}", headers=B), 404, "job_not_found")
    _problem(client.post(f"/v1/jobs/{job_id}/cancel", headers=B), 404, "job_not_found")
    assert client.get("/v1/jobs", headers=B).json() == {"jobs": []}
    done = wait_job(_as(client, A), job_id)
    assert done["status"] == "succeeded"
    assert [j["id"] for j in client.get("/v1/jobs", headers=A).json()["jobs"]] == [job_id]
    assert client.get(f"/v1/jobs/{job_id}/motion.json", headers=A).status_code == 200
    # the same Idempotency-Key from another key is another job
    ik = {"Idempotency-Key": "same"}
    a1 = client.post("/v1/jobs", json=job_body(scene), headers=A | ik).json()["id"]
    scene_b = _scene(client, room_file, B)
    assert scene_b == scene  # the same geometry: the same content address
    b1 = client.post("/v1/jobs", json=job_body(scene), headers=B | ik).json()["id"]
    assert a1 != b1
    # no key in the logs at INFO
    assert ALICE not in caplog.text and BOB not in caplog.text


def _as(client, headers):
    """The client with `headers` on every request (for the conftest helpers)."""
    client.headers.update(headers)
    return client


def test_shared_geometry_and_sample_scenes(keyed, room_file):
    client = keyed()
    scene = _scene(client, room_file, A)
    assert _scene(client, room_file, B) == scene
    # alice deletes her copy: bob keeps it and can still run jobs on it
    assert client.delete(f"/v1/scenes/{scene}", headers=A).status_code == 204
    _problem(client.get(f"/v1/scenes/{scene}", headers=A), 404, "scene_not_found")
    assert client.get(f"/v1/scenes/{scene}", headers=B).json()["status"] == "ready"
    assert client.post("/v1/jobs", json=job_body(scene), headers=B).status_code == 202
    assert client.delete(f"/v1/scenes/{scene}", headers=B).status_code == 204
    _problem(client.get(f"/v1/scenes/{scene}", headers=B), 404, "scene_not_found")

    # a sample scene: shared, read by both, deleted by neither
    r = client.post("/v1/sample-scenes/habitat_simple_room", headers=A)
    assert r.status_code in (200, 201), r.text
    sample = r.json()["id"]
    assert wait_ready(_as(client, B), sample)["shared"] is True
    for h in (A, B):
        _problem(client.delete(f"/v1/scenes/{sample}", headers=h), 403, "scene_read_only")
        assert client.get(f"/v1/scenes/{sample}/mesh.glb", headers=h).status_code == 200
        assert client.post("/v1/jobs", json=job_body(sample), headers=h).status_code == 202


def test_limits(keyed, room_file):
    client = keyed(workers=0, max_jobs_in_flight=2, max_uploads_per_hour=1, max_frame_samples=240)
    worker = keyed(
        workers=1,
        key_prefix=client.settings.key_prefix,
        queue_name=client.settings.queue_name,
        max_uploads_per_hour=10,
    )
    scene = _scene(worker, room_file, A)
    worker.app.state.svc.backend.threads.stop(timeout=5)  # from now on jobs stay queued
    # uploads per hour (the worker client's own limit is 10; this one's is 1)
    path, up = room_file
    assert upload(_as(client, B), path, up).status_code in (200, 201)
    r = upload(client, path, up)
    _problem(r, 429, "too_many_uploads")
    assert 0 < int(r.headers["retry-after"]) <= 3601
    client.headers.pop("Authorization")

    # jobs in flight: the queue has no worker now, so 2 stay queued; the third is refused
    jobs = [client.post("/v1/jobs", json=job_body(scene, seed=i), headers=A) for i in range(3)]
    assert [j.status_code for j in jobs] == [202, 202, 429], [j.text for j in jobs]
    assert jobs[2].headers["retry-after"]
    assert client.post("/v1/jobs", json=job_body(scene), headers=B).status_code != 429  # per key
    client.post(f"/v1/jobs/{jobs[0].json()['id']}/cancel", headers=A)
    assert client.post("/v1/jobs", json=job_body(scene, seed=9), headers=A).status_code == 202

    # frames x samples
    big = job_body(scene, frames=120, samples=4)
    body = _problem(client.post("/v1/jobs", json=big, headers=B), 422, "job_too_large")
    assert body["field"] == "samples" and "240" in body["detail"]

    # request bodies: 413 past max_request_bytes, before any route runs (no key needed)
    huge = b'{"scene_id": "' + b"a" * (2 << 20) + b'"}'
    r = client.post("/v1/jobs", content=huge, headers={"Content-Type": "application/json"})
    _problem(r, 413, "payload_too_large")

    def chunks():
        for _ in range(40):
            yield b" " * 65536

    r = client.post("/v1/jobs", content=chunks(), headers={"Content-Type": "application/json"})
    _problem(r, 413, "payload_too_large")  # no Content-Length: counted as it streams


def test_python_client_sends_its_key(keyed, monkeypatch):
    from models.settings import PROJECT_ROOT

    monkeypatch.syspath_prepend(str(PROJECT_ROOT / "clients" / "python"))
    from goalmotion_client import ApiError, GoalMotionClient

    client = keyed(workers=0)
    transport = client._transport  # the TestClient's ASGI transport
    with GoalMotionClient("http://testserver", transport=transport, api_key=ALICE) as gm:
        assert gm.tasks()
    monkeypatch.setenv("GOALMOTION_API_KEY", BOB)
    with GoalMotionClient("http://testserver", transport=transport) as gm:
        assert gm.tasks()
    monkeypatch.delenv("GOALMOTION_API_KEY")
    with GoalMotionClient("http://testserver", transport=transport) as gm:
        with pytest.raises(ApiError) as e:
            gm.tasks()
        assert e.value.status == 401


def test_cors_only_for_configured_origins(keyed):
    pre = {"Origin": "https://app.example", "Access-Control-Request-Method": "POST"}
    allowed = keyed(workers=0, cors_origins=["https://app.example"])
    r = allowed.options(
        "/v1/jobs", headers=pre | {"Access-Control-Request-Headers": "authorization"}
    )
    assert (
        r.status_code == 200 and r.headers["access-control-allow-origin"] == "https://app.example"
    )
    assert "authorization" in r.headers["access-control-allow-headers"].lower()
    got = allowed.get("/v1/tasks", headers=A | {"Origin": "https://app.example"})
    assert got.headers["access-control-allow-origin"] == "https://app.example"
    other = allowed.get("/v1/tasks", headers=A | {"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in other.headers
    default = keyed(workers=0)  # none configured: the served web client needs no CORS
    r = default.get("/v1/tasks", headers=A | {"Origin": "https://app.example"})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers


def test_open_mode_without_keys(make_client, room_file, caplog):
    caplog.set_level(logging.WARNING)
    client = make_client()
    assert "no API keys configured" in caplog.text
    scene = _scene(client, room_file, {})
    assert client.get(f"/v1/scenes/{scene}").json()["shared"] is False
    assert client.post("/v1/jobs", json=job_body(scene)).status_code == 202
    assert client.delete(f"/v1/scenes/{scene}").status_code == 204
    assert client.get(f"/v1/scenes/{scene}").status_code == 404
