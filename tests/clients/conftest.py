"""Client tests against a running service: `goalmotion serve` (embedded mode: in-process Redis
and worker thread) started once per session on a free port, with its own scene cache.

The pipeline is the trained one when its checkpoints are present, else the analytic stand-in
`tests.clients.stub_pipeline` (a real skinnable motion, no learning); GOALMOTION_E2E_PIPELINE
(`real` | `stub`) forces one. The web client is built first (scripts/build_web.sh) when node
is installed.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

STUB = "tests.clients.stub_pipeline:load"
REAL = "models.pipeline:Pipeline.load"
TABLE = "polyhaven_wooden_table_02"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pipeline_loader() -> str:
    forced = os.environ.get("GOALMOTION_E2E_PIPELINE")
    if forced:
        return {"real": REAL, "stub": STUB}[forced]
    from models.stage1.checkpoint import stage1_path
    from models.stage2.checkpoint import stage2_path

    return REAL if stage2_path().exists() and stage1_path("reach").exists() else STUB


@pytest.fixture(scope="session")
def service_url(tmp_path_factory, settings):
    if not (settings.scenes_dir / TABLE).exists():
        pytest.skip(f"sample scenes not found in {settings.scenes_dir}")
    if not (ROOT / "clients" / "web" / "dist" / "index.html").exists():
        subprocess.run([str(ROOT / "scripts" / "build_web.sh")], check=True, timeout=600)
    port = _free_port()
    log = tmp_path_factory.mktemp("serve") / "serve.log"
    env = {k: v for k, v in os.environ.items() if k not in ("REDIS_URL", "GOALMOTION_REDIS_URL")}
    env |= {
        "GOALMOTION_PIPELINE_LOADER": pipeline_loader(),
        "GOALMOTION_SCENE_CACHE_DIR": str(tmp_path_factory.mktemp("scene-cache")),
        "GOALMOTION_TORCH_THREADS": "1",
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")])),
    }
    exe = Path(sys.executable).with_name("goalmotion")
    with log.open("w") as fh:
        proc = subprocess.Popen([str(exe), "serve", "--port", str(port)], cwd=ROOT, env=env,
                                stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"goalmotion serve exited ({proc.returncode}):\n"
                                   f"{log.read_text()[-3000:]}")  # fmt: skip
            try:
                if httpx.get(f"{url}/healthz", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"goalmotion serve did not start:\n{log.read_text()[-3000:]}")
            time.sleep(0.3)
        print(f"\n[clients] service at {url}, pipeline {env['GOALMOTION_PIPELINE_LOADER']}")
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def client(service_url):
    from goalmotion_client import GoalMotionClient

    with GoalMotionClient(service_url, timeout=60.0) as c:
        yield c


@pytest.fixture(scope="session")
def table_scene(service_url):
    """The wooden-table sample scene, ready."""
    from goalmotion_client import GoalMotionClient

    with GoalMotionClient(service_url, timeout=60.0) as c:
        return c.use_sample_scene(TABLE, timeout=300)
