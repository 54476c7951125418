"""Uploaded meshes are parsed in child processes, not in the API process.

`models.scene.ingest` (trimesh and what it imports: ~30 MB, NetworkX among it) reads files a
client sent: a parse of a large or malformed file can need far more memory than the API
holds otherwise, or crash inside a C extension. Each parse runs in a process forked from a
forkserver that has imported the parser once (a fork costs milliseconds), and that process
exits after the one file: what the parse allocated goes with it, and a crash there is a 422 for
that upload (`mesh_parser_crashed`), not a dead API. The API keeps
only the parsed arrays it gets back (the canonical mesh it stages for the workers).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import anyio

from models.scene.config import SceneConfig
from models.scene.errors import SceneError
from service.forkserver import ChildProcesses

PARSER_MODULE = "models.scene.ingest"


class ParserCrashed(SceneError):
    code = "mesh_parser_crashed"


def _ingest(paths: Path | list[Path], config: SceneConfig, up_axis: str, scale: float) -> Any:
    from models.scene.ingest import ingest

    return ingest(paths, config, up_axis, scale)


class MeshParser:
    """`await parse(...)` = `models.scene.ingest.ingest(...)`, each call in its own child
    process (at most `processes` at once; the others wait). `fn` replaces the parse (tests)."""

    def __init__(self, processes: int = 2, fn: Callable[..., Any] = _ingest) -> None:
        self.fn = fn
        self._children = ChildProcesses(processes, [PARSER_MODULE])

    async def parse(
        self, paths: Path | list[Path], config: SceneConfig, up_axis: str, scale: float
    ) -> Any:
        return await anyio.to_thread.run_sync(self._run, paths, config, up_axis, scale)

    def _run(self, *args: Any) -> Any:
        try:
            return self._children.run(self.fn, *args)
        except BrokenProcessPool:
            raise ParserCrashed(
                "the mesh parser stopped on this file (it crashed or ran out of memory); "
                "export the scene again (glb, obj or ply) and upload that"
            ) from None
