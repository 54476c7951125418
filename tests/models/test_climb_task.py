"""The climb task: the start pose solved from the frame-0 holds, the request checks of the task
table, and the committed checkpoint putting all four limbs on their holds at both ends, on a
small generated climbing structure."""

import math

import numpy as np
import pytest
import torch

from models.body import load_body
from models.climb_start import align_yaw, load_climb_poses, solve_climb_start
from models.environment import BoxEnvironment
from models.kinematics import fk
from models.pipeline import Pipeline
from models.request import JobRequest, PipelineError
from models.rotations import sixd_to_matrix, yaw_matrix
from models.settings import get_settings
from models.skeleton import JOINT_INDEX, LIMB_IDS
from tests.data import needs_body

# a ladder-like structure: four rungs (boxes) in front of the body; floor y = 0
RUNGS = [[0.0, y, 0.35, 0.4, 0.02, 0.05, 0.0] for y in (0.33, 0.63, 1.45, 1.75)]
START = {
    "left_foot": [0.12, 0.40, 0.33],
    "right_foot": [-0.12, 0.40, 0.33],
    "left_wrist": [0.20, 1.52, 0.30],
    "right_wrist": [-0.20, 1.52, 0.30],
}
END = {
    "left_foot": [0.12, 0.70, 0.33],
    "right_foot": [-0.12, 0.70, 0.33],
    "left_wrist": [0.20, 1.82, 0.30],
    "right_wrist": [-0.20, 1.82, 0.30],
}


def _goals(start=START, end=END, frames=120) -> list[dict]:
    return [{"joint": j, "position": p, "frame": 0} for j, p in start.items()] + [
        {"joint": j, "position": p, "frame": frames - 1} for j, p in end.items()
    ]


def _request(goals, **kw) -> JobRequest:
    return JobRequest.model_validate({"task": "climb", "goals": goals, "seed": 0, **kw})


def test_align_yaw_recovers_a_yaw_and_a_translation():
    pts = torch.tensor([[[0.2, 1.5, 0.3], [-0.2, 1.4, 0.3], [0.1, 0.3, 0.2], [-0.1, 0.4, 0.25]]])
    r = yaw_matrix(torch.tensor(0.7))
    goals = (pts[0] @ r.T) + torch.tensor([1.0, 0.2, -2.0])
    yaw, t = align_yaw(pts, goals)
    assert float(yaw[0]) == pytest.approx(0.7, abs=1e-5)
    assert t[0].tolist() == pytest.approx([1.0, 0.2, -2.0], abs=1e-5)


@needs_body
def test_the_start_solve_puts_a_captured_holding_pose_back_on_its_holds():
    """Holds made from a library pose, turned and moved: the solve finds a pose on them."""
    body = load_body(get_settings().body_dir)
    lib = load_climb_poses()
    off = torch.as_tensor(body.offsets_for_height(1.70)).float()
    pos, _ = fk(sixd_to_matrix(lib[40:41]), torch.zeros(1, 3), off)
    holds = pos[0, list(LIMB_IDS)] @ yaw_matrix(torch.tensor(2.0)).T + torch.tensor([3, 1.0, 1])
    res = solve_climb_start(lib, off, holds.numpy())
    assert res.miss_m.max() < 0.01
    p, _ = fk(sixd_to_matrix(res.rot6d)[None], res.root[None], off)
    assert (p[0, list(LIMB_IDS)] - holds).norm(dim=-1).max() < 0.01
    assert math.cos(res.yaw - 2.0) > 0.5  # faces the way the holds do


@pytest.fixture(scope="module")
def pipe():
    p = Pipeline.load(threads=2)
    if "climb" not in p.stage1:
        pytest.skip("no climb checkpoint")
    return p


@pytest.fixture(scope="module")
def env():
    return BoxEnvironment(np.array(RUNGS))


@needs_body
def test_a_climb_needs_all_eight_goals_and_names_the_missing(pipe, env):
    goals = _goals()
    del goals[5], goals[2]  # right_foot@119, left_wrist@0
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request(goals))
    assert err.value.code == "missing_goals"
    assert "left_wrist@0" in err.value.detail and "right_foot@119" in err.value.detail
    assert "left_foot@0" not in err.value.detail


