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
    _problem(client.post("/v1/scenes", content=b"--x\r\n", headers={
        "content-type": "multipart/form-data"}), 400, "bad_request")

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
    body = _problem(client.post("/v1/scenes", files={"other": ("a.txt", b"1")}), 422,
                    "validation_error")
    assert body["field"] == "file"


def test_unknown_scene_ids_are_404(make_client):
    client = make_client(workers=0)
    _problem(client.get("/v1/scenes/" + "ab" * 32), 404, "scene_not_found")
    _problem(client.get("/v1/scenes/not-a-hash"), 404, "scene_not_found")
