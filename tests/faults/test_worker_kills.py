"""20 jobs while `goalmotion worker` processes are SIGKILLed at random moments: all 20
succeed, each is recorded finished once (one terminal event, one count in the stats), none is
lost. Printed: the time from each kill to its job's `requeued` event (bounded by the lease,
heartbeat 1 s + grace 2 s here, plus a maintenance pass, 1 s) and to its running again (plus
the wait behind the queue, which RQ's retry joins at the back)."""

from __future__ import annotations

import random
import signal
import time

from tests.faults.conftest import worker_env
from tests.service.conftest import _room, job_body, make_settings, read_sse, start_client

JOBS, WORKERS, KILLS = 20, 3, 6
OPTIONS = {"stage1_steps": 40, "stage2_steps": 10}


def _mmm(xs: list[float]) -> str:
    xs = sorted(xs)
    return f"{xs[0]:.1f} / {xs[len(xs) // 2]:.1f} / {xs[-1]:.1f}"


def _stream_ms(event_id: str) -> float:
    return float(event_id.split("-")[0]) / 1000.0


def test_workers_killed_at_random_moments(
    goalmotion, own_redis, scene_cache_dir, room_file, tmp_path
):
    s = make_settings(own_redis.url, scene_cache_dir).model_copy(
        update={"job_retries": 3, "max_jobs_in_flight": JOBS}
    )
    client = start_client(s, workers=0)
    env = worker_env(own_redis.url, s.key_prefix, scene_cache_dir)
    log = tmp_path / "workers.log"
    procs: dict[str, object] = {}

    def spawn() -> None:
        name = f"{s.queue_name}-w{len(procs)}"
        procs[name] = goalmotion.start(
            "worker", "--name", name, "--log-level", "WARNING", env=env, log=log
        )

    try:
        for _ in range(WORKERS):
            spawn()
        t0 = time.monotonic()
        while (
            client.get("/readyz").status_code != 200
            or client.get("/readyz").json()["workers"] < WORKERS
        ):
            assert time.monotonic() - t0 < 60, log.read_text()[-3000:]
            time.sleep(0.2)
        scene = _room(client, room_file)
        ids = []
        for i in range(JOBS):
            r = client.post("/v1/jobs", json=job_body(scene, seed=i, options=OPTIONS))
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])

        rng = random.Random(7)
        kills: list[tuple[float, str, str]] = []  # (when, job, worker)
        deadline = time.monotonic() + 240
        while True:
            recs = {j: client.get(f"/v1/jobs/{j}").json() for j in ids}
            if all(r["status"] in ("succeeded", "failed", "canceled") for r in recs.values()):
                break
            assert time.monotonic() < deadline, (recs, log.read_text()[-3000:])
            time.sleep(rng.uniform(0.3, 1.5))
            if len(kills) >= KILLS:
                continue
            killed = {k[1] for k in kills}
            sync = client.app.state.svc.backend.sync
            running = []
            for j in ids:
                owner = sync.hget(f"{s.key_prefix}:job:{j}", "worker")
                status = sync.hget(f"{s.key_prefix}:job:{j}", "status")
                if status == b"running" and owner and j not in killed:
                    name = owner.decode()
                    if name in procs and procs[name].poll() is None:
                        running.append((j, name))
            if not running:
                continue
            job, name = rng.choice(running)
            when = time.time()  # the job was running when its record was read, before this
            procs[name].send_signal(signal.SIGKILL)
            procs[name].wait(timeout=10)
            kills.append((when, job, name))
            spawn()  # a process manager would restart it

        statuses = [recs[j]["status"] for j in ids]
        assert statuses == ["succeeded"] * JOBS, statuses
        detects, reruns, hits = [], [], 0
        for when, job, _ in kills:
            with client.stream("GET", f"/v1/jobs/{job}/events") as st:
                events = [e for e in read_sse(st) if "event" in e]
            names = [e["event"] for e in events]
            assert names.count("succeeded") == 1 and names[-1] == "succeeded", names
            done = _stream_ms(events[-1]["id"])
            if done <= when:  # it finished between the read of its record and the kill
                assert names.count("started") == recs[job]["attempts"] == 1, names
                continue
            hits += 1
            assert names.count("started") == recs[job]["attempts"] >= 2, names
            requeued = [_stream_ms(e["id"]) for e in events if e["event"] == "requeued"]
            restarted = [_stream_ms(e["id"]) for e in events if e["event"] == "started"]
            back = min(t for t in requeued if t > when)
            detects.append(back - when)
            reruns.append(min(t for t in restarted if t > back) - when)
        assert hits >= 3, f"{hits} of {len(kills)} kills hit a running job"
        for j in ids:
            assert client.get(f"/v1/jobs/{j}/motion.json").status_code == 200
        stats = client.app.state.svc.backend.sync.hgetall(f"{s.key_prefix}:stats:jobs")
        assert int(stats[b"succeeded"]) == JOBS and b"failed" not in stats  # recorded once each
        print(
            f"\n{len(kills)} SIGKILLs during {JOBS} jobs on {WORKERS} workers (min / median / "
            f"max): kill -> requeued {_mmm(detects)} s; kill -> running again {_mmm(reruns)} s "
            "(requeued jobs wait behind the queue)"
        )
        assert max(detects) < 10, detects  # lease 3 s + maintenance 1 s + the wake-up
    finally:
        for p in procs.values():
            goalmotion.stop(p, timeout=5)
        client.__exit__(None, None, None)
