"""openapi.yaml equals the app's schema; every error is documented and answered as
problem+json, FastAPI's and Starlette's own errors included."""

from __future__ import annotations

import yaml
from fastapi.testclient import TestClient

from models.settings import PROJECT_ROOT
from service.app import create_app
from service.backend import EmbeddedBackend
from service.openapi import schema
from service.settings import ServiceSettings

PROBLEM = "application/problem+json"


def test_openapi_yaml_is_the_apps_schema():
    published = yaml.safe_load((PROJECT_ROOT / "openapi.yaml").read_text())
    assert published == schema(), "openapi.yaml is stale: run .venv/bin/python -m service.openapi"


def test_every_error_response_is_a_documented_problem():
    spec = schema()
    assert "Problem" in spec["components"]["schemas"]
    assert "HTTPValidationError" not in spec["components"]["schemas"]
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            codes = op["responses"]
            for code, resp in codes.items():
                if code[0] in "45":
                    assert list(resp["content"]) == [PROBLEM], (method, path, code)
                    assert resp["content"][PROBLEM]["schema"]["$ref"].endswith("/Problem")
            if path.startswith("/v1/jobs/{job_id}"):
                assert {"404", "410"} <= set(codes), (method, path)
    post = spec["paths"]["/v1/jobs"]["post"]
    assert {"409", "422", "503"} <= set(post["responses"])
    link = post["responses"]["202"]["links"]["GetJob"]
    assert link["operationId"] == "get_job"
    assert link["parameters"] == {"job_id": "$response.body#/id"}
    assert {"413", "415", "422"} <= set(spec["paths"]["/v1/scenes"]["post"]["responses"])
    events = spec["paths"]["/v1/jobs/{job_id}/events"]["get"]["responses"]["200"]
    assert "text/event-stream" in events["content"]


def test_framework_errors_are_problems():
    app = create_app(ServiceSettings(redis_url=None), EmbeddedBackend(workers=0))
    with TestClient(app) as client:
        r = client.get("/v1/nothing-here")
        assert r.status_code == 404 and r.headers["content-type"] == PROBLEM
        assert r.json()["code"] == "not_found" and "/v1" in r.json()["detail"]
        r = client.delete("/v1/jobs")
        assert r.status_code == 405 and r.headers["content-type"] == PROBLEM
        assert r.json()["code"] == "method_not_allowed"
        r = client.post("/v1/jobs", json={"task": "reach"})
        assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
        body = r.json()
        assert body["code"] == "validation_error" and body["title"] == "Unprocessable Content"
        assert {tuple(e["loc"]) for e in body["errors"]} == {("body", "goals")}
        assert "goals: Field required" in body["detail"]
        assert client.get("/healthz").json() == {"status": "ok"}
        assert client.get("/openapi.json").json()["paths"].keys() == schema()["paths"].keys()
