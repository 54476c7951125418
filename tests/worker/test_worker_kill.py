"""A job whose worker process is killed (SIGKILL, mid-sampling) is retried on another worker.

Three `goalmotion worker` processes on the real Redis; the one that takes the job is killed; its
lease (heartbeat 1 s + grace 2 s here) runs out, the other worker's maintenance pass finds the
job abandoned and RQ's Retry puts it back; the record says `requeued`, then the survivor runs it
to the end (attempts 2). Uses the stub pipeline so that the job is long enough to be killed.
"""

from __future__ import annotations

import signal
import subprocess
import time

from tests.service.conftest import STUB, job_body, read_sse, upload, wait_job, wait_ready


def _worker(goalmotion, settings, name: str, log) -> subprocess.Popen:
    env = {
        "REDIS_URL": settings.redis_url,
        "GOALMOTION_KEY_PREFIX": settings.key_prefix,
        "GOALMOTION_QUEUE_NAME": settings.queue_name,
        "GOALMOTION_SCENE_CACHE_DIR": str(settings.scene_cache_dir),
        "GOALMOTION_PIPELINE_LOADER": STUB,
        "GOALMOTION_STUB_STEP_S": "0.1",
        "GOALMOTION_HEARTBEAT_S": "1",
        "GOALMOTION_HEARTBEAT_GRACE_S": "2",
        "GOALMOTION_MAINTENANCE_INTERVAL_S": "1",
        "GOALMOTION_WORKER_TTL_S": "16",
    }
    return goalmotion.start("worker", "--name", name, "--log-level", "WARNING", env=env, log=log)


def test_killed_workers_job_is_retried_on_another(goalmotion, make_client, room_file, tmp_path):
    client = make_client(workers=0)
    s = client.settings
    names = (f"{s.queue_name}-a", f"{s.queue_name}-b", f"{s.queue_name}-c")
    log = tmp_path / "workers.log"
    procs = {n: _worker(goalmotion, s, n, log) for n in names}
    try:
        t0 = time.monotonic()
        while (
            client.get("/readyz").status_code != 200 or client.get("/readyz").json()["workers"] < 3
        ):
            assert time.monotonic() - t0 < 60, log.read_text()
            assert all(p.poll() is None for p in procs.values()), log.read_text()
            time.sleep(0.2)
        path, up = room_file
        scene_id = upload(client, path, up).json()["id"]
        assert wait_ready(client, scene_id)["status"] == "ready"

        body = job_body(scene_id, options={"stage1_steps": 40, "stage2_steps": 10})
        job = client.post("/v1/jobs", json=body).json()
        running = wait_job(client, job["id"], ("running",), timeout=30)
        while client.get(job["links"]["self"]).json()["progress"]["step"] < 3:
            time.sleep(0.05)
        owner = client.app.state.svc.backend.sync.hget(
            s.key_prefix + ":job:" + job["id"], "worker"
        ).decode()
        assert owner in names and running["attempts"] == 1
        procs[owner].send_signal(signal.SIGKILL)
        procs[owner].wait(timeout=10)

        done = wait_job(client, job["id"], timeout=60)
        assert done["status"] == "succeeded", done
        assert done["attempts"] == 2
        survivor = client.app.state.svc.backend.sync.hget(
            s.key_prefix + ":job:" + job["id"], "worker"
        ).decode()
        assert survivor != owner and survivor in names
        with client.stream("GET", job["links"]["events"]) as st:
            events = [e for e in read_sse(st) if "event" in e]
        names_seen = [e["event"] for e in events]
        requeued = [e["data"] for e in events if e["event"] == "requeued"]
        assert len(requeued) == 1 and "stopped responding" in requeued[0]["reason"]
        assert names_seen.count("started") == 2 and names_seen[-1] == "succeeded"
        assert names_seen.index("requeued") < len(names_seen) - 1 - names_seen[::-1].index(
            "started"
        )

        # with no retries left, a killed worker's job fails with a reason (noticed by the
        # maintenance of the worker still alive)
        client.app.state.svc.settings.job_retries = 0
        job = client.post("/v1/jobs", json=body).json()
        wait_job(client, job["id"], ("running",), timeout=30)
        second = client.app.state.svc.backend.sync.hget(
            s.key_prefix + ":job:" + job["id"], "worker"
        ).decode()
        assert second != owner
        procs[second].send_signal(signal.SIGKILL)
        procs[second].wait(timeout=10)
        failed = wait_job(client, job["id"], timeout=60)
        assert failed["status"] == "failed" and failed["attempts"] == 1, failed
        assert failed["error"]["code"] == "worker_lost"
        assert "stopped responding" in failed["error"]["detail"]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            goalmotion.stop(p, timeout=10)
