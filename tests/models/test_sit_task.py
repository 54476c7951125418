"""The sit task with its committed Stage 1 checkpoint: the pelvis onto a seat (a box), the
request checks of the task table, and warnings in the metrics when the body ends inside it."""

import numpy as np
import pytest

from models.environment import BoxEnvironment
from models.pipeline import Pipeline
from models.request import JobRequest, PipelineError
from tests.data import needs_body

pytestmark = needs_body

SEAT = [[0.0, 0.225, 1.2, 0.25, 0.225, 0.25, 0.0]]  # a 45 cm high block, 0.95-1.45 m ahead
PELVIS_ON_SEAT = [0.0, 0.56, 1.2]


@pytest.fixture(scope="module")
def pipe():
    p = Pipeline.load(threads=2)
    if "sit" not in p.stage1:
        pytest.skip("no sit checkpoint")
    return p


@pytest.fixture(scope="module")
def env():
    return BoxEnvironment(np.array(SEAT))


def _request(goals, **kw) -> JobRequest:
    body = {"task": "sit", "start": {"position": [0.0, 0.0]}, "goals": goals, "seed": 0}
    return JobRequest.model_validate({**body, **kw})


def test_a_sit_needs_a_pelvis_goal_at_the_last_frame(pipe, env):
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request([{"joint": "left_wrist", "position": [0.2, 0.5, 1.2]}]))
    assert err.value.code == "missing_goals" and "pelvis" in err.value.detail
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request([{"joint": "left_foot", "position": [0.2, 0.05, 0.9]}]))
    assert err.value.code == "invalid_goal" and err.value.field == "goals[0].joint"


def test_a_sit_lowers_the_pelvis_onto_the_seat(pipe, env):
    req = _request([{"joint": "pelvis", "position": PELVIS_ON_SEAT}])
    m = pipe.generate(env, req).motions[0]
    pos = np.asarray(m["positions"])
    assert pos[0, 0, 1] > 0.8  # it starts standing
    d = m["metrics"]["dist_to_goal_m"][0]
    assert d <= 0.15, m["metrics"]
    assert pos[-1, 0, 1] < 0.7  # and ends with the pelvis down at the seat
    # what falls short is said in words, not left for the user to find
    w = m["metrics"]["warnings"]
    assert (m["metrics"]["max_penetration_m"] > 0.04) == any("into the scene" in x for x in w)
    again = pipe.generate(env, req).motions[0]
    assert np.array_equal(np.asarray(again["positions"]), pos)  # deterministic for a seed