@needs_body
@pytest.mark.parametrize(
    ("change", "code", "field"),
    [
        ({"frame": 60}, "invalid_goal", "goals[0].frame"),
        ({"joint": "pelvis"}, "invalid_goal", "goals[0].joint"),
        ({"position": [0.0, 1.0, 0.35]}, "inside_obstacle", "goals[0].position"),
    ],
)
def test_climb_goals_are_checked_against_the_task_table(pipe, env, change, code, field):
    goals = _goals()
    goals[0] = {**goals[0], **change}
    if change.get("position"):  # a rung there, deep inside it
        env = BoxEnvironment(np.array([*RUNGS, [0.0, 1.0, 0.35, 0.3, 0.2, 0.2, 0.0]]))
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request(goals))
    assert (err.value.code, err.value.field) == (code, field)


@needs_body
def test_a_climb_refuses_a_start_and_holds_no_body_can_span(pipe, env):
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request(_goals(), start={"position": [0.0, 0.0]}))
    assert err.value.field == "start"
    far = {**END, "left_wrist": [1.6, 1.82, 0.30]}
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, _request(_goals(end=far)))
    assert err.value.code == "unreachable" and "last-frame" in err.value.detail


@needs_body
def test_every_task_but_climb_needs_a_start(pipe, env):
    req = JobRequest.model_validate(
        {"task": "reach", "goals": [{"joint": "right_wrist", "position": [0.0, 1.2, 0.6]}]}
    )
    with pytest.raises(PipelineError) as err:
        pipe.validate(env, req)
    assert (err.value.code, err.value.field) == ("invalid_start", "start")


@needs_body
def test_a_climb_puts_both_hands_and_feet_on_their_holds_at_both_ends(pipe, env):
    req = _request(_goals())
    m = pipe.generate(env, req).motions[0]
    d = m["metrics"]["dist_to_goal_m"]
    assert len(d) == 8 and max(d) <= 0.20, d  # the paper's success: all eight within 20 cm
    assert np.mean(d) <= 0.10, d
    pos = np.asarray(m["positions"])
    assert pos[0, JOINT_INDEX["left_wrist"]] == pytest.approx(START["left_wrist"], abs=0.05)
    again = pipe.generate(env, req).motions[0]
    assert np.array_equal(np.asarray(again["positions"]), pos)  # deterministic for a seed


def test_the_hold_term_keeps_a_hand_and_a_foot_on_the_scene_but_not_in_it():
    from models.environment import Frame
    from models.request import GuidanceConfig
    from models.stage1.guidance import Objective

    wall = [0.0, 1.0, -0.2, 1.0, 1.0, 0.2, 0.0]  # z -0.4 .. 0, behind the rungs
    env = BoxEnvironment(np.array([*RUNGS, wall]))  # rungs at y 0.33 .. 1.75, front z = 0.30
    obj = Objective(
        GuidanceConfig(),
        env,
        Frame((0.0, 0.0, 0.0), 0.0),
        None,
        torch.zeros(10),
        None,
        [],
        hold_hands=(0, 1),
        hold_feet=(2, 3),
    )

    def frames(limbs) -> torch.Tensor:
        f = torch.zeros(1, 4, 4, 9)
        f[..., :3] = torch.tensor(limbs, dtype=torch.float32)
        return f

    on = [[0.2, 1.80, 0.30], [-0.2, 1.5, 0.9], [0.1, 0.69, 0.30], [-0.1, 0.5, 0.9]]
    assert float(obj.losses(frames(on))["hold"][0]) == 0.0  # a hand and a foot on rungs
    off = [[0.2, 1.8, 0.9], [-0.2, 1.5, 0.9], [0.1, 0.69, 0.30], [-0.1, 0.5, 0.9]]
    assert float(obj.losses(frames(off))["hold"][0]) > 0.0  # both hands 0.5 m away: pulled in
    inside = [*on[:3], [-0.1, 0.5, -0.1]]  # a foot 10 cm into the wall
    assert float(obj.losses(frames(inside))["hold"][0]) > 0.0
    plain = Objective(
        GuidanceConfig(), env, Frame((0.0, 0.0, 0.0), 0.0), None, torch.zeros(10), None, []
    )
    assert float(plain.losses(frames(off))["hold"][0]) == 0.0  # other tasks: no hold term
