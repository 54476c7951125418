"""Ingest: formats, scene-graph flattening, up axis, scale, canonical content address, and one
test per validation failure (small generated bad files)."""

import io
import json
import zipfile

import numpy as np
import pytest
import trimesh

from models.scene import errors
from models.scene.config import SceneConfig
from models.scene.ingest import canonicalize, ingest

from .conftest import box


def _mesh() -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.4)
    m.apply_translation([0.3, 0.4, -0.2])
    return m


def test_same_geometry_in_every_format_has_one_address(tmp_path, fast_config):
    mesh = _mesh()
    keys = {}
    for ext in ("glb", "ply", "stl", "obj"):
        path = tmp_path / f"m.{ext}"
        if ext == "obj":  # 9 significant digits round-trip float32 coordinates exactly
            path.write_text(trimesh.exchange.obj.export_obj(mesh, digits=9))
        else:
            mesh.export(path)
        keys[ext] = ingest(path, fast_config).key
    gltf_dir = tmp_path / "gltf"
    gltf_dir.mkdir()
    for name, data in trimesh.Scene(mesh).export(file_type="gltf").items():
        (gltf_dir / name).write_bytes(data)
    archive = tmp_path / "m.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for f in gltf_dir.iterdir():
            zf.write(f, f.name)
    keys["gltf.zip"] = ingest(archive, fast_config).key
    assert len(set(keys.values())) == 1, keys


def test_address_changes_with_geometry_and_processing(tmp_path, fast_config):
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    _mesh().export(a)
    moved = _mesh()
    moved.apply_translation([0.001, 0, 0])
    moved.export(b)
    assert ingest(a, fast_config).key != ingest(b, fast_config).key
    finer = fast_config.model_copy(update={"voxel_size_m": 0.04})
    assert ingest(a, fast_config).key != ingest(a, finer).key
    looser = fast_config.model_copy(update={"max_triangles": 10**6})  # a limit: same address
    assert ingest(a, fast_config).key == ingest(a, looser).key


def test_scene_graph_transforms_are_flattened(tmp_path, fast_config):
    scene = trimesh.Scene()
    part = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    move = trimesh.transformations.translation_matrix([1, 0, 0])
    scene.add_geometry(part, node_name="a", transform=move)
    rot = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])
    rot[:3, 3] = [-1, 0.5, 0]
    scene.add_geometry(part, node_name="b", transform=rot)  # same geometry, instanced twice
    path = tmp_path / "graph.glb"
    scene.export(path)
    mesh = ingest(path, fast_config)
    assert len(mesh.faces) == 24
    np.testing.assert_allclose(mesh.bounds, [[-1.1, -0.1, -0.1], [1.1, 0.6, 0.1]], atol=1e-5)


def test_z_up_is_rotated_to_y_up_and_scale_applied(tmp_path, fast_config):
    zup = box((0, 0, 1.0), (1.0, 0.5, 2.0))  # 2 m tall along z
    path = tmp_path / "zup.stl"
    zup.export(path)
    mesh = ingest(path, fast_config, up_axis="z", scale=0.5)
    ext = mesh.bounds[1] - mesh.bounds[0]
    np.testing.assert_allclose(ext, [0.5, 1.0, 0.25], atol=1e-5)
    assert mesh.bounds[0, 1] == pytest.approx(0.0, abs=1e-5)  # z = 0 became y = 0
    yup = zup.copy()  # the same triangles authored Y-up at half size
    yup.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    yup.apply_scale(0.5)
    path_y = tmp_path / "yup.stl"
    yup.export(path_y)
    assert ingest(path_y, fast_config).key == mesh.key


def test_weld_and_degenerate_faces():
    # two triangles sharing an edge but with duplicated (slightly noisy) vertices, plus a
    # zero-area triangle and an exact duplicate face
    v = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 1e-7], [0, 1, -1e-7], [1, 1, 0], [2, 2, 2]],
        dtype=np.float32,
    )
    f = np.array([[0, 1, 2], [3, 5, 4], [0, 1, 1], [1, 2, 0], [0, 1, 6 - 6]])
    keys, faces = canonicalize(v, f, 1e-5)
    assert len(keys) == 4  # (0,0,0) (0,1,0) (1,0,0) (1,1,0)
    assert len(faces) == 2


def test_textures_are_not_needed(tmp_path, fast_config):
    """A glTF whose material points at a missing texture file still loads (materials skipped)."""
    mesh = _mesh()
    files = trimesh.Scene(mesh).export(file_type="gltf")
    doc = json.loads(files.pop("model.gltf"))
    doc["images"] = [{"uri": "textures/missing.png"}]
    doc["textures"] = [{"source": 0}]
    doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    for m in doc["meshes"]:
        for prim in m["primitives"]:
            prim["material"] = 0
    (tmp_path / "model.gltf").write_text(json.dumps(doc))
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    assert len(ingest(tmp_path / "model.gltf", fast_config).faces) == len(mesh.faces)


# ------------------------------------------------------------------ validation failures
def _expect(exc: type[errors.SceneError], fn, *args, **kwargs) -> errors.SceneError:
    with pytest.raises(exc) as info:
        fn(*args, **kwargs)
    err = info.value
    assert err.code == exc.code and err.detail and "Traceback" not in err.detail
    return err


