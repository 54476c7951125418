"""The API's one forkserver, shared by the children that parse uploads (`service.parsing`) and
write downloads (`service.exports`): multiprocessing keeps one forkserver per process, and its
preload list is the last one set before it starts, so every user adds its modules here."""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import ForkServerContext

_PRELOAD: set[str] = set()


def forkserver(preload: list[str]) -> ForkServerContext:
    """The forkserver context, with `preload` added to the modules it imports when it starts
    (on the first child)."""
    _PRELOAD.update(preload)
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(sorted(_PRELOAD))
    return ctx
