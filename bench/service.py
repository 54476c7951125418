"""`goalmotion bench service`: the service's own overheads, measured on a live deployment that
the benchmark starts itself: a private redis-server (or REDIS_URL), `goalmotion serve` (API
only) and `goalmotion worker` processes (one torch thread each), all on this machine.

- submit-to-start: sequential default reach jobs on an idle worker. `queue overhead` is the
  record's created_at -> started_at (API enqueue + RQ dequeue + the worker's start
  transition, server clocks); `submit to start` adds the client's POST (request parsing, scene
  lookup and the torch-free `models.validation` before the job is queued).
- status polls: `pollers` concurrent clients each GET /v1/jobs/{id} every `poll_interval_s`
  (jittered) for `poll_seconds`; p50 / p99 latency and the rate achieved. A closed-loop run
  (each poller back to back) gives the API's saturation rate.
- throughput: `jobs` default reach jobs submitted at once to 1 worker, then 2x`jobs` to 2
  workers; jobs per minute from first submit to last finish.

The load generator runs in this process, beside the API and the workers on the same cores.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import random
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import redis

from models.settings import PROJECT_ROOT, get_settings

ROOM = ("habitat_simple_room", "simple_room.glb", "z")
JOB = {
    "task": "reach",
    "start": {"position": [-2.5, -2.0], "facing_deg": 0},
    "goals": [{"joint": "right_wrist", "position": [-2.3, 1.1, -1.4]}],
    "seed": 0,
}
TARGETS = {"queue_overhead_ms": 50.0, "status_p99_ms": 20.0, "two_worker_speedup": 1.8}
# how often the benchmark reads its pending jobs' records: the figures come from the records'
# own timestamps (created, started, finished), so a slower check changes none of them; at
# 10 ms the check of 12 pending jobs was ~1,200 Redis reads a second on the cores the two
# workers share
WAIT_POLL_S = 0.1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    v = sorted(values)
    k = min(len(v) - 1, max(0, round(q / 100 * (len(v) - 1))))
    return v[k]


def _summary_ms(values_s: list[float]) -> dict[str, float]:
    ms = [v * 1000 for v in values_s]
    return {
        "n": len(ms),
        "p50": round(_pct(ms, 50), 2),
        "p95": round(_pct(ms, 95), 2),
        "p99": round(_pct(ms, 99), 2),
        "max": round(max(ms), 2) if ms else float("nan"),
        "mean": round(statistics.fmean(ms), 2) if ms else float("nan"),
    }


class Deployment:
    """redis-server + API + workers as child processes; everything is stopped on exit."""

    def __init__(
        self,
        log: Callable[[str], None],
        pipeline_loader: str | None,
        torch_threads: int,
        redis_url: str | None,
    ) -> None:
        self.log = log
        self.tmp = Path(tempfile.mkdtemp(prefix="goalmotion-bench-"))
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        self.redis_proc = None
        tag = f"bench{os.getpid()}"
        if redis_url is None:
            if shutil.which("redis-server") is None:
                raise RuntimeError("bench service needs redis-server on PATH or REDIS_URL")
            port = _free_port()
            self.redis_proc = subprocess.Popen(
                [
                    "redis-server",
                    "--port",
                    str(port),
                    "--bind",
                    "127.0.0.1",
                    "--save",
                    "",
                    "--appendonly",
                    "no",
                    "--dir",
                    str(self.tmp),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            redis_url = f"redis://127.0.0.1:{port}/0"
        self.redis_url = redis_url
        self.r = redis.Redis.from_url(redis_url)
        for _ in range(100):
            with contextlib.suppress(redis.ConnectionError):
                if self.r.ping():
                    break
            time.sleep(0.05)
        self.prefix, self.queue = tag, tag
        self.env = {
            **os.environ,
            "REDIS_URL": redis_url,
            "GOALMOTION_KEY_PREFIX": tag,
            "GOALMOTION_QUEUE_NAME": tag,
            "GOALMOTION_TORCH_THREADS": str(torch_threads),
            "GOALMOTION_SCENE_CACHE_DIR": str(self.tmp / "scenes"),
            # the throughput runs submit 2 x jobs at once from one (open-mode) caller
            "GOALMOTION_MAX_JOBS_IN_FLIGHT": "1000",
            "PYTHONPATH": str(PROJECT_ROOT),
        }
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            self.env[var] = str(torch_threads)  # no native pool wider than the torch one
        if pipeline_loader:
            self.env["GOALMOTION_PIPELINE_LOADER"] = pipeline_loader
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"

    def _spawn(self, args: list[str], name: str) -> subprocess.Popen:
        out = (self.tmp / f"{name}.log").open("w")
        p = subprocess.Popen(
            [sys.executable, "-m", "cli.serve", *args],
            env=self.env,
            cwd=PROJECT_ROOT,
            stdout=out,
            stderr=out,
        )
        self.procs.append(p)
        return p

    def start_api(self) -> None:
        self._spawn(["serve", "--port", str(self.port), "--log-level", "warning"], "api")

    def start_worker(self) -> None:
        i = len(self.workers)
        self.workers.append(
            self._spawn(
                ["worker", "--name", f"{self.queue}-w{i}", "--log-level", "WARNING"], f"worker{i}"
            )
        )

    def wait_workers(self, n: int, timeout: float = 300) -> None:
        from rq import Queue, Worker

        q = Queue(self.queue, connection=self.r)
        t0 = time.monotonic()
        while len(Worker.all(queue=q)) < n:
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"a service process exited; logs in {self.tmp}")
            if time.monotonic() - t0 > timeout:
                raise RuntimeError(f"workers did not start; logs in {self.tmp}")
            time.sleep(0.2)

    def wait_api(self, timeout: float = 300) -> None:
        t0 = time.monotonic()
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            if time.monotonic() - t0 > timeout or self.procs[0].poll() is not None:
                raise RuntimeError(f"the API did not start; logs in {self.tmp}")
            time.sleep(0.2)

    def record(self, job_id: str) -> dict:
        raw = self.r.hgetall(f"{self.prefix}:job:{job_id}")
        return {k.decode(): v.decode() for k, v in raw.items()}

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        if self.redis_proc is not None:
            self.redis_proc.terminate()
            self.redis_proc.wait(timeout=10)
        else:  # a shared Redis: remove what the benchmark wrote
            for pattern in (f"{self.prefix}:*", f"rq:*{self.queue}*"):
                for key in self.r.scan_iter(pattern, count=1000):
                    self.r.delete(key)
        self.r.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


def _wait_done(dep: Deployment, ids: list[str], timeout: float) -> dict[str, dict]:
    t0 = time.monotonic()
    done: dict[str, dict] = {}
    while len(done) < len(ids):
        for job_id in ids:
            if job_id not in done:
                rec = dep.record(job_id)
                if rec.get("status") in ("succeeded", "failed", "canceled"):
                    done[job_id] = rec
        if time.monotonic() - t0 > timeout:
            raise RuntimeError(f"jobs did not finish in {timeout} s; logs in {dep.tmp}")
        time.sleep(WAIT_POLL_S)
    failed = [r for r in done.values() if r.get("status") != "succeeded"]
    if failed:
        raise RuntimeError(f"{len(failed)} job(s) did not succeed: {failed[0].get('error')}")
    return done


def _submit(http: httpx.Client, body: dict) -> tuple[str, float, float]:
    t = time.time()
    r = http.post("/v1/jobs", json=body)
    if r.status_code != 202:
        raise RuntimeError(f"POST /v1/jobs: {r.status_code} {r.text}")
    return r.json()["id"], t, time.time() - t


def _throughput(dep: Deployment, http: httpx.Client, body: dict, n: int) -> dict:
    pids = [p.pid for p in dep.workers]
    cpu0 = sum(_cpu_seconds(p) for p in pids)
    t0 = time.time()
    ids = [_submit(http, body)[0] for _ in range(n)]
    done = _wait_done(dep, ids, timeout=60 * n)
    end = max(float(r["finished_at"]) for r in done.values())
    cpu = sum(_cpu_seconds(p) for p in pids) - cpu0
    secs = [json.loads(r["seconds"])["total"] for r in done.values()]
    workers = sorted({r["worker"] for r in done.values()})
    return {
        "jobs": n,
        "seconds": round(end - t0, 2),
        "jobs_per_min": round(n / (end - t0) * 60, 2),
        "job_seconds_p50": round(_pct(secs, 50), 3),
        "workers_used": len(workers),
        "worker_cpu_s_per_job": round(cpu / n, 3),
        "worker_cores_busy": round(cpu / (end - t0), 2),
    }


async def _get(reader, writer, request: bytes) -> int:
    """One keep-alive HTTP/1.1 GET on an open connection; returns the status code. A minimal
    client, so that the load generator costs the shared cores as little as possible."""
    writer.write(request)
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head[9:12])
    length = 0
    for line in head.split(b"\r\n"):
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    if length:
        await reader.readexactly(length)
    return status


async def _poll(url: str, path: str, pollers: int, seconds: float, interval: float | None) -> dict:
    host, port = url.removeprefix("http://").split(":")
    request = f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode()
    lat: list[float] = []
    errors = 0
    stop = time.monotonic() + seconds

    async def poller() -> None:
        nonlocal errors
        reader, writer = await asyncio.open_connection(host, int(port))
        if interval:
            await asyncio.sleep(random.random() * interval)
        try:
            while time.monotonic() < stop:
                t = time.perf_counter()
                try:
                    ok = await _get(reader, writer, request) == 200
                except (OSError, asyncio.IncompleteReadError):
                    errors += 1
                    reader, writer = await asyncio.open_connection(host, int(port))
                    continue
                dt = time.perf_counter() - t
                if ok:
                    lat.append(dt)
                else:
                    errors += 1
                if interval:
                    await asyncio.sleep(max(0.0, interval * random.uniform(0.8, 1.2) - dt))
        finally:
            writer.close()

    t0 = time.monotonic()
    await asyncio.gather(*(poller() for _ in range(pollers)))
    wall = time.monotonic() - t0
    out = _summary_ms(lat)
    return {
        "pollers": pollers,
        "interval_s": interval,
        "seconds": round(wall, 2),
        "requests": len(lat),
        "rps": round(len(lat) / wall, 1),
        "errors": errors,
        "p50_ms": out["p50"],
        "p99_ms": out["p99"],
        "max_ms": out["max"],
    }


def _memory_mb(pid: int) -> dict[str, float]:
    """Resident set now and at its peak (VmRSS, VmHWM) of a process, MB."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key = line.split(":")[0]
        if key in ("VmRSS", "VmHWM"):
            out["rss_mb" if key == "VmRSS" else "peak_mb"] = round(int(line.split()[1]) / 1024, 1)
    return out


