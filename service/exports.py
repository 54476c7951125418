"""Motion downloads (glTF, BVH, npz) are written in child processes, not in the API process.

The writers (`models.gltf.motion_to_glb`, `models.export.motion_to_bvh`,
`models.amass.motion_to_npz`) load the body mesh and scipy's rotations: ~20-35 MB that the API
process would keep for the rest of its life after its first download (glibc keeps the heap
too). Each export runs in a process forked from a forkserver that imported the writers once
(a fork costs milliseconds), and that process exits after the one file; the API keeps only the
bytes it sends. A writer module missing from this build is a 404 problem, found without
importing it; a child that dies is a 500 problem for that download, not a dead API.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import anyio

from jobs.runtime import release_memory
from service.forkserver import ChildProcesses
from service.problems import ProblemError

# format -> (module, function, what the problem calls it)
WRITERS: dict[str, tuple[str, str, str]] = {
    "glb": ("models.gltf", "motion_to_glb", "glTF"),
    "bvh": ("models.export", "motion_to_bvh", "BVH"),
    "npz": ("models.amass", "motion_to_npz", "npz"),
}


def _write(kind: str, motion: bytes, kwargs: dict[str, Any]) -> bytes | str:
    module, name, _ = WRITERS[kind]
    return getattr(importlib.import_module(module), name)(json.loads(motion), **kwargs)


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:  # its package is missing
        return False


class Exporter:
    """`await write(kind, motion_json_bytes, **kwargs)` = the writer's output, each call in its
    own child process (at most `processes` at once; the others wait)."""

    def __init__(self, processes: int = 2) -> None:
        self._children = ChildProcesses(
            processes, [m for m, _, _ in WRITERS.values() if _installed(m)]
        )

    def check(self, kind: str) -> None:
        """404 `writer_unavailable` if this build has no writer for `kind`."""
        module, _, what = WRITERS[kind]
        if not _installed(module):
            raise ProblemError(
                404,
                "writer_unavailable",
                f"{what} export is not available in this build of the service; use motion.json",
            )

    async def write(self, kind: str, motion: bytes, **kwargs: Any) -> bytes | str:
        self.check(kind)
        return await anyio.to_thread.run_sync(self._run, kind, motion, kwargs)

    def _run(self, kind: str, motion: bytes, kwargs: dict[str, Any]) -> bytes | str:
        try:
            return self._children.run(_write, kind, motion, kwargs)
        except BrokenProcessPool:
            raise ProblemError(
                500,
                "export_crashed",
                f"the {WRITERS[kind][2]} writer's process died writing this motion; "
                "motion.json has it",
            ) from None
        finally:
            release_memory()  # the pool's pipes and buffers of the motion sent and the file back