def test_unsupported_format(tmp_path, fast_config):
    path = tmp_path / "scene.fbx"
    path.write_bytes(b"Kaydara FBX Binary  \x00")
    err = _expect(errors.UnsupportedFormat, ingest, path, fast_config)
    assert err.status == 415 and ".fbx" in err.detail


def test_empty_file_and_meshless_files(tmp_path, fast_config):
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"")
    _expect(errors.EmptyScene, ingest, empty, fast_config)
    points = tmp_path / "points.obj"
    points.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    _expect(errors.EmptyScene, ingest, points, fast_config)
    flat = tmp_path / "flat.obj"  # only degenerate (collinear) triangles
    flat.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    _expect(errors.EmptyScene, ingest, flat, fast_config)
    archive = tmp_path / "nomesh.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("readme.txt", "no mesh here")
    _expect(errors.EmptyScene, ingest, archive, fast_config)


def test_garbage_is_unreadable(tmp_path, fast_config):
    path = tmp_path / "broken.glb"
    path.write_bytes(b"glTF" + bytes(range(256)) * 4)
    _expect(errors.Unreadable, ingest, path, fast_config)
    missing_bin = tmp_path / "nobin.gltf"
    missing_bin.write_text(
        '{"asset": {"version": "2.0"}, "buffers": [{"uri": "gone.bin", "byteLength": 36}],'
        '"bufferViews": [{"buffer": 0, "byteLength": 36}], "accessors": [{"bufferView": 0,'
        '"componentType": 5126, "count": 3, "type": "VEC3"}], "meshes": [{"primitives":'
        '[{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}], "scenes": [{"nodes":'
        '[0]}], "scene": 0}'
    )
    _expect(errors.Unreadable, ingest, missing_bin, fast_config)
    _expect(errors.Unreadable, ingest, tmp_path / "absent.obj", fast_config)


def test_non_finite_vertices(tmp_path, fast_config):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n")
    err = _expect(errors.NonFinite, ingest, path, fast_config)
    assert "1 vertices" in err.detail


def test_too_many_triangles(tmp_path):
    path = tmp_path / "dense.ply"
    trimesh.creation.icosphere(subdivisions=2).export(path)  # 320 triangles
    err = _expect(errors.TooManyTriangles, ingest, path, SceneConfig(max_triangles=100))
    assert err.status == 413 and "320" in err.detail


def test_too_large_and_too_small(tmp_path, fast_config):
    big = tmp_path / "big.stl"
    box((0, 0, 0), (150.0, 3.0, 10.0)).export(big)
    _expect(errors.TooLarge, ingest, big, fast_config)
    small = tmp_path / "small.stl"
    box((0, 0, 0), (0.05, 0.02, 0.03)).export(small)
    _expect(errors.TooSmall, ingest, small, fast_config)
    # the same file in centimeters is fine once scaled
    cm = tmp_path / "cm.stl"
    box((0, 0, 0), (150.0, 80.0, 60.0)).export(cm)
    assert ingest(cm, fast_config, scale=0.01).bounds[1, 0] == pytest.approx(0.75, abs=1e-4)


def test_file_over_size_limit(tmp_path):
    path = tmp_path / "mesh.ply"
    _mesh().export(path)
    err = _expect(errors.FileTooLarge, ingest, path, SceneConfig(max_file_bytes=1000))
    assert err.status == 413


def test_zip_bomb_and_archive_limits(tmp_path):
    config = SceneConfig(max_archive_bytes=1_000_000, max_archive_members=5)
    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("scene.obj", b"\0" * 5_000_000)  # 5 MB of zeros, ~5 kB compressed
    assert bomb.stat().st_size < 50_000
    _expect(errors.ArchiveTooLarge, ingest, bomb, config)
    # a zip whose headers under-state the size is caught while streaming
    liar = tmp_path / "liar.zip"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("scene.obj", b"\0" * 3_000_000)
    raw = bytearray(buf.getvalue())
    central = raw.rfind(b"PK\x01\x02")
    raw[central + 24 : central + 28] = (100).to_bytes(4, "little")  # declared size: 100 bytes
    liar.write_bytes(bytes(raw))
    with pytest.raises((errors.ArchiveTooLarge, errors.InvalidArchive)):
        ingest(liar, config)
    many = tmp_path / "many.zip"
    with zipfile.ZipFile(many, "w") as zf:
        for i in range(6):
            zf.writestr(f"f{i}.txt", "x")
    _expect(errors.ArchiveTooLarge, ingest, many, config)


def test_bad_archives(tmp_path, fast_config):
    fake = tmp_path / "fake.zip"
    fake.write_bytes(b"this is not a zip archive at all")
    _expect(errors.InvalidArchive, ingest, fake, fast_config)
    escape = tmp_path / "escape.zip"
    with zipfile.ZipFile(escape, "w") as zf:
        zf.writestr("../../evil.obj", "v 0 0 0\n")
    _expect(errors.InvalidArchive, ingest, escape, fast_config)


def test_invalid_parameters(box_file, fast_config):
    _expect(errors.InvalidParameter, ingest, box_file, fast_config, up_axis="x")
    _expect(errors.InvalidParameter, ingest, box_file, fast_config, scale=-1.0)
    _expect(errors.InvalidParameter, ingest, box_file, fast_config, scale=float("nan"))
