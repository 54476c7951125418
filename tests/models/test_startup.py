"""Start-up imports and loads run outside the cyclic GC and stay out of its later collections."""

from __future__ import annotations

import gc

import pytest

from jobs import runtime
from models.startup import loaded_once


class _Node:
    def __init__(self) -> None:
        self.me = self  # a reference cycle: only the cyclic collector can free it


@pytest.fixture
def gc_state():
    was = gc.isenabled()
    yield
    gc.unfreeze()
    gc.enable() if was else gc.disable()


def test_what_a_start_up_block_made_is_frozen_and_the_collector_comes_back(gc_state):
    gc.enable()
    gc.unfreeze()
    with loaded_once():
        assert not gc.isenabled()
        kept = [_Node() for _ in range(1000)]
    assert gc.isenabled()
    assert gc.get_freeze_count() >= 1000
    frozen = set(map(id, kept))
    assert not frozen & {id(o) for o in gc.get_objects()}  # no generation holds them now


def test_objects_made_after_the_block_are_collected_as_usual(gc_state):
    gc.enable()
    with loaded_once():
        pass
    gc.collect()
    later = _Node()
    probe = id(later)
    del later
    assert gc.collect() >= 1
    assert probe not in {id(o) for o in gc.get_objects()}


def test_a_disabled_collector_stays_off_and_nested_blocks_leave_it_to_the_outer(gc_state):
    gc.disable()
    with loaded_once():
        pass
    assert not gc.isenabled()
    gc.enable()
    with loaded_once():
        with loaded_once():
            pass
        assert not gc.isenabled()
    assert gc.isenabled()


def test_the_processes_pipeline_is_loaded_inside_a_start_up_block(gc_state, monkeypatch):
    seen = {}

    def loader(threads: int):
        seen["gc_on_while_loading"] = gc.isenabled()
        return object()

    monkeypatch.setattr(runtime, "import_string", lambda path: loader)
    monkeypatch.setattr(runtime, "_loaded_by_path", {})
    gc.enable()
    gc.unfreeze()
    runtime._loaded("tests.fake:load", 1, "pipeline")
    assert seen == {"gc_on_while_loading": False}
    assert gc.isenabled() and gc.get_freeze_count() > 0
