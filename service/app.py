"""The FastAPI application: `create_app(settings, backend)`.

With no backend given, one is made from the settings: `REDIS_URL` set -> a real Redis (the API
alone; `goalmotion worker` processes do the work), unset -> the embedded mode (fakeredis's
in-process server and a worker thread). The web client's build (clients/web/dist) is served at
/ when present; the API is under /v1.
"""

from __future__ import annotations

import logging
import threading
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from jobs.runtime import get_validator
from service import problems
from service.auth import KeyTable
from service.backend import Backend, backend_for
from service.context import ServiceContext
from service.limits import BodyLimit
from service.problems import Problem
from service.routes import health, jobs, results, samples, scenes, tasks
from service.settings import ServiceSettings, get_service_settings

log = logging.getLogger(__name__)
LOOPBACK = ("127.0.0.1", "localhost", "::1")
OPEN_PATHS = ("/healthz", "/readyz")  # probes need no key

DESCRIPTION = """\
Goal-driven, scene-aware human motion synthesis. Upload a scene mesh (`POST /v1/scenes`),
submit a job with a start and goals (`POST /v1/jobs`), follow it (`GET /v1/jobs/{id}` or the
Server-Sent Events at `/v1/jobs/{id}/events`) and download the motion as JSON, BVH or glTF.
Every error is `application/problem+json` (RFC 9457). Units: meters, seconds, +Y up, 30 fps.
"""

TAGS = [
    {"name": "scenes", "description": "Scene meshes: upload, build status, delete."},
    {"name": "jobs", "description": "Motion jobs: submit, status, cancel, events."},
    {"name": "results", "description": "Motions of succeeded jobs."},
    {"name": "operations", "description": "Health, readiness, Prometheus metrics."},
]


def create_app(settings: ServiceSettings | None = None, backend: Backend | None = None) -> FastAPI:
    settings = settings or get_service_settings()
    backend = backend or backend_for(settings)
    keys = KeyTable.from_settings(settings)  # a bad key file stops the start, not a request
    if keys.enabled:
        log.info(
            "API keys: %d configured; every route but /healthz and /readyz needs one",
            len(keys.by_digest),
        )
    else:
        log.warning(
            "no API keys configured (GOALMOTION_API_KEYS / GOALMOTION_API_KEYS_FILE): whoever "
            "reaches %s:%s can read, run and delete everything%s",
            settings.host,
            settings.port,
            "" if settings.host in LOOPBACK else " - and it is not a loopback address",
        )

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        backend.start(settings)
        ctx = ServiceContext(settings, backend, backend.make_async(), auth=keys)
        app.state.svc = ctx
        if settings.preload_pipeline and backend.mode == "redis":
            threading.Thread(target=_preload, args=(settings,), daemon=True).start()
        try:
            yield
        finally:
            backend.stop()
            await ctx.aredis.aclose()

    app = FastAPI(
        title="goalmotion",
        version="1.0.0",
        description=DESCRIPTION,
        openapi_tags=TAGS,
        lifespan=lifespan,
    )
    problems.install(app)
    app.add_middleware(
        BodyLimit,
        limit=settings.max_request_bytes,
        exempt=(("POST", "/v1/scenes"),),  # streamed to disk under max_upload_bytes
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type", "Idempotency-Key", "Last-Event-ID"],
            expose_headers=["Location", "Retry-After", "Idempotent-Replayed"],
            max_age=600,
        )
    app.include_router(scenes.router)
    app.include_router(samples.router)  # sample scenes + scene mesh.glb (web client)
    app.include_router(jobs.router)
    app.include_router(tasks.router)  # the task table and progress stages (clients)
    app.include_router(results.router)
    app.include_router(health.router)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]

    web = settings.web_dir
    if web.is_dir() and (web / "index.html").exists():
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
    else:

        @app.get("/", include_in_schema=False)
        async def index():
            return JSONResponse(
                {"service": "goalmotion", "api": "/v1", "docs": "/docs", "openapi": "/openapi.json"}
            )

    return app


def _preload(settings: ServiceSettings) -> None:
    try:
        get_validator(settings)
    except Exception:
        log.exception("the job validator failed to load; job submissions fail until it does")


def _openapi(app: FastAPI) -> dict:
    """FastAPI's schema plus the Problem component every 4xx response refers to."""
    if app.openapi_schema:
        return app.openapi_schema
    from fastapi.openapi.utils import get_openapi

    schema = get_openapi(
        title=app.title,
        version=app.version,
        description=app.description,
        routes=app.routes,
        tags=app.openapi_tags,
    )
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    defs = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    for name, sub in defs.pop("$defs", {}).items():
        comps.setdefault(name, sub)
    comps["Problem"] = defs
    # FastAPI's own 422 (HTTPValidationError) is answered as a problem too: say so
    problem = problems.responses(422)[422]
    for ops in schema.get("paths", {}).values():
        for op in ops.values():
            for code, resp in op.get("responses", {}).items():
                if "HTTPValidationError" in str(resp.get("content", {})):
                    op["responses"][code] = dict(problem)
    for name in ("HTTPValidationError", "ValidationError"):
        comps.pop(name, None)
    # API keys: every operation but the probes takes one (when the server has keys configured)
    schema["components"]["securitySchemes"] = {
        "apiKey": {
            "type": "http",
            "scheme": "bearer",
            "description": "An API key (`Authorization: Bearer <key>`); needed when the server "
            "has keys configured, ignored when it runs open.",
        }
    }
    auth = problems.responses(401, 403)
    body_errors = problems.responses(400, 413)
    for path, ops in schema.get("paths", {}).items():
        for method, op in ops.items():
            if path in OPEN_PATHS:
                continue
            op["security"] = [{"apiKey": []}, {}]
            for code, resp in auth.items():
                op["responses"].setdefault(str(code), resp)
            if method == "post":  # a body that cannot be parsed; the body limit
                for code, resp in body_errors.items():
                    op["responses"].setdefault(str(code), resp)
    app.openapi_schema = schema
    return schema
