"""The Python client (clients/python) against a running service: sample scene, upload, submit,
Server-Sent Events, wait, downloads (the glb validated and skinned by hand), errors, example."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

from tests.clients.conftest import ROOT, TABLE
from tests.gltf_tools import Glb, assert_valid

START = ([0.0, 0.0, 0.9], 180.0)  # in front of the table (+z side), facing it
GOAL = [0.1, 0.84, 0.18]  # 4 cm above the table top
RW = 21


@pytest.fixture(scope="module")
def finished(client_module, table_scene):
    """One reach job, followed through its events."""
    gm = client_module
    job = gm.submit(
        table_scene.id, "reach", start=START, goals=[("right_wrist", GOAL)], seconds=3, seed=1
    )
    assert job.status in ("queued", "running")
    events = list(gm.events(job.id))
    return gm, job.id, events


@pytest.fixture(scope="module")
def client_module(service_url):
    from goalmotion_client import GoalMotionClient

    with GoalMotionClient(service_url, timeout=120.0) as c:
        yield c


def test_sample_scenes_listed_and_ready(client, table_scene):
    names = [s["name"] for s in client.sample_scenes()]
    assert TABLE in names
    assert table_scene.status == "ready" and table_scene.triangles > 100
    assert abs(table_scene.floor["y"]) < 0.01
    again = client.use_sample_scene(TABLE)  # the same content address, no second build
    assert again.id == table_scene.id


def test_events_stream_progress_preview_and_final(finished):
    gm, job_id, events = finished
    names = [e.event for e in events]
    assert names[-1] == "succeeded", names
    fractions = [e.data["fraction"] for e in events if e.event == "progress"]
    assert fractions and fractions == sorted(fractions) and fractions[-1] <= 1.0
    preview = [e for e in events if e.event == "preview"]
    assert preview, names
    paths = preview[0].data["key_joints"]
    assert "right_wrist" in paths and len(paths["right_wrist"]) == 90
    assert all(e.id for e in events)  # resumable: every event has an id
    # Resuming after the preview replays only what came after it.
    rest = list(gm.events(job_id, last_event_id=preview[0].id))
    assert [e.event for e in rest] == names[names.index("preview") + 1 :]


def test_wait_and_downloads(finished, tmp_path, service_url):
    gm, job_id, _ = finished
    job = gm.wait(job_id, timeout=60)
    assert job.status == "succeeded" and job.metrics is not None
    motion = gm.motion(job_id)
    assert motion["frames"] == 90 and np.asarray(motion["positions"]).shape == (90, 22, 3)
    glb_path = gm.download(job_id, "glb", tmp_path / "motion.glb")
    import httpx

    with_scene = httpx.get(
        f"{service_url}/v1/jobs/{job_id}/motion.glb", params={"include_scene": "true"}, timeout=60
    )
    with_scene.raise_for_status()
    (tmp_path / "motion_scene.glb").write_bytes(with_scene.content)
    mesh = httpx.get(f"{service_url}/v1/scenes/{job.raw['scene_id']}/mesh.glb", timeout=60)
    mesh.raise_for_status()
    assert mesh.headers["content-type"] == "model/gltf-binary"
    (tmp_path / "scene_mesh.glb").write_bytes(mesh.content)
    reports = assert_valid(glb_path, tmp_path / "motion_scene.glb", tmp_path / "scene_mesh.glb")
    sizes = {p.name: p.stat().st_size for p in tmp_path.glob("*.glb")}
    print(f"\n[clients] glb sizes: {sizes}")
    assert reports[1]["info"]["totalTriangleCount"] > reports[0]["info"]["totalTriangleCount"]
    # The file's skinned wrist region follows the motion at its last frame.
    g = Glb(glb_path.read_bytes())
    verts = g.skinned_vertices("body", 89)
    ibm = g.accessor(g.doc["skins"][0]["inverseBindMatrices"])
    rest_v = g.accessor(g.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"])
    region = np.linalg.norm(rest_v + ibm[RW, :3, 3], axis=1) < 0.06
    wrist = np.asarray(motion["positions"][-1][RW])
    assert np.linalg.norm(verts[region].mean(axis=0) - wrist) < 0.05
    bvh = gm.download(job_id, "bvh")
    assert bvh.startswith(b"HIERARCHY")
    assert job.links["motion_npz"] == f"/v1/jobs/{job_id}/motion.npz"
    with np.load(io.BytesIO(gm.download(job_id, "npz"))) as npz:
        assert npz["poses"].shape == (90, 66)
        np.testing.assert_allclose(npz["trans"], motion["root_translation"], atol=1e-5)


def test_upload_scene_and_api_errors(client, tmp_path):
    from goalmotion_client import ApiError

    obj = tmp_path / "room.obj"  # a 4 x 4 m floor and a 1 m box on it
    v = [(-2, 0, -2), (2, 0, -2), (2, 0, 2), (-2, 0, 2)]
    v += [(x, y, z) for x in (0.5, 1.5) for y in (0, 1) for z in (0.5, 1.5)]
    f = [(1, 3, 2), (1, 4, 3)]
    b = [
        (5, 6, 8, 7),
        (9, 11, 12, 10),
        (5, 9, 10, 6),
        (7, 8, 12, 11),
        (5, 7, 11, 9),
        (6, 10, 12, 8),
    ]
    f += [t for q in b for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    obj.write_text(
        "".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in f)
    )
    scene = client.upload_scene(obj)
    assert scene.status == "ready" and scene.triangles == 14
    with pytest.raises(ApiError) as e:  # a joint that reach has no goal for
        client.submit(
            scene.id,
            "reach",
            start=([-1.0, 0.0, -1.0], 0.0),
            goals=[("left_foot", [0.0, 0.1, 0.0])],
        )
    assert e.value.status == 422 and e.value.field.startswith("goals[0]")
    assert "left_foot" in e.value.detail
    bad = tmp_path / "notes.txt"
    bad.write_text("not a mesh")
    with pytest.raises(ApiError) as e:
        client.upload_scene(bad)
    assert e.value.status == 415 and e.value.detail
    with pytest.raises(ApiError) as e:
        client.get_job("0" * 32)
    assert e.value.status == 404


def test_upload_parts_names_files_like_the_folder(tmp_path):
    from goalmotion_client import upload_parts

    for name in ("shelf.gltf", "shelf.bin", "textures/wood.jpg", "LICENSE.txt", "README.md"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_bytes(b"x")
    assert [n for n, _ in upload_parts(tmp_path)] == [
        "shelf.bin",
        "shelf.gltf",
        "textures/wood.jpg",
    ]
    other = tmp_path.parent / f"{tmp_path.name}-other.jpg"
    other.write_bytes(b"x")
    given = [tmp_path / "shelf.bin", tmp_path / "shelf.gltf", tmp_path / "textures/wood.jpg", other]
    assert [n for n, _ in upload_parts(given)] == [
        "shelf.bin",
        "shelf.gltf",
        "textures/wood.jpg",
        other.name,
    ]
    assert upload_parts(str(tmp_path / "shelf.gltf")) == [("shelf.gltf", tmp_path / "shelf.gltf")]
    with pytest.raises(ValueError):
        upload_parts(tmp_path / "textures")  # a folder without a mesh
    with pytest.raises(FileNotFoundError):
        upload_parts([tmp_path / "gone.gltf"])


def test_upload_a_gltf_with_external_files(client, settings):
    from goalmotion_client import ApiError

    folder = settings.scenes_dir / "polyhaven_wooden_bookshelf_worn"
    gltf = folder / "wooden_bookshelf_worn_1k.gltf"
    if not gltf.exists():
        pytest.skip(f"scene {folder} not found")
    scene = client.upload_scene(folder, wait=False)  # the folder: gltf, bin, textures/
    assert scene.triangles and scene.triangles > 5000
    files = [gltf, folder / "wooden_bookshelf_worn.bin", *sorted(folder.glob("textures/*"))]
    assert client.upload_scene(files, wait=False).id == scene.id
    with pytest.raises(ApiError) as e:
        client.upload_scene(gltf)
    assert e.value.status == 422 and "wooden_bookshelf_worn.bin" in e.value.detail


def test_example_script(service_url, tmp_path):
    out = tmp_path / "example"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "clients" / "python" / "example.py"),
            "--url",
            service_url,
            "--out",
            str(out),
            "--seconds",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    motion = json.loads((out / "motion.json").read_text())
    assert motion["frames"] == 60
    assert (out / "motion.glb").stat().st_size > 100_000
    assert (out / "motion.bvh").read_text().startswith("HIERARCHY")
    assert "dist_to_goal_m" in proc.stdout


def test_tasks_and_stage_spans_are_the_services(client):
    from jobs.records import STAGE_SPAN
    from models.tasks import TASKS

    tasks = {t.name: t for t in client.tasks()}
    assert list(tasks) == list(TASKS)
    assert tasks["reach"].goal_joints == TASKS["reach"].goal_joints == ("right_wrist",)
    assert tasks["climb"].key_joints == TASKS["climb"].key_joints
    assert client.stage_spans() == STAGE_SPAN


def test_a_climb_job_without_a_start(client):
    """The climbing-wall sample, eight holds, no start: the service solves the start pose."""
    if not any(t.name == "climb" and t.available for t in client.tasks()):
        pytest.skip("the service has no climb model")
    wall = client.use_sample_scene("climbing_wall", timeout=300)
    holds = {
        ("left_wrist", 0): [-0.49, 1.57, 0.08],
        ("right_wrist", 0): [0.22, 1.62, 0.08],
        ("left_foot", 0): [-0.45, 0.37, 0.08],
        ("right_foot", 0): [0.24, 0.37, 0.08],
        ("left_wrist", 89): [-0.30, 1.92, 0.08],
        ("right_wrist", 89): [0.46, 1.92, 0.08],
        ("left_foot", 89): [-0.32, 0.64, 0.08],
        ("right_foot", 89): [0.44, 0.66, 0.08],
    }
    goals = [(j, p, f) for (j, f), p in holds.items()]
    from goalmotion_client import ApiError

    with pytest.raises(ApiError) as err:  # seven of the eight: a 422 naming the missing one
        client.submit(wall.id, "climb", None, goals[:-1], frames=90)
    assert (err.value.status, err.value.code) == (422, "missing_goals")
    assert "right_foot@89" in err.value.detail
    job = client.wait(client.submit(wall.id, "climb", None, goals, frames=90).id, timeout=300)
    assert job.status == "succeeded", job
    motion = client.motion(job.id)
    d = motion["metrics"]["dist_to_goal_m"]
    assert len(d) == 8 and max(d) <= 0.20, d
