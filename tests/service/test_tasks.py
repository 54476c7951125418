"""GET /v1/tasks serves the task table and the stage spans the progress fractions come from."""

from __future__ import annotations

from fastapi.testclient import TestClient

from jobs.records import STAGE_SPAN, fraction
from models.tasks import TASKS
from service.app import create_app
from service.backend import EmbeddedBackend
from service.schemas import TaskCatalog
from service.settings import ServiceSettings


def test_tasks_are_the_task_table_and_the_stage_spans():
    app = create_app(ServiceSettings(redis_url=None), EmbeddedBackend(workers=0))
    with TestClient(app) as client:
        r = client.get("/v1/tasks")
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    body = r.json()
    assert TaskCatalog.model_validate(body).model_dump(mode="json") == body
    ready = {t["name"] for t in body["tasks"] if t.pop("available")}
    assert body["tasks"] == [t.as_dict() for t in TASKS.values()]
    assert ready == {"reach", "contact", "climb", "sit"}  # the committed Stage 1 checkpoints
    assert body["stage_spans"] == {k: list(v) for k, v in STAGE_SPAN.items()}
    for stage, (lo, hi) in STAGE_SPAN.items():  # what a progress event's fraction says
        assert fraction(stage, 0, 10) == lo and fraction(stage, 10, 10) == hi


def test_a_task_is_available_where_its_checkpoint_is(tmp_path, monkeypatch):
    from models.settings import get_settings

    (tmp_path / "stage1_sit.pt").write_bytes(b"")
    monkeypatch.setenv("GOALMOTION_CHECKPOINT_DIR", str(tmp_path))
    get_settings.cache_clear()
    try:
        app = create_app(ServiceSettings(redis_url=None), EmbeddedBackend(workers=0))
        with TestClient(app) as client:
            tasks = client.get("/v1/tasks").json()["tasks"]
    finally:
        get_settings.cache_clear()
    assert {t["name"]: t["available"] for t in tasks} == {
        "reach": False,
        "climb": False,
        "contact": False,
        "sit": True,
    }
