"""Redis restarted (SIGTERM: it writes its AOF and exits; then started again on the same
directory) while jobs are queued and running: every job ends succeeded, none is lost; while
Redis is down every API route that needs it answers 503 with Retry-After, never 500; the
workers come back by themselves (`worker.worker.work_until_stopped`)."""

from __future__ import annotations

import time

from tests.faults.conftest import worker_env
from tests.service.conftest import _room, job_body, make_settings, start_client

JOBS, OUTAGE_S = 10, 3.0
OPTIONS = {"stage1_steps": 40, "stage2_steps": 10}


def test_redis_restart_loses_no_job(goalmotion, own_redis, scene_cache_dir, room_file, tmp_path):
    s = make_settings(own_redis.url, scene_cache_dir).model_copy(
        update={"job_retries": 3, "max_jobs_in_flight": JOBS + 1}
    )
    client = start_client(s, workers=0)
    env = worker_env(own_redis.url, s.key_prefix, scene_cache_dir)
    log = tmp_path / "workers.log"
    procs = [
        goalmotion.start("worker", "--name", f"{s.queue_name}-{i}", env=env, log=log)
        for i in range(2)
    ]
    try:
        t0 = time.monotonic()
        while client.get("/readyz").status_code != 200:
            assert time.monotonic() - t0 < 60, log.read_text()[-3000:]
            time.sleep(0.2)
        scene = _room(client, room_file)
        ids = [
            client.post("/v1/jobs", json=job_body(scene, seed=i, options=OPTIONS)).json()["id"]
            for i in range(JOBS)
        ]
        while client.get(f"/v1/jobs/{ids[0]}").json()["status"] != "running":
            time.sleep(0.05)
        time.sleep(0.5)  # mid-sampling

        own_redis.stop()
        down_at = time.monotonic()
        answers: dict[str, set[int]] = {}
        asked = 0
        requests = {
            "GET job": lambda: client.get(f"/v1/jobs/{ids[1]}"),
            "GET events": lambda: client.get(f"/v1/jobs/{ids[1]}/events"),
            "GET jobs": lambda: client.get("/v1/jobs"),
            "POST job": lambda: client.post("/v1/jobs", json=job_body(scene)),
            "GET scene": lambda: client.get(f"/v1/scenes/{scene}"),
            "POST cancel": lambda: client.post(f"/v1/jobs/{ids[2]}/cancel"),
            "readyz": lambda: client.get("/readyz"),
        }
        while time.monotonic() - down_at < OUTAGE_S:
            for name, call in requests.items():
                r = call()
                asked += 1
                answers.setdefault(name, set()).add(r.status_code)
                assert r.status_code == 503, (name, r.status_code, r.text)
                assert r.headers["retry-after"] and r.json()["code"] == "redis_unavailable"
        assert client.get("/healthz").status_code == 200  # the process itself is fine
        own_redis.start()
        up_at = time.monotonic()

        deadline = time.monotonic() + 120
        while True:
            recs = [client.get(f"/v1/jobs/{j}").json() for j in ids]
            if all(r["status"] in ("succeeded", "failed", "canceled") for r in recs):
                break
            assert time.monotonic() < deadline, (recs, log.read_text()[-4000:])
            time.sleep(0.2)
        drained = time.monotonic() - up_at
        assert [r["status"] for r in recs] == ["succeeded"] * JOBS, recs
        again = client.post("/v1/jobs", json=job_body(scene))
        assert again.status_code == 202, again.text
        retried = sum(r["attempts"] > 1 for r in recs)
        print(
            f"\nRedis down {up_at - down_at:.1f} s with {JOBS} jobs queued / running: "
            f"{asked} requests on {len(answers)} routes while it was down, all 503; all "
            f"{JOBS} succeeded {drained:.1f} s after it came back ({retried} ran again)"
        )
    finally:
        for p in procs:
            goalmotion.stop(p, timeout=5)
        client.__exit__(None, None, None)
