"""The embedded default end to end: `goalmotion serve` with no REDIS_URL (in-process fakeredis
and a worker thread) as a real process on a free port, driven over HTTP: upload, job, SSE,
JSON + BVH, readiness, metrics. The real sampler when its checkpoints are present."""

from __future__ import annotations

import json
import time

import httpx
import pytest

from tests.service.conftest import STUB, job_body
from tests.service.test_e2e_real import REAL, real_pipeline_available


@pytest.fixture
def embedded_url(goalmotion, tmp_path):
    env = {
        "GOALMOTION_PIPELINE_LOADER": REAL if real_pipeline_available() else STUB,
        "GOALMOTION_SCENE_CACHE_DIR": str(tmp_path / "cache"),
        "GOALMOTION_SSE_HEARTBEAT_S": "1",
    }
    with goalmotion.serve(
        "--log-level", "warning", env=env, ready="/readyz", log=tmp_path / "serve.log"
    ) as url:
        yield url


def test_embedded_serve_end_to_end(embedded_url, room_file):
    path, up = room_file
    with httpx.Client(base_url=embedded_url, timeout=30) as http:
        assert http.get("/readyz").json()["mode"] == "embedded"
        with open(path, "rb") as f:
            r = http.post("/v1/scenes", files={"file": (path.name, f)}, data={"up_axis": up})
        assert r.status_code == 201, r.text
        scene_id = r.json()["id"]
        t0 = time.monotonic()
        while http.get(f"/v1/scenes/{scene_id}").json()["status"] == "processing":
            assert time.monotonic() - t0 < 60
            time.sleep(0.2)
        assert http.get(f"/v1/scenes/{scene_id}").json()["status"] == "ready"

        r = http.post("/v1/jobs", json=job_body(scene_id))
        assert r.status_code == 202, r.text
        location = r.headers["location"]
        events = []
        with http.stream("GET", location + "/events", timeout=120) as st:
            assert st.headers["content-type"].startswith("text/event-stream")
            for line in st.iter_lines():
                if line.startswith("event: "):
                    events.append(line[7:])
        assert events[0] == "queued" and events[-1] == "succeeded", events
        assert "progress" in events and "preview" in events
        job = http.get(location).json()
        assert job["status"] == "succeeded"
        motion = http.get(job["links"]["motion_json"]).json()
        assert motion["frames"] == 120 and len(motion["positions"]) == 120
        bvh = http.get(job["links"]["motion_bvh"])
        assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")
        metrics = http.get("/metrics").text
        assert 'goalmotion_jobs{state="succeeded"} 1.0' in metrics
        index = http.get("/")
        assert index.status_code == 200
        if index.headers["content-type"].startswith("application/json"):
            assert json.loads(index.text)["api"] == "/v1"
        else:
            assert "<html" in index.text.lower()
