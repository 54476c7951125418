"""Ending a one-shot command's process without the interpreter's teardown.

Once `goalmotion generate` has written its files and printed its summary, what is left of its
process is Python's finalization: every module's objects freed and torch's Python-registered
kernels (its meta registrations and decompositions) taken out of the dispatcher one by one,
0.2-0.3 s of the command's ~3 s on a 2-vCPU VM (`perf` over that phase: the dispatcher's table
updates, `malloc_consolidate`, object deallocation; docs/performance.md). None of it is work
for the user: the files are closed and the OS frees the memory.

A command that has finished its work calls `request()`; the script's entry point
(`cli.app.main`) then flushes the standard streams and logging and leaves with `os._exit`
when the command succeeded. Only the entry point does this: the same command run in-process
(Typer's test runner, a test calling `app`) returns as usual.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from typing import NoReturn

_requested = False


def request() -> None:
    """Let the entry point skip the interpreter's teardown if this command succeeds."""
    global _requested
    _requested = True


def requested() -> bool:
    return _requested


def leave(code: int) -> NoReturn:
    """Flush what is buffered, then end the process with `code` at once."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing left to say
            stream.flush()
    os._exit(code)