def _maps_torch(pid: int) -> bool:
    """Whether a process has torch's library mapped (it imported torch)."""
    return "libtorch" in Path(f"/proc/{pid}/maps").read_text()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _run_poll(
    dep: Deployment, path: str, pollers: int, seconds: float, interval: float | None
) -> dict:
    import uvloop

    api = dep.procs[0].pid
    c0 = _cpu_seconds(api)
    out = uvloop.run(_poll(dep.url, path, pollers, seconds, interval))
    out["api_cpu_ms_per_request"] = round(
        (_cpu_seconds(api) - c0) / max(1, out["requests"]) * 1000, 3
    )
    return out


def run_service_bench(
    jobs: int = 6,
    latency_jobs: int = 6,
    pollers: int = 100,
    poll_seconds: float = 15.0,
    poll_interval_s: float = 0.25,
    torch_threads: int = 1,
    pipeline_loader: str | None = None,
    redis_url: str | None = None,
    log: Callable[[str], None] = lambda m: None,
) -> dict:
    settings = get_settings()
    folder, name, up = ROOM
    scene_file = settings.scenes_dir / folder / name
    if not scene_file.exists():
        raise RuntimeError(f"scene {scene_file} not found")
    load0 = os.getloadavg()
    dep = Deployment(log, pipeline_loader, torch_threads, redis_url)
    try:
        log("starting the API and one worker")
        dep.start_api()
        dep.start_worker()
        dep.wait_api()
        dep.wait_workers(1)
        memory = {"api_started": _memory_mb(dep.procs[0].pid)}
        http = httpx.Client(base_url=dep.url, timeout=600)
        with scene_file.open("rb") as f:
            r = http.post("/v1/scenes", files={"file": (name, f)}, data={"up_axis": up})
        scene_id = r.json()["id"]
        while http.get(f"/v1/scenes/{scene_id}").json()["status"] == "processing":
            time.sleep(0.1)
        body = {"scene_id": scene_id, **JOB}
        log("warm-up job")
        _wait_done(dep, [_submit(http, body)[0]], timeout=600)

        log(f"submit-to-start: {latency_jobs} sequential jobs")
        post, overhead, submit_to_start = [], [], []
        for _ in range(latency_jobs):
            job_id, t_sent, t_post = _submit(http, body)
            rec = _wait_done(dep, [job_id], timeout=600)[job_id]
            created, started = float(rec["created_at"]), float(rec["started_at"])
            post.append(t_post)
            overhead.append(started - created)
            submit_to_start.append(started - t_sent)

        log(f"throughput: {jobs} jobs, 1 worker")
        one = _throughput(dep, http, body, jobs)

        log(f"status polls: {pollers} pollers")
        done_job = next(iter(_wait_done(dep, [_submit(http, body)[0]], timeout=600)))
        path = f"/v1/jobs/{done_job}"
        paced = _run_poll(dep, path, pollers, poll_seconds, poll_interval_s)
        closed = _run_poll(dep, path, pollers, min(poll_seconds, 8.0), None)

        log("starting a second worker")
        dep.start_worker()
        dep.wait_workers(2)
        _wait_done(dep, [_submit(http, body)[0] for _ in range(2)], timeout=600)
        log(f"throughput: {2 * jobs} jobs, 2 workers")
        two = _throughput(dep, http, body, 2 * jobs)
        for ext in ("glb", "bvh", "npz"):  # the API writes these exports itself
            http.get(f"/v1/jobs/{done_job}/motion.{ext}").raise_for_status()
        http.close()
        memory["api_end"] = _memory_mb(dep.procs[0].pid)
        memory["api_torch_loaded"] = _maps_torch(dep.procs[0].pid)
        for i, w in enumerate(dep.workers):
            memory[f"worker{i}_end"] = _memory_mb(w.pid)
    finally:
        dep.close()
    speedup = round(two["jobs_per_min"] / one["jobs_per_min"], 2)
    q = _summary_ms(overhead)
    result = {
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_before": [round(x, 2) for x in load0],
            "loadavg_after": [round(x, 2) for x in os.getloadavg()],
            "torch_threads_per_worker": torch_threads,
            "pipeline": pipeline_loader or "models.pipeline:Pipeline.load",
        },
        "job": JOB,
        "submit_to_start": {
            "queue_overhead_ms": q,
            "post_ms": _summary_ms(post),
            "submit_to_start_ms": _summary_ms(submit_to_start),
        },
        "status_poll": paced,
        "status_poll_closed_loop": closed,
        "throughput": {"1_worker": one, "2_workers": two, "speedup": speedup},
        "memory": memory,
        "targets": TARGETS,
        "meets": {
            "queue_overhead_ms": q["p50"] <= TARGETS["queue_overhead_ms"],
            "status_p99_ms": paced["p99_ms"] <= TARGETS["status_p99_ms"],
            "two_worker_speedup": speedup >= TARGETS["two_worker_speedup"],
        },
    }
    result["rows"] = [
        {"metric": "queue overhead p50 / p95 ms", "value": f"{q['p50']} / {q['p95']}"},
        {"metric": "POST /v1/jobs p50 ms", "value": result["submit_to_start"]["post_ms"]["p50"]},
        {
            "metric": f"status p50 / p99 ms ({pollers} pollers @ {poll_interval_s}s)",
            "value": f"{paced['p50_ms']} / {paced['p99_ms']} ({paced['rps']} req/s)",
        },
        {
            "metric": "status closed loop p50 / p99 ms",
            "value": f"{closed['p50_ms']} / {closed['p99_ms']} ({closed['rps']} req/s)",
        },
        {"metric": "jobs/min 1 worker", "value": one["jobs_per_min"]},
        {"metric": "jobs/min 2 workers", "value": two["jobs_per_min"]},
        {"metric": "speedup", "value": speedup},
        {
            "metric": "API RSS started / end (peak) MB, torch loaded",
            "value": f"{memory['api_started']['rss_mb']} / {memory['api_end']['rss_mb']} "
            f"({memory['api_end']['peak_mb']}), {memory['api_torch_loaded']}",
        },
        {
            "metric": "worker RSS end (peak) MB",
            "value": ", ".join(
                f"{v['rss_mb']} ({v['peak_mb']})" for k, v in memory.items() if k.startswith("w")
            ),
        },
    ]
    return result
