"""The API process killed (SIGKILL) and started again while clients stream a job's events:
each client reconnects with `Last-Event-ID` and, over its connections, receives every event of
the stream exactly once and in order, the terminal `succeeded` included. Jobs keep running on
the worker meanwhile (the API holds no job state)."""

from __future__ import annotations

import signal
import threading
import time

import httpx
import redis

from tests.faults.conftest import free_port, new_prefix, worker_env

CLIENTS = 4
OPTIONS = {"stage1_steps": 60, "stage2_steps": 20}  # 80 steps x 0.1 s: ~8 s per job


def _serve(goalmotion, port: int, env: dict, log) -> object:
    proc = goalmotion.start("serve", "--port", str(port), env=env, log=log)
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
        time.sleep(0.1)


class Follower(threading.Thread):
    """Streams one job's events, reconnecting with Last-Event-ID until the terminal one."""

    def __init__(self, base: str, job_id: str) -> None:
        super().__init__(daemon=True)
        self.base, self.job_id = base, job_id
        self.ids: list[str] = []
        self.events: list[str] = []
        self.connections = 0
        self.gaps: list[float] = []
        self.error: Exception | None = None

    def run(self) -> None:
        try:
            self._follow()
        except Exception as e:  # reported by the test
            self.error = e

    def _follow(self) -> None:
        lost_at = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            headers = {"Last-Event-ID": self.ids[-1]} if self.ids else {}
            try:
                with httpx.stream(
                    "GET", f"{self.base}/v1/jobs/{self.job_id}/events", headers=headers, timeout=10
                ) as r:
                    if r.status_code != 200:
                        raise AssertionError(f"{r.status_code}: {r.read()!r}")
                    self.connections += 1
                    if lost_at is not None:  # back: how long it had no stream
                        self.gaps.append(time.monotonic() - lost_at)
                        lost_at = None
                    ev: dict[str, str] = {}
                    for line in r.iter_lines():
                        if line == "" and "id" in ev:
                            self.ids.append(ev["id"])
                            self.events.append(ev.get("event", "message"))
                            if ev.get("event") in ("succeeded", "failed", "canceled"):
                                return
                            ev = {}
                        elif ":" in line and not line.startswith(":"):
                            k, _, v = line.partition(":")
                            ev[k] = v.strip()
            except httpx.TransportError:  # the API went away: reconnect
                lost_at = lost_at if lost_at is not None else time.monotonic()
            time.sleep(0.1)
        raise AssertionError("no terminal event within 120 s")


def test_api_restart_while_clients_stream(
    goalmotion, own_redis, scene_cache_dir, room_file, tmp_path
):
    prefix, port = new_prefix(), free_port()
    env = worker_env(own_redis.url, prefix, scene_cache_dir, GOALMOTION_STUB_STEP_S="0.1")
    log = tmp_path / "service.log"
    worker = goalmotion.start("worker", "--name", f"{prefix}-w", env=env, log=log)
    api = _serve(goalmotion, port, env, log)
    base = f"http://127.0.0.1:{port}"
    try:
        path, up = room_file
        with open(path, "rb") as f:
            scene = httpx.post(
                f"{base}/v1/scenes", files={"file": (path.name, f)}, data={"up_axis": up}
            ).json()["id"]
        while httpx.get(f"{base}/v1/scenes/{scene}").json()["status"] == "processing":
            time.sleep(0.1)
        body = {
            "scene_id": scene,
            "task": "reach",
            "start": {"position": [-2.5, -2.0], "facing_deg": 0},
            "goals": [{"joint": "right_wrist", "position": [-2.3, 1.1, -1.4]}],
            "options": OPTIONS,
        }
        ids = [
            httpx.post(f"{base}/v1/jobs", json=body | {"seed": i}).json()["id"]
            for i in range(CLIENTS)
        ]
        followers = [Follower(base, j) for j in ids]
        for fl in followers:
            fl.start()
        while sum("progress" in fl.events for fl in followers) < 1:
            time.sleep(0.05)

        api.send_signal(signal.SIGKILL)
        api.wait(timeout=10)
        time.sleep(1.0)
        api = _serve(goalmotion, port, env, log)
        for fl in followers:
            fl.join(timeout=150)
            assert fl.error is None, fl.error

        r = redis.Redis.from_url(own_redis.url)
        for fl, job_id in zip(followers, ids, strict=True):
            stream = [sid.decode() for sid, _ in r.xrange(f"{prefix}:job:{job_id}:events")]
            assert fl.ids == stream, (job_id, len(fl.ids), len(stream))  # all, once, in order
            assert fl.events[-1] == "succeeded"
        resumed = [fl for fl in followers if fl.connections > 1]
        assert resumed, "no client had to reconnect: the API was not restarted mid-stream"
        gaps = sorted(g for fl in followers for g in fl.gaps)
        print(
            f"\nAPI SIGKILLed and restarted under {CLIENTS} SSE clients: {len(resumed)} resumed "
            f"with Last-Event-ID after {gaps[0]:.1f}-{gaps[-1]:.1f} s without a connection; "
            f"{sum(len(fl.ids) for fl in followers)} events, none missed or repeated"
        )
        r.close()
    finally:
        goalmotion.stop(api, timeout=5)
        goalmotion.stop(worker, timeout=5)
