"""Service test fixtures: a real Redis (127.0.0.1:6379, database GOALMOTION_TEST_REDIS_DB,
default 9, flushed before and after), per-test key prefixes and queue names, a session scene
cache with the small real room from ../shared/data/scenes, worker threads on the real Redis,
and the stub pipeline (tests/service/stub_pipeline.py) for queue mechanics.
"""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

import pytest
import redis

from service.backend import RedisBackend
from service.settings import ServiceSettings
from worker.worker import WorkerThreads

REDIS_DB = int(os.environ.get("GOALMOTION_TEST_REDIS_DB", "9"))
REDIS_URL = os.environ.get("GOALMOTION_TEST_REDIS_URL", f"redis://127.0.0.1:6379/{REDIS_DB}")
STUB = "tests.service.stub_pipeline:load"
ROOM = ("habitat_simple_room", "simple_room.glb", "z")
# a free spot of that room (floor y = 0.145) and a hand goal 0.6 m in front of it
START = [-2.5, -2.0]
GOAL = [-2.3, 1.1, -1.4]
INSIDE_OBSTACLE = [2.5, 1.0, 1.5]  # 0.83 m inside the box at x 1.5..3.5, z 0.5..2.5


@pytest.fixture(scope="session")
def redis_url():
    r = redis.Redis.from_url(REDIS_URL)
    try:
        r.ping()
    except redis.ConnectionError:
        pytest.skip(f"no Redis at {REDIS_URL}")
    r.flushdb()
    yield REDIS_URL
    r.flushdb()
    r.close()


@pytest.fixture(scope="session")
def scene_cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("scene-cache")


@pytest.fixture(scope="session")
def room_file(settings) -> tuple[Path, str]:
    folder, name, up = ROOM
    path = settings.scenes_dir / folder / name
    if not path.exists():
        pytest.skip(f"scene {path} not found")
    return path, up


@pytest.fixture
def svc_settings(redis_url, scene_cache_dir) -> ServiceSettings:
    return make_settings(redis_url, scene_cache_dir)


def make_settings(redis_url: str, scene_cache_dir: Path) -> ServiceSettings:
    """Settings with a fresh key prefix and queue (tests never see each other's jobs)."""
    tag = uuid.uuid4().hex[:10]
    return ServiceSettings(
        redis_url=redis_url,
        key_prefix=f"gmtest-{tag}",
        queue_name=f"gmtest-{tag}",
        scene_cache_dir=scene_cache_dir,
        pipeline_loader=STUB,
        preload_pipeline=False,
        heartbeat_s=1,
        heartbeat_grace_s=2,
        maintenance_interval_s=1,
        worker_ttl_s=16,
        sse_heartbeat_s=0.5,
        job_retries=2,
    )


class ThreadedRedisBackend(RedisBackend):
    """Real Redis, with worker threads in the test process (the embedded worker class)."""

    def __init__(self, url: str, workers: int = 1) -> None:
        super().__init__(url)
        self.n_workers = workers
        self.threads: WorkerThreads | None = None

    def start(self, settings: ServiceSettings) -> None:
        self.threads = WorkerThreads(
            settings,
            lambda: redis.Redis.from_url(self.url),
            self.n_workers,
            prefix=f"t-{uuid.uuid4().hex[:8]}",
        )
        self.threads.start()

    def stop(self) -> None:
        if self.threads is not None:
            self.threads.stop(timeout=5)
        super().stop()


def start_client(settings: ServiceSettings, workers: int = 1):
    """A started TestClient on real Redis with `workers` worker threads (call __exit__)."""
    from fastapi.testclient import TestClient

    from service.app import create_app

    client = TestClient(create_app(settings, ThreadedRedisBackend(settings.redis_url, workers)))
    client.__enter__()
    client.settings = settings
    return client


@pytest.fixture
def make_client(svc_settings):
    """make_client(workers=1, **settings overrides) -> a started TestClient."""
    clients = []

    def make(workers: int = 1, **overrides):
        client = start_client(svc_settings.model_copy(update=overrides), workers)
        clients.append(client)
        return client

    yield make
    for c in clients:
        c.__exit__(None, None, None)


def upload(client, path: Path, up_axis: str = "y", name: str | None = None, **fields):
    with open(path, "rb") as f:
        return client.post(
            "/v1/scenes",
            files={"file": (name or path.name, f)},
            data={"up_axis": up_axis, **fields},
        )


def wait_ready(client, scene_id: str, timeout: float = 60.0) -> dict:
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        body = client.get(f"/v1/scenes/{scene_id}").json()
        if body["status"] != "processing":
            return body
        time.sleep(0.1)
    raise AssertionError(f"scene {scene_id} still processing after {timeout} s")


def wait_job(
    client, job_id: str, states=("succeeded", "failed", "canceled"), timeout: float = 60.0
) -> dict:
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        body = client.get(f"/v1/jobs/{job_id}").json()
        if body["status"] in states:
            return body
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} not in {states} after {timeout} s: {body}")


def iter_sse(response):
    """Yield the events of a stream as {event, id, data}; comment lines as {'comment': ...}."""
    import json

    cur = {}
    for line in response.iter_lines():
        if line == "":
            if cur:
                yield cur
            cur = {}
        elif line.startswith(":"):
            yield {"comment": line[1:].strip()}
        else:
            key, _, value = line.partition(": ")
            cur[key] = json.loads(value) if key == "data" else value
    if cur:
        yield cur


def read_sse(response) -> list[dict]:
    return list(iter_sse(response))


def job_body(scene_id: str, **kw) -> dict:
    body = {
        "scene_id": scene_id,
        "task": "reach",
        "start": {"position": list(START), "facing_deg": 0},
        "goals": [{"joint": "right_wrist", "position": list(GOAL)}],
        "seed": 0,
    }
    body.update(kw)
    return body


def _room(client, room_file) -> str:
    path, up = room_file
    r = upload(client, path, up)
    assert r.status_code in (200, 201), r.text
    scene = wait_ready(client, r.json()["id"])
    assert scene["status"] == "ready", scene
    return scene["id"]


def idle_room(make_client, room_file, **overrides):
    """(client with no worker, scene id): the room built by another client's worker, which is
    then stopped, so that jobs submitted afterwards stay queued."""
    client = make_client(workers=0, **overrides)
    builder = make_client(
        workers=1,
        key_prefix=client.settings.key_prefix,
        queue_name=client.settings.queue_name,
        **overrides,
    )
    path, up = room_file
    scene_id = upload(client, path, up).json()["id"]
    assert wait_ready(client, scene_id)["status"] == "ready"
    builder.app.state.svc.backend.threads.stop(timeout=5)
    return client, scene_id


@pytest.fixture
def room(make_client, room_file):
    """(client, scene_id) with the room uploaded and built."""
    client = make_client()
    return client, _room(client, room_file)


@pytest.fixture(scope="module")
def shared_room(redis_url, scene_cache_dir, room_file):
    """Like `room`, one per module: for tests that only read (e.g. refused requests)."""
    client = start_client(make_settings(redis_url, scene_cache_dir))
    try:
        yield client, _room(client, room_file)
    finally:
        client.__exit__(None, None, None)
