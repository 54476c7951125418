"""A request's Stage 1 steps: its own where it gives them, else its task's default."""

from __future__ import annotations

import pytest

from models.request import JobRequest
from models.tasks import TASKS

GOAL = {"joint": "right_wrist", "position": [0.5, 1.0, 1.0]}


@pytest.mark.parametrize(
    ("task", "steps"), [("reach", 6), ("sit", 8), ("contact", 15), ("climb", 15)]
)
def test_an_unset_stage1_steps_is_the_tasks_default(task, steps):
    req = JobRequest(task=task, goals=[GOAL])
    assert req.options.stage1_steps is None
    assert req.stage1_steps == TASKS[task].stage1_steps == steps


def test_a_requests_own_stage1_steps_win_and_the_distilled_model_is_opt_in():
    req = JobRequest(task="reach", goals=[GOAL], options={"stage1_steps": 20})
    assert req.stage1_steps == 20
    assert not JobRequest(goals=[GOAL]).options.distilled
    with pytest.raises(ValueError):
        JobRequest(goals=[GOAL], options={"stage1_steps": 1})
