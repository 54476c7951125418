"""End to end with the real sampler on real Redis: upload a real room, submit a reach job with
the default steps, follow its SSE stream to the end, download JSON and BVH, check the metrics.
Skipped while the trained checkpoints are absent (models/checkpoints)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.service.conftest import GOAL, job_body, read_sse, upload, wait_ready

REAL = "models.pipeline:Pipeline.load"


def real_pipeline_available() -> bool:
    from models.stage1.checkpoint import stage1_path
    from models.stage2.checkpoint import stage2_path

    return stage2_path().exists() and stage1_path("reach").exists()


pytestmark = pytest.mark.skipif(
    not real_pipeline_available(), reason="trained checkpoints not in models/checkpoints"
)


def test_reach_job_end_to_end(make_client, room_file):
    client = make_client(workers=1, pipeline_loader=REAL, preload_pipeline=True)
    path, up = room_file
    r = upload(client, path, up)
    assert r.status_code in (200, 201), r.text
    scene_id = wait_ready(client, r.json()["id"])["id"]

    r = client.post("/v1/jobs", json=job_body(scene_id))
    assert r.status_code == 202, r.text
    job = r.json()
    with client.stream("GET", job["links"]["events"]) as st:
        events = [e for e in read_sse(st) if "event" in e]
    names = [e["event"] for e in events]
    assert names[0] == "queued" and names[-1] == "succeeded", names
    progress = [e["data"] for e in events if e["event"] == "progress"]
    assert {"stage1", "stage2"} <= {p["stage"] for p in progress}
    s1 = [p for p in progress if p["stage"] == "stage1"]
    assert s1[-1]["step"] == s1[-1]["total"] > 1  # one event per sampler step
    preview = [e["data"]["key_joints"] for e in events if e["event"] == "preview"]
    assert len(preview) == 1 and len(preview[0]["right_wrist"]) == 120

    done = client.get(job["links"]["self"]).json()
    assert done["status"] == "succeeded" and done["progress"]["fraction"] == 1.0
    m = done["metrics"]
    assert 0 <= m["dist_to_goal_m"][0] < 0.6, m  # model quality is the pipeline bench's
    assert 0 <= m["max_penetration_m"] < 0.5 and 0 <= m["collision_frame_ratio"] <= 1
    assert 0 <= m["foot_skating_ratio"] <= 1
    assert done["seconds"]["stage1"] > 0 and done["seconds"]["stage2"] > 0

    motion = client.get(done["links"]["motion_json"]).json()
    assert motion["fps"] == 30 and motion["frames"] == 120 and len(motion["joint_names"]) == 22
    pos = np.asarray(motion["positions"])
    assert pos.shape == (120, 22, 3) and np.isfinite(pos).all()
    wrist = pos[:, motion["joint_names"].index("right_wrist")]
    assert math.dist(wrist[-1], GOAL) == pytest.approx(m["dist_to_goal_m"][0], abs=1e-3)
    assert math.dist(wrist[-1], GOAL) < math.dist(wrist[0], GOAL) - 0.1  # it reached out
    assert np.asarray(motion["rotations_6d"]).shape == (120, 22, 6)
    assert motion["model_versions"]

    bvh = client.get(done["links"]["motion_bvh"])
    assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")
    assert "Frames: 120" in bvh.text and "right_wrist" in bvh.text
    glb = client.get(done["links"]["motion_glb"])
    assert glb.status_code == 200 and glb.content[:4] == b"glTF"

    # what the user receives stands on the floor: the glb, skinned from the file alone
    from bench.glb_skin import skinned_vertices
    from models.body import load_body
    from models.settings import get_settings
    from models.stage2.grounding import foot_vertex_ids

    floor = client.get(f"/v1/scenes/{scene_id}").json()["floor"]["y"]
    verts = skinned_vertices(glb.content)
    assert verts.shape[0] == 120
    height = verts[..., 1] - floor
    assert abs(height[0].min()) < 0.01  # the start pose's soles on the floor
    assert height.min() > -0.02  # nothing sinks
    feet = foot_vertex_ids(load_body(get_settings().body_dir))
    sole = np.stack([height[:, ids].min(1) for ids in feet], -1).min(1)
    assert (sole > 0.03).mean() <= 0.05  # a foot on the floor in every frame
    assert m["grounded"] and m["below_floor_m"] <= 0.02
