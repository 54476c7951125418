"""docker-compose.yml and the Dockerfile: `docker compose config` when the docker CLI and its
compose plugin are present; the layout the README relies on, always."""

from __future__ import annotations

import shutil
import subprocess

import pytest
import yaml

from models.settings import PROJECT_ROOT

COMPOSE = PROJECT_ROOT / "docker-compose.yml"


def _has_compose() -> bool:
    if shutil.which("docker") is None:
        return False
    r = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30)
    return r.returncode == 0


@pytest.mark.skipif(not _has_compose(), reason="docker CLI with the compose plugin not found")
def test_docker_compose_config():
    r = subprocess.run(
        ["docker", "compose", "-f", str(COMPOSE), "config", "--format", "json"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=PROJECT_ROOT,
    )
    assert r.returncode == 0, r.stderr
    import json

    services = json.loads(r.stdout)["services"]
    assert {"redis", "api", "worker"} <= set(services)


def test_compose_layout():
    spec = yaml.safe_load(COMPOSE.read_text())
    services = spec["services"]
    redis_cmd = services["redis"]["command"]
    assert "--appendonly" in redis_cmd and redis_cmd[redis_cmd.index("--appendonly") + 1] == "yes"
    for name in ("api", "worker"):
        svc = services[name]
        assert svc["environment"]["REDIS_URL"] == "redis://redis:6379/0"
        assert any(v.startswith("scene-cache:") for v in svc["volumes"])
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy"
        assert "ports" not in svc or name == "api"
    assert services["api"]["command"][:2] == ["goalmotion", "serve"]
    assert services["worker"]["command"] == ["goalmotion", "worker"]
    assert {"redis-data", "scene-cache"} <= set(spec["volumes"])
    dockerfile = (PROJECT_ROOT / "Dockerfile").read_text()
    assert "pip install -e ." in dockerfile and 'CMD ["goalmotion", "serve"]' in dockerfile
