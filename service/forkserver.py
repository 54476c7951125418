"""The API's child processes, shared by the uploads' parser (`service.parsing`) and the
downloads' writers (`service.exports`): each call runs in its own process forked from one
forkserver (multiprocessing keeps one per process, and its preload list is the last one set
before it starts, so every user adds its modules here), and that process exits after the call:
what it allocated leaves with it."""

from __future__ import annotations

import multiprocessing
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

_PRELOAD: set[str] = set()


class ChildProcesses:
    """`run(fn, *args)` = `fn(*args)` in a fresh child forked from the forkserver, at most
    `processes` at once (the others wait); a child that dies raises `BrokenProcessPool`.
    `preload`: modules the forkserver imports when it starts (on the first child)."""

    def __init__(self, processes: int, preload: list[str]) -> None:
        _PRELOAD.update(preload)
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(sorted(_PRELOAD))
        self._slots = threading.BoundedSemaphore(processes)

    def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        with self._slots, ProcessPoolExecutor(1, mp_context=self._ctx) as pool:
            return pool.submit(fn, *args).result()
