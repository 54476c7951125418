"""Fault tests: each test runs its own `redis-server` (AOF on, as in docker-compose.yml) on a
free port in a temporary directory, so it can stop, kill and restart it; `goalmotion worker`
and `goalmotion serve` run as real processes (the `goalmotion` fixture) with the stub pipeline
(tests/service/stub_pipeline.py), whose sampler steps sleep GOALMOTION_STUB_STEP_S.

Figures (kill-to-rerun times, outage lengths) are printed: `pytest -s tests/faults`.
"""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import time
import uuid
from pathlib import Path

import pytest
import redis

from tests.service.conftest import (  # noqa: F401 (fixtures)
    STUB,
    room_file,
    scene_cache_dir,
)

STEP_S = "0.05"  # stub sampler step: 50 steps (40 + 10) = ~2.5 s per job


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RedisServer:
    """A redis-server of the test's own: `stop()` (SIGTERM: it writes its AOF and exits, as a
    restart does), `kill()` (SIGKILL), `start()` again on the same port and directory."""

    def __init__(self, root: Path) -> None:
        self.root, self.port = root, free_port()
        self.proc: subprocess.Popen | None = None
        self.url = f"redis://127.0.0.1:{self.port}/0"

    def start(self, timeout: float = 10.0) -> None:
        # the arguments of docker-compose.yml's redis service
        self.proc = subprocess.Popen(
            [
                "redis-server",
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--dir",
                str(self.root),
                "--appendonly",
                "yes",
                "--appendfsync",
                "everysec",
                "--save",
                "",
            ],
            stdout=(self.root / "redis.log").open("a"),
            stderr=subprocess.STDOUT,
        )
        r = redis.Redis(port=self.port)
        deadline = time.monotonic() + timeout
        while True:
            try:
                if r.ping():
                    break
            except redis.exceptions.RedisError:
                pass  # not up yet, or still loading its AOF
            assert time.monotonic() < deadline, (self.root / "redis.log").read_text()
            time.sleep(0.05)
        r.close()

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            self.proc.wait(timeout=15)
        self.proc = None

    def kill(self) -> None:
        self.stop(signal.SIGKILL)


@pytest.fixture
def own_redis(tmp_path):
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")
    server = RedisServer(tmp_path)
    server.start()
    yield server
    server.stop()


def worker_env(url: str, prefix: str, cache: Path, **extra: str) -> dict[str, str]:
    """The environment of a `goalmotion worker` (or `serve`) on `url` with fast leases."""
    return {
        "REDIS_URL": url,
        "GOALMOTION_KEY_PREFIX": prefix,
        "GOALMOTION_QUEUE_NAME": prefix,
        "GOALMOTION_SCENE_CACHE_DIR": str(cache),
        "GOALMOTION_PIPELINE_LOADER": STUB,
        "GOALMOTION_STUB_STEP_S": STEP_S,
        "GOALMOTION_HEARTBEAT_S": "1",
        "GOALMOTION_HEARTBEAT_GRACE_S": "2",
        "GOALMOTION_MAINTENANCE_INTERVAL_S": "1",
        "GOALMOTION_WORKER_TTL_S": "16",
        "GOALMOTION_JOB_RETRIES": "3",
        **extra,
    }


def new_prefix() -> str:
    return f"gmfault-{uuid.uuid4().hex[:8]}"
