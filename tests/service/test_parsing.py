"""Uploads are parsed in child processes (`service.parsing`): a parse that kills its process
is a 422 problem for that file, and the next parse runs."""

from __future__ import annotations

import os
from pathlib import Path

import anyio
import pytest

from models.scene.config import SceneConfig
from service.parsing import MeshParser, ParserCrashed


def _pid(paths, config, up_axis, scale) -> int:
    return os.getpid()


def _crash(paths, config, up_axis, scale) -> None:
    os._exit(3)  # as a segfault or the OOM killer would end it


def _parse(parser: MeshParser) -> object:
    return anyio.run(parser.parse, Path("x.glb"), SceneConfig(), "y", 1.0)


def test_each_parse_runs_in_its_own_child_process():
    parser = MeshParser(fn=_pid)
    first, second = _parse(parser), _parse(parser)
    assert os.getpid() not in (first, second) and first != second


def test_a_crashed_parse_is_a_422_for_that_file_and_the_next_one_runs():
    parser = MeshParser(fn=_crash)
    with pytest.raises(ParserCrashed) as e:
        _parse(parser)
    assert e.value.status == 422 and e.value.code == "mesh_parser_crashed"
    parser.fn = _pid
    assert isinstance(_parse(parser), int)
