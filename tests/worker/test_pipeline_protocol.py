"""The pipeline the worker and the API call (`jobs.runtime.MotionPipeline`): the real one and
both test stubs implement it."""

from __future__ import annotations

import inspect

import pytest

from jobs.runtime import MotionPipeline
from tests.data import needs_body

pytestmark = needs_body


def test_the_stubs_are_motion_pipelines():
    from tests.clients import stub_pipeline as clients_stub
    from tests.service import stub_pipeline as service_stub

    for pipe in (service_stub.load(), clients_stub.load()):
        assert isinstance(pipe, MotionPipeline), type(pipe)
        assert "reach" in pipe.tasks and isinstance(dict(pipe.versions), dict)


def test_the_real_pipeline_is_a_motion_pipeline():
    from models.pipeline import Pipeline
    from tests.service.test_e2e_real import real_pipeline_available

    params = inspect.signature(Pipeline.generate).parameters
    assert list(params)[:5] == ["self", "scene", "req", "progress", "cancel"]
    assert isinstance(inspect.getattr_static(Pipeline, "tasks"), property)
    if not real_pipeline_available():
        pytest.skip("trained checkpoints not in models/checkpoints")
    pipe = Pipeline.load(threads=1)
    assert isinstance(pipe, MotionPipeline) and "reach" in pipe.tasks and pipe.versions
