"""`goalmotion train stage1`'s options are checked before any data is built or trained."""

import pytest
from typer.testing import CliRunner

from cli.app import app


@pytest.mark.parametrize("task", ["sit", "climb"])
def test_a_width_for_a_task_that_trains_at_base_32_only_is_refused(task):
    res = CliRunner().invoke(app, ["train", "stage1", "--task", task, "--base", "16"])
    assert res.exit_code == 2
    assert "base 32 only" in res.output


def test_an_unknown_task_is_refused():
    res = CliRunner().invoke(app, ["train", "stage1", "--task", "dance"])
    assert res.exit_code == 2
    assert "unknown task" in res.output
