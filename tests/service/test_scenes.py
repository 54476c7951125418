"""POST/GET/DELETE /v1/scenes against real Redis with a worker thread building the scene."""

from __future__ import annotations

import io
import zipfile

from tests.service.conftest import upload, wait_ready

PROBLEM = "application/problem+json"


def _problem(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["code"] == code, body
    assert body["detail"]
    return body


def test_upload_builds_on_a_worker_and_is_content_addressed(make_client, room_file, tmp_path):
    client = make_client()
    path, up = room_file
    r = upload(client, path, up)
    assert r.status_code in (200, 201), r.text  # 200 if an earlier test built it
    scene_id = r.json()["id"]
    assert r.headers["location"] == f"/v1/scenes/{scene_id}"
    assert len(scene_id) == 64 and r.json()["source"]["up_axis"] == "z"
    ready = wait_ready(client, scene_id)
    assert ready["status"] == "ready"
    assert ready["floor"]["kind"] == "mesh" and abs(ready["floor"]["y"] - 0.145) < 0.01
    assert ready["grid"]["voxel"] > 0 and len(ready["grid"]["shape"]) == 3

    # the same geometry again, under another name and inside a zip: the existing resource
    again = upload(client, path, up, name="copy.glb")
    assert again.status_code == 200 and again.json()["id"] == scene_id
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.write(path, "room/simple_room.glb")
    zipped = tmp_path / "room.zip"
    zipped.write_bytes(buf.getvalue())
    assert upload(client, zipped, up).json()["id"] == scene_id

    # delete: 204, then 404
    assert client.delete(f"/v1/scenes/{scene_id}").status_code == 204
    _problem(client.get(f"/v1/scenes/{scene_id}"), 404, "scene_not_found")
    _problem(client.delete(f"/v1/scenes/{scene_id}"), 404, "scene_not_found")
    # uploaded once more it is built again (processing -> ready)
    r = upload(client, path, up)
    assert r.status_code == 201 and r.json()["status"] == "processing"
    assert wait_ready(client, scene_id)["status"] == "ready"


def test_upload_limits_and_format_errors(make_client, room_file, tmp_path):
    client = make_client(workers=0, max_upload_bytes=20_000)
    path, up = room_file  # 10.8 kB
    big = tmp_path / "big.obj"
    big.write_bytes(b"v 0 0 0\n" * 4000)  # 32 kB: over the limit
    body = _problem(upload(client, big), 413, "file_too_large")
    assert "20,000" in body["detail"]

    wrong = tmp_path / "scene.fbx"
    wrong.write_bytes(b"not a mesh")
    body = _problem(upload(client, wrong), 415, "unsupported_format")
    assert ".fbx" in body["detail"] and ".glb" in body["detail"]
    _problem(client.post("/v1/scenes", json={"file": "x"}), 415, "unsupported_media_type")
    _problem(
        client.post(
            "/v1/scenes", content=b"--x\r\n", headers={"content-type": "multipart/form-data"}
        ),
        400,
        "bad_request",
    )

    garbage = tmp_path / "broken.glb"
    garbage.write_bytes(b"glTF" + b"\x00" * 64)
    body = _problem(upload(client, garbage), 422, "unreadable")
    assert "broken.glb" in body["detail"]
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"# nothing\n")
    _problem(upload(client, empty), 422, "empty")
    tiny = tmp_path / "tiny.obj"
    tiny.write_bytes(b"v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\n")
    body = _problem(upload(client, tiny), 422, "too_small")
    assert "scale" in body["detail"]

    _problem(upload(client, path, "x"), 422, "validation_error")
    body = _problem(upload(client, path, up, scale="-2"), 422, "validation_error")
    assert body["field"] == "scale"
    body = _problem(
        client.post("/v1/scenes", files={"other": ("a.txt", b"1")}), 422, "validation_error"
    )
    assert body["field"] == "file"


def test_unknown_scene_ids_are_404(make_client):
    client = make_client(workers=0)
    _problem(client.get("/v1/scenes/" + "ab" * 32), 404, "scene_not_found")
    _problem(client.get("/v1/scenes/not-a-hash"), 404, "scene_not_found")


def test_a_failed_build_shows_on_the_scene_and_refuses_jobs(make_client, tmp_path):
    from jobs.scenes import mesh_blob_key
    from tests.service.conftest import job_body

    client = make_client(workers=0)
    cube = tmp_path / "crate.obj"
    s = 0.5  # a geometry no other test uploads (the scene cache is per session)
    v = [(x, y, z) for x in (0, s) for y in (0, s) for z in (0, s)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    cube.write_text(
        "".join(f"v {x} {y} {z}\n" for x, y, z in v)
        + "".join(f"f {' '.join(map(str, f))}\n" for f in faces)
    )
    r = upload(client, cube)
    assert r.status_code == 201 and r.json()["status"] == "processing", r.text
    scene_id = r.json()["id"]
    assert r.json()["triangles"] == 12
    client.app.state.svc.meshes.delete(mesh_blob_key(scene_id))  # lost before any worker ran
    worker = make_client(
        workers=1, key_prefix=client.settings.key_prefix, queue_name=client.settings.queue_name
    )
    failed = wait_ready(worker, scene_id)
    assert failed["status"] == "failed" and "upload again" in failed["error"]["detail"]
    body = _problem(client.post("/v1/jobs", json=job_body(scene_id)), 422, "scene_failed")
    assert body["field"] == "scene_id"
    # uploading it again builds it
    r = upload(client, cube)
    assert r.status_code == 201 and r.json()["status"] == "processing"
    assert wait_ready(worker, scene_id)["status"] == "ready"
