"""`goalmotion bench load`: the service under many clients at once, on loopback, bounded.

A deployment of its own (`bench.service.Deployment`: a private redis-server, `goalmotion serve`
with API keys on, 2 `goalmotion worker` processes), one scene, then `jobs` reach jobs
submitted at once while `clients` concurrent clients use the API: one SSE follower per job
(streams the job's events to the terminal one, resuming with Last-Event-ID if cut) and the
rest status pollers (GET /v1/jobs/{id} of a random job every `poll_interval_s`, jittered,
each on its own keep-alive connection) until every job has finished.

Reported: requests/s and p50 / p99 / max latency of the polls, SSE events and the time to a
stream's first event, errors (any non-2xx answer, refused or cut connection: target 0), peak
resident memory (VmHWM) of the API and the workers, and whether all jobs succeeded. The load
generator shares the machine's cores with the service.
"""

from __future__ import annotations

import asyncio
import os
import random
import time
from collections.abc import Callable

import httpx

from bench.service import JOB, ROOM, Deployment, _get, _memory_mb, _summary_ms, _wait_done
from models.settings import get_settings

KEY = "bench-load-key-0123456789abcdef"  # a key of the benchmark's own deployment
AUTH = {"Authorization": f"Bearer {KEY}"}


async def _load(url: str, ids: list[str], clients: int, interval: float, done) -> dict:
    host, port = url.removeprefix("http://").split(":")
    poll_lat: list[float] = []
    errors: dict[str, int] = {}
    first_event: list[float] = []
    events = 0

    def error(kind: str) -> None:
        errors[kind] = errors.get(kind, 0) + 1

    async def poller() -> None:
        reader, writer = await asyncio.open_connection(host, int(port))
        await asyncio.sleep(random.random() * interval)
        try:
            while not done():
                job = random.choice(ids)
                req = (
                    f"GET /v1/jobs/{job} HTTP/1.1\r\nHost: {host}\r\n"
                    f"Authorization: Bearer {KEY}\r\n\r\n"
                ).encode()
                t = time.perf_counter()
                try:
                    status = await _get(reader, writer, req)
                except (OSError, asyncio.IncompleteReadError) as e:
                    error(f"poll {type(e).__name__}")
                    reader, writer = await asyncio.open_connection(host, int(port))
                    continue
                dt = time.perf_counter() - t
                if status == 200:
                    poll_lat.append(dt)
                else:
                    error(f"poll {status}")
                await asyncio.sleep(max(0.0, interval * random.uniform(0.8, 1.2) - dt))
        finally:
            writer.close()

    async def follower(http: httpx.AsyncClient, job: str) -> None:
        nonlocal events
        last: str | None = None
        t0: float | None = time.perf_counter()
        while True:
            headers = {"Accept": "text/event-stream"} | ({"Last-Event-ID": last} if last else {})
            try:
                async with http.stream("GET", f"/v1/jobs/{job}/events", headers=headers) as r:
                    if r.status_code != 200:
                        error(f"sse {r.status_code}")
                        await asyncio.sleep(1.0)
                        continue
                    event = None
                    async for line in r.aiter_lines():
                        if line.startswith("id:"):
                            last = line[3:].strip()
                            if t0 is not None:  # the stream's first event
                                first_event.append(time.perf_counter() - t0)
                                t0 = None
                        elif line.startswith("event:"):
                            event = line[6:].strip()
                        elif line == "" and event:
                            events += 1
                            if event in ("succeeded", "failed", "canceled"):
                                return
                            event = None
            except httpx.HTTPError as e:
                error(f"sse {type(e).__name__}")
                await asyncio.sleep(0.5)

    limits = httpx.Limits(max_connections=len(ids) + 10, max_keepalive_connections=len(ids) + 10)
    t0 = time.monotonic()
    async with httpx.AsyncClient(
        base_url=url, headers=AUTH, timeout=httpx.Timeout(60.0), limits=limits
    ) as http:
        pollers = max(0, clients - len(ids))
        await asyncio.gather(*(follower(http, j) for j in ids), *(poller() for _ in range(pollers)))
    wall = time.monotonic() - t0
    lat = _summary_ms(poll_lat)
    return {
        "clients": clients,
        "sse_followers": len(ids),
        "pollers": max(0, clients - len(ids)),
        "poll_interval_s": interval,
        "seconds": round(wall, 2),
        "poll_requests": len(poll_lat),
        "poll_rps": round(len(poll_lat) / wall, 1),
        "poll_p50_ms": lat["p50"],
        "poll_p99_ms": lat["p99"],
        "poll_max_ms": lat["max"],
        "sse_events": events,
        "sse_first_event_p50_ms": _summary_ms(first_event)["p50"],
        "errors": sum(errors.values()),
        "errors_by_kind": errors,
    }


