"""`goalmotion serve` and `goalmotion worker`.

serve: with no REDIS_URL, the embedded mode (fakeredis's in-process server, the API and a
worker thread in one process: nothing to install); with REDIS_URL, the API alone.
worker: an RQ worker process on REDIS_URL that loads the pipeline once and runs jobs.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from typing import TypeVar

import typer

from jobs.settings import JobSettings
from service.settings import ServiceSettings

S = TypeVar("S", bound=JobSettings)


def _settings(cls: type[S], **overrides) -> S:
    s = cls()
    updates = {k: v for k, v in overrides.items() if v is not None}
    return s.model_copy(update=updates) if updates else s


def serve(
    host: str = typer.Option(
        None, "--host", help="Bind address (default GOALMOTION_HOST or 127.0.0.1)."
    ),
    port: int = typer.Option(None, "--port", help="Port (default GOALMOTION_PORT or 8000)."),
    workers: int = typer.Option(
        1, "--embedded-workers", min=0, help="Worker threads in the embedded mode (no REDIS_URL)."
    ),
    log_level: str = typer.Option("info", "--log-level", help="uvicorn log level."),
) -> None:
    """Run the HTTP service (API under /v1, web client at / when built)."""
    import uvicorn

    from service.app import create_app
    from service.backend import backend_for

    settings = _settings(ServiceSettings, host=host, port=port)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    mode = (
        f"Redis at {settings.redis_url}"
        if settings.redis_url
        else f"embedded (in-process Redis, {workers} worker thread(s); "
        "set REDIS_URL for real Redis)"
    )
    print(
        f"goalmotion: serving on http://{settings.host}:{settings.port} - {mode}", file=sys.stderr
    )
    app = create_app(settings, backend_for(settings, workers=workers))
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level=log_level,
        timeout_graceful_shutdown=3,
    )


def worker(
    name: str = typer.Option(None, "--name", help="Worker name (default: host.pid)."),
    burst: bool = typer.Option(False, "--burst", help="Quit when the queues are empty."),
    max_jobs: int = typer.Option(None, "--max-jobs", help="Quit after this many jobs."),
    torch_threads: int = typer.Option(
        None, "--torch-threads", help="torch threads (default GOALMOTION_TORCH_THREADS=1)."
    ),
    log_level: str = typer.Option("INFO", "--log-level", help="Log level."),
) -> None:
    """Run an RQ worker on REDIS_URL: scene builds first, then motion jobs."""
    import redis

    from jobs.runtime import get_pipeline
    from worker import jobs
    from worker.worker import work_until_stopped

    settings = _settings(JobSettings, torch_threads=torch_threads)  # the worker's settings
    if not settings.redis_url:
        print(
            "goalmotion worker: set REDIS_URL (e.g. redis://127.0.0.1:6379/0); without it "
            "`goalmotion serve` runs its own worker thread",
            file=sys.stderr,
        )
        raise typer.Exit(2)
    logging.basicConfig(level=log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    if settings.worker_nice:
        os.nice(settings.worker_nice)  # sampling is batch work; the API answers people
    import torch

    torch.set_num_threads(settings.torch_threads)
    with contextlib.suppress(RuntimeError):  # only settable before torch's first parallel op
        torch.set_num_interop_threads(settings.torch_threads)
    jobs.configure(settings)
    if settings.preload_pipeline:
        get_pipeline(settings)
    url = settings.redis_url
    work_until_stopped(
        settings,
        lambda: redis.Redis.from_url(url),
        name or f"{os.uname().nodename}.{os.getpid()}",
        burst=burst,
        max_jobs=max_jobs,
        logging_level=log_level.upper(),
    )


def main() -> None:
    """`python -m cli.serve serve|worker`: the same commands without the rest of the CLI's
    imports (what tests and process managers that start many workers use)."""
    app = typer.Typer(no_args_is_help=True, add_completion=False)
    app.command("serve")(serve)
    app.command("worker")(worker)
    app()


if __name__ == "__main__":
    main()
