"""POST /v1/scenes with several `file` parts: a .gltf with its .bin buffers and textures (the
same id as the same files in a zip), a missing buffer (422 naming it), missing textures (fine),
file names that try to leave the upload folder (422), several meshes (one scene), limits."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest
import trimesh

from tests.service.conftest import wait_ready

PROBLEM = "application/problem+json"
BOOKSHELF = "polyhaven_wooden_bookshelf_worn"


def _problem(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["code"] == code, body
    assert body["detail"]
    return body


def _gltf_files(extents=(1.2, 0.8, 0.6), buffer_dir: str = "") -> dict[str, bytes]:
    """A box as .gltf + separate .bin buffers (names relative to the .gltf)."""
    box = trimesh.creation.box(extents=extents)
    box.apply_translation([0.0, extents[1] / 2, 0.0])
    files = dict(trimesh.Scene(box).export(file_type="gltf"))
    doc = json.loads(files.pop("model.gltf"))
    assert doc["buffers"] and all("uri" in b for b in doc["buffers"])
    out = {}
    for buf in doc["buffers"]:
        name = buf["uri"]
        buf["uri"] = buffer_dir + name
        out[buffer_dir + name] = files.pop(name)
    return {"box.gltf": json.dumps(doc).encode(), **out}


def _post(client, files: dict[str, bytes] | list[tuple[str, bytes]], **data):
    items = files.items() if isinstance(files, dict) else files
    return client.post(
        "/v1/scenes", files=[("file", (n, b)) for n, b in items], data={"up_axis": "y", **data}
    )


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in files.items():
            z.writestr(f"box/{name}", data)
    return buf.getvalue()


def test_gltf_with_its_buffers_as_parts_is_the_zips_scene(make_client):
    client = make_client(workers=0)
    files = _gltf_files()
    r = _post(client, files)
    assert r.status_code == 201, r.text
    scene = r.json()
    assert scene["triangles"] == 12 and scene["source"]["formats"] == ["gltf"]
    assert set(scene["source"]["files"]) == set(files)
    # the same files in a zip, and the parts in another order: the same scene
    assert _post(client, {"box.zip": _zip(files)}).json()["id"] == scene["id"]
    again = _post(client, list(reversed(list(files.items()))))
    assert again.status_code == 200 and again.json()["id"] == scene["id"]


def test_referenced_files_are_found_by_base_name_and_textures_are_optional(make_client):
    client = make_client(workers=0)
    files = _gltf_files(extents=(1.3, 0.8, 0.6), buffer_dir="buffers/")
    doc = json.loads(files["box.gltf"])
    doc["images"] = [{"uri": "textures/wood%20grain.png"}]
    doc["textures"] = [{"source": 0}]
    doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    for mesh in doc["meshes"]:
        for prim in mesh["primitives"]:
            prim["material"] = 0
    files["box.gltf"] = json.dumps(doc).encode()
    flat = {Path(n).name: b for n, b in files.items()}  # buffers/x.bin sent as x.bin
    r = _post(client, flat)  # and the texture not sent at all
    assert r.status_code == 201, r.text
    # with the folder in the part names the same scene
    same = _post(client, {**files, "textures/wood grain.png": b"\x89PNG not really"})
    assert same.status_code == 200 and same.json()["id"] == r.json()["id"]


def test_a_missing_buffer_is_422_naming_it(make_client):
    client = make_client(workers=0)
    files = _gltf_files(extents=(1.4, 0.8, 0.6))
    bins = sorted(n for n in files if n.endswith(".bin"))
    body = _problem(_post(client, {"box.gltf": files["box.gltf"]}), 422, "unreadable")
    assert body["field"] == "file" and body["missing"] == bins
    for name in bins:
        assert name in body["detail"] and f"-F file=@{name}" in body["detail"]
    assert "`file` part" in body["detail"] and "zip" in body["detail"]
    # one of two buffers sent: the other is named
    body = _problem(
        _post(client, {"box.gltf": files["box.gltf"], bins[0]: files[bins[0]]}), 422, "unreadable"
    )
    assert body["missing"] == bins[1:]
    # in a zip without its buffer: the same refusal
    body = _problem(
        _post(client, {"box.zip": _zip({"box.gltf": files["box.gltf"]})}), 422, "unreadable"
    )
    assert body["missing"] == bins


@pytest.mark.parametrize(
    "name",
    [
        "../evil.bin",
        "textures/../../evil.bin",
        "/tmp/evil.bin",
        "..\\evil.bin",
        "textures\\..\\..\\evil.bin",
    ],
)
def test_file_names_cannot_leave_the_upload_folder(make_client, tmp_path, name):
    spool = tmp_path / "spool"
    client = make_client(workers=0, upload_dir=spool)
    files = _gltf_files()
    body = _problem(_post(client, [*files.items(), (name, b"x" * 16)]), 422, "validation_error")
    assert body["field"] == "file" and ".." in body["detail"]
    assert not (tmp_path / "evil.bin").exists() and not Path("/tmp/evil.bin").exists()
    assert not any(spool.iterdir())  # the upload folder is gone


def test_several_meshes_form_one_scene_and_parts_are_checked(make_client, tmp_path):
    client = make_client(workers=0, max_upload_bytes=20_000)
    files = _gltf_files(extents=(1.5, 0.8, 0.6))
    crate = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    crate.apply_translation([2.0, 0.25, 0.0])
    obj = trimesh.exchange.obj.export_obj(crate).encode()
    r = _post(client, {**files, "crate.obj": obj})
    assert r.status_code == 201, r.text
    assert r.json()["triangles"] == 24 and sorted(r.json()["source"]["formats"]) == ["gltf", "obj"]
    # every part's format is checked, side files alone are no scene, names are unique
    body = _problem(_post(client, {**files, "notes.fbx": b"x"}), 415, "unsupported_format")
    assert "notes.fbx" in body["detail"]
    bins = {n: b for n, b in files.items() if n.endswith(".bin")}
    body = _problem(_post(client, bins), 422, "empty")
    assert "no mesh file" in body["detail"]
    _problem(
        _post(client, [*files.items(), ("box.gltf", files["box.gltf"])]), 422, "validation_error"
    )
    # the byte limit is on all parts together
    big = [("a.obj", b"v 0 0 0\n" * 1500), ("b.obj", b"v 0 0 0\n" * 1500)]  # 2 x 12 kB
    _problem(_post(client, big), 413, "file_too_large")


def test_a_real_gltf_with_external_buffer_and_textures(make_client, settings):
    folder = settings.scenes_dir / BOOKSHELF
    gltf = folder / "wooden_bookshelf_worn_1k.gltf"
    if not gltf.exists():
        pytest.skip(f"scene {folder} not found")
    client = make_client(workers=1)
    refused = _problem(_post(client, {gltf.name: gltf.read_bytes()}), 422, "unreadable")
    assert "wooden_bookshelf_worn.bin" in refused["detail"]
    parts = [
        (gltf.name, gltf.read_bytes()),
        ("wooden_bookshelf_worn.bin", (folder / "wooden_bookshelf_worn.bin").read_bytes()),
    ]
    for i, tex in enumerate(sorted((folder / "textures").iterdir())):  # one with its folder
        parts.append((f"textures/{tex.name}" if i == 0 else tex.name, tex.read_bytes()))
    r = _post(client, parts)
    assert r.status_code in (200, 201), r.text
    scene = r.json()
    assert scene["source"]["formats"] == ["gltf"] and scene["triangles"] > 5000
    height = scene["bounds"][1][1] - scene["bounds"][0][1]
    assert 1.0 < height < 3.0  # a bookshelf, in meters, Y up
    ready = wait_ready(client, scene["id"], timeout=120)
    assert ready["status"] == "ready", ready


def test_part_names_stay_inside_the_upload_folder():
    from service.problems import ProblemError
    from service.upload import safe_relative_name

    assert safe_relative_name("textures/wood.jpg").as_posix() == "textures/wood.jpg"
    assert safe_relative_name("./a//b\\c.bin").as_posix() == "a/b/c.bin"
    assert safe_relative_name("we<ird>.png").as_posix() == "we_ird_.png"
    for bad in ("../x.bin", "a/../../x.bin", ".. /x.bin", "..\\x.bin", "/etc/x.bin", "C:\\x.bin"):
        with pytest.raises(ProblemError):
            safe_relative_name(bad)
