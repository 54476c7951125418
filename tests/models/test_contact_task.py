"""The contact task with its committed Stage 1 checkpoint: hands and feet on goals at given
frames, in the pipeline tests' box scene."""

import numpy as np
import pytest

from models.environment import BoxEnvironment
from models.pipeline import Pipeline
from models.request import JobRequest, PipelineError
from models.skeleton import JOINT_INDEX
from tests.data import needs_body

pytestmark = needs_body

TABLE = [[0.1, 0.375, 1.05, 0.45, 0.375, 0.3, 0.0]]  # top at 0.75 m, 0.75-1.35 m ahead


@pytest.fixture(scope="module")
def pipe():
    return Pipeline.load(threads=2)


@pytest.fixture(scope="module")
def env():
    return BoxEnvironment(np.array(TABLE))


def _request(goals: list[dict]) -> JobRequest:
    return JobRequest.model_validate(
        {"task": "contact", "start": {"position": [0.0, 0.0]}, "goals": goals, "seed": 0}
    )


def test_contact_goals_at_intermediate_frames_are_met(pipe, env):
    """The left toe down 35 cm ahead at frame 40, the right hand on the table at frame 90 and
    the left hand beside it at the last frame."""
    goals = [
        {"joint": "left_foot", "position": [0.1, 0.04, 0.35], "frame": 40},
        {"joint": "right_wrist", "position": [0.3, 0.85, 0.8], "frame": 90},
        {"joint": "left_wrist", "position": [-0.1, 0.85, 0.8], "frame": 119},
    ]
    m = pipe.generate(env, _request(goals)).motions[0]
    assert [g["frame"] for g in m["goals"]] == [40, 90, 119]
    pos = np.asarray(m["positions"])
    for g, d in zip(goals, m["metrics"]["dist_to_goal_m"], strict=True):
        at = pos[g["frame"], JOINT_INDEX[g["joint"]]]
        assert np.linalg.norm(at - np.asarray(g["position"])) == pytest.approx(d, abs=1e-3)
        assert d <= 0.10, g
    assert m["metrics"]["max_penetration_m"] <= 0.05
    assert m["metrics"]["grounded"]


def test_every_contact_goal_is_checked_for_reachability(pipe, env):
    inside = {"joint": "right_wrist", "position": [0.1, 0.4, 1.05], "frame": 60}  # in the table
    ok = {"joint": "left_foot", "position": [0.1, 0.04, 0.35], "frame": 40}
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request([ok, inside]))
    assert err.value.code == "inside_obstacle" and err.value.field == "goals[1].position"
