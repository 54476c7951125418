"""/healthz (the process answers), /readyz (Redis reachable and a worker alive): open to
probes; /metrics: needs a key like every other route when keys are configured."""

from __future__ import annotations

import anyio
from fastapi import APIRouter, Depends
from fastapi.responses import Response

from service import problems
from service.auth import caller
from service.context import Ctx
from service.metrics import render_metrics
from service.problems import ProblemError
from service.schemas import Health, Readiness

router = APIRouter(tags=["operations"])


@router.get("/healthz", operation_id="healthz", response_model=Health, summary="Liveness")
async def healthz():
    return {"status": "ok"}


@router.get(
    "/readyz",
    operation_id="readyz",
    response_model=Readiness,
    summary="Readiness",
    responses=problems.responses(503),
)
async def readyz(ctx: Ctx):
    try:
        await ctx.aredis.ping()
    except Exception as e:
        raise ProblemError(
            503, "redis_unavailable", f"Redis does not answer ({e})", headers={"Retry-After": "5"}
        ) from None
    workers = await anyio.to_thread.run_sync(ctx.live_workers)
    if workers < 1:
        raise ProblemError(
            503,
            "no_worker",
            "no worker has sent a heartbeat recently; start one with `goalmotion worker`",
            headers={"Retry-After": "5"},
        )
    return {"status": "ready", "redis": True, "workers": workers, "mode": ctx.mode}


@router.get(
    "/metrics",
    operation_id="metrics",
    dependencies=[Depends(caller)],
    summary="Prometheus metrics",
    response_class=Response,
    responses={
        200: {
            "description": "Prometheus text exposition format.",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        }
    },
)
async def metrics(ctx: Ctx):
    body, ctype = await render_metrics(ctx)
    return Response(body, media_type=ctype)
