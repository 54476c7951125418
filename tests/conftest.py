"""Shared fixtures. Tests that read ../shared/data skip when it is absent. `goalmotion` starts
the service's processes (`goalmotion serve`, `goalmotion worker`) for the tests that drive a
real one."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from models.settings import PROJECT_ROOT, get_settings


@pytest.fixture(scope="session")
def settings():
    return get_settings()


@pytest.fixture(scope="session")
def mocap_dir(settings):
    path = settings.mocap_dir
    if not (path / "cmu-index.csv").exists():
        pytest.skip(f"CMU data not found at {path}")
    return path


@pytest.fixture(scope="session")
def take_index(mocap_dir):
    from models.data.index import read_index

    return read_index(mocap_dir / "cmu-index.csv")


@pytest.fixture(scope="session")
def dataset(mocap_dir, settings):
    from models.data.build import build

    return build(mocap_dir, settings.cache_dir)


# ------------------------------------------------------------------ goalmotion processes
class GoalmotionProcesses:
    """`goalmotion serve` / `goalmotion worker` as subprocesses of the test session (the light
    `python -m cli.serve` entry point), each logging to a file; `serve` picks a free port and
    waits until the service answers. Whatever is still running at the end is stopped."""

    COMMAND = (sys.executable, "-m", "cli.serve")

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.procs: list[subprocess.Popen] = []

    def start(
        self, command: str, *args: str, env: dict[str, str] | None = None, log: Path | None = None
    ) -> subprocess.Popen:
        """Start `goalmotion <command> <args>` with the test environment minus REDIS_URL (the
        embedded mode) plus `env`; stdout and stderr are appended to `log`."""
        full = {
            k: v for k, v in os.environ.items() if k not in ("REDIS_URL", "GOALMOTION_REDIS_URL")
        }
        full["PYTHONPATH"] = os.pathsep.join(
            filter(None, [str(PROJECT_ROOT), full.get("PYTHONPATH")])
        )
        full |= env or {}
        log = log or self.logs / f"{command}.log"
        with log.open("a") as fh:
            proc = subprocess.Popen(
                [*self.COMMAND, command, *args],
                cwd=PROJECT_ROOT,
                env=full,
                stdout=fh,
                stderr=subprocess.STDOUT,
            )
        proc.log = log  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    @contextlib.contextmanager
    def serve(
        self,
        *args: str,
        env: dict[str, str] | None = None,
        ready: str = "/healthz",
        log: Path | None = None,
        timeout: float = 90.0,
    ) -> Iterator[str]:
        """`goalmotion serve` on a free port; yields its URL once `ready` answers 200, stops it
        on exit."""
        import httpx

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        proc = self.start("serve", "--port", str(port), *args, env=env, log=log)
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + timeout
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(
                        f"goalmotion serve exited ({proc.returncode}):\n"
                        f"{proc.log.read_text()[-3000:]}"
                    )
                try:
                    if httpx.get(url + ready, timeout=1.0).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f"goalmotion serve did not start in {timeout:.0f} s:\n"
                        f"{proc.log.read_text()[-3000:]}"
                    )
                time.sleep(0.2)
            yield url
        finally:
            self.stop(proc)

    def stop(self, proc: subprocess.Popen, timeout: float = 15.0) -> None:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="session")
def goalmotion(tmp_path_factory) -> Iterator[GoalmotionProcesses]:
    """Start `goalmotion serve` / `worker` processes: `goalmotion.serve(...)` (a context
    manager yielding the URL) and `goalmotion.start("worker", ...)`."""
    procs = GoalmotionProcesses(tmp_path_factory.mktemp("goalmotion"))
    yield procs
    for p in procs.procs:
        procs.stop(p)