def run_load_bench(
    clients: int = 200,
    jobs: int = 50,
    workers: int = 2,
    poll_interval_s: float = 0.5,
    torch_threads: int = 1,
    pipeline_loader: str | None = None,
    log: Callable[[str], None] = lambda m: None,
) -> dict:
    import uvloop

    folder, name, up = ROOM
    scene_file = get_settings().scenes_dir / folder / name
    if not scene_file.exists():
        raise RuntimeError(f"scene {scene_file} not found")
    load0 = os.getloadavg()
    dep = Deployment(log, pipeline_loader, torch_threads, None)
    dep.env |= {
        "GOALMOTION_API_KEYS": f"bench={KEY}",
        "GOALMOTION_MAX_JOBS_IN_FLIGHT": str(jobs),
    }
    try:
        log(f"starting the API and {workers} workers")
        dep.start_api()
        for _ in range(workers):
            dep.start_worker()
        dep.wait_api()
        dep.wait_workers(workers)
        http = httpx.Client(base_url=dep.url, timeout=600, headers=AUTH)
        with scene_file.open("rb") as f:
            scene_id = http.post(
                "/v1/scenes", files={"file": (name, f)}, data={"up_axis": up}
            ).json()["id"]
        while http.get(f"/v1/scenes/{scene_id}").json()["status"] == "processing":
            time.sleep(0.1)
        body = {"scene_id": scene_id, **JOB}
        log("warm-up: one job per worker")
        _wait_done(
            dep, [http.post("/v1/jobs", json=body).json()["id"] for _ in range(workers)], 600
        )

        log(f"{jobs} jobs under {clients} clients")
        t0 = time.time()
        ids = []
        for i in range(jobs):
            r = http.post("/v1/jobs", json=body | {"seed": i})
            if r.status_code != 202:
                raise RuntimeError(f"POST /v1/jobs: {r.status_code} {r.text}")
            ids.append(r.json()["id"])
        finished: set[str] = set()

        def all_done() -> bool:
            for j in ids:
                if j not in finished and dep.record(j).get("status") in (
                    "succeeded",
                    "failed",
                    "canceled",
                ):
                    finished.add(j)
            return len(finished) == len(ids)

        load = uvloop.run(_load(dep.url, ids, clients, poll_interval_s, all_done))
        recs = _wait_done(dep, ids, timeout=60 * jobs)  # raises unless all succeeded
        wall = max(float(r["finished_at"]) for r in recs.values()) - t0
        http.close()
        memory = {"api": _memory_mb(dep.procs[0].pid)}
        for i, w in enumerate(dep.workers):
            memory[f"worker{i}"] = _memory_mb(w.pid)
    finally:
        dep.close()
    result = {
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_before": [round(x, 2) for x in load0],
            "torch_threads_per_worker": torch_threads,
            "pipeline": pipeline_loader or "models.pipeline:Pipeline.load",
        },
        "jobs": {
            "submitted": jobs,
            "succeeded": sum(r.get("status") == "succeeded" for r in recs.values()),
            "workers": workers,
            "seconds": round(wall, 1),
            "jobs_per_min": round(jobs / wall * 60, 1),
        },
        "load": load,
        "memory_mb": memory,
    }
    result["rows"] = [
        {"metric": "jobs succeeded", "value": f"{result['jobs']['succeeded']} / {jobs}"},
        {"metric": "jobs/min (2 workers, under load)", "value": result["jobs"]["jobs_per_min"]},
        {"metric": "clients (SSE + pollers)", "value": f"{len(ids)} + {load['pollers']}"},
        {"metric": "poll requests/s", "value": load["poll_rps"]},
        {
            "metric": "poll p50 / p99 / max ms",
            "value": f"{load['poll_p50_ms']} / {load['poll_p99_ms']} / {load['poll_max_ms']}",
        },
        {"metric": "SSE events", "value": load["sse_events"]},
        {"metric": "errors", "value": load["errors"]},
        {
            "metric": "peak RSS MB (API; workers)",
            "value": f"{memory['api']['peak_mb']}; "
            + ", ".join(str(v["peak_mb"]) for k, v in memory.items() if k != "api"),
        },
    ]
    return result
