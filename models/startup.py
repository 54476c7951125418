"""A process's start-up, paid once: imports and model loading with the cyclic GC left out.

torch and the pipeline's imports create ~200k Python objects (modules, functions, classes) that
live as long as the process. Every full collection walks all of them: during the imports
themselves (three generation-2 collections, ~0.1 s), during later jobs, and once more as the
interpreter exits (0.3 s of a `goalmotion generate` run spent after its last line). `loaded_once`
runs its block with the collector off and then moves what exists into the permanent generation
(`gc.freeze`, made for this: the objects a long-lived process keeps from its start), so later
collections and the exit skip them. Objects created afterwards are collected as usual.
Cyclic garbage left by the imports (~7.5 k objects after torch and the pipeline) is frozen
with the rest and never freed: a full collection first would cost 0.09-0.14 s, about what
freezing saves at the exit (the worker's resident set after 100 jobs: 547.1 MB, 546.9 without).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def loaded_once() -> Iterator[None]:
    """Run a block of start-up imports and loads outside the cyclic GC, then freeze what
    exists. Re-entrant: only the outermost block switches the collector back on."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()
