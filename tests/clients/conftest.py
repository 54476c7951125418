"""Client tests against a running service: `goalmotion serve` (embedded mode: in-process Redis
and worker thread) started once per session on a free port, with its own scene cache.

The pipeline is the trained one when its checkpoints are present, else the analytic stand-in
`tests.clients.stub_pipeline` (a real skinnable motion, no learning); GOALMOTION_E2E_PIPELINE
(`real` | `stub`) forces one. The web client is built first (scripts/build_web.sh) when node
is installed.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

STUB = "tests.clients.stub_pipeline:load"
REAL = "models.pipeline:Pipeline.load"
TABLE = "polyhaven_wooden_table_02"


def pipeline_loader() -> str:
    forced = os.environ.get("GOALMOTION_E2E_PIPELINE")
    if forced:
        return {"real": REAL, "stub": STUB}[forced]
    from models.stage1.checkpoint import stage1_path
    from models.stage2.checkpoint import stage2_path

    return REAL if stage2_path().exists() and stage1_path("reach").exists() else STUB


@contextlib.contextmanager
def client_service(goalmotion, tmp_path_factory, settings, name: str, **env: str):
    """`goalmotion serve` for the client tests (the web build made if missing, a scene cache
    of its own, `env` added); yields its URL."""
    if not (settings.scenes_dir / TABLE).exists():
        pytest.skip(f"sample scenes not found in {settings.scenes_dir}")
    if not (ROOT / "clients" / "web" / "dist" / "index.html").exists():
        subprocess.run([str(ROOT / "scripts" / "build_web.sh")], check=True, timeout=600)
    full = {
        "GOALMOTION_PIPELINE_LOADER": pipeline_loader(),
        "GOALMOTION_SCENE_CACHE_DIR": str(tmp_path_factory.mktemp(f"scene-cache-{name}")),
        "GOALMOTION_TORCH_THREADS": "1",
        **env,
    }
    log = tmp_path_factory.mktemp(f"serve-{name}") / "serve.log"
    with goalmotion.serve(env=full, log=log) as url:
        print(f"\n[clients] service at {url}, pipeline {full['GOALMOTION_PIPELINE_LOADER']}")
        yield url


@pytest.fixture(scope="session")
def service_url(goalmotion, tmp_path_factory, settings):
    with client_service(goalmotion, tmp_path_factory, settings, "open") as url:
        yield url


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
