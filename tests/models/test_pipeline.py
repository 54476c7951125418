"""The two-stage pipeline with the committed checkpoints, in a small box scene."""

import json

import numpy as np
import pytest
import torch

from bench.metrics import mean_jerk
from models.bvh import read_bvh
from models.environment import BoxEnvironment
from models.export import motion_to_bvh
from models.kinematics import fk
from models.metrics import mean_acceleration
from models.pipeline import Pipeline
from models.request import JobCanceled, JobRequest, PipelineError
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX, PARENTS
from models.stage2.collision import BodyCollision
from models.tasks import TASKS
from tests.data import needs_body

pytestmark = needs_body

# a table in front of the start (top at 0.75 m), a wall to the left
TABLE = [[0.1, 0.375, 1.05, 0.45, 0.375, 0.3, 0.0]]
WALL = [[-0.9, 1.2, 0.6, 0.05, 1.2, 1.5, 0.0]]
GOAL = [0.25, 0.85, 0.8]  # 10 cm above the table, near its front edge


@pytest.fixture(scope="module")
def pipe():
    return Pipeline.load(threads=2)


@pytest.fixture(scope="module")
def env():
    return BoxEnvironment(np.array(TABLE + WALL))


def request(**kw) -> JobRequest:
    body = {
        "task": "reach",
        "start": {"position": [0.0, 0.0], "facing_deg": 0.0},
        "goals": [{"joint": "right_wrist", "position": GOAL}],
        "seed": 0,
    }
    body.update(kw)
    return JobRequest(**body)


@pytest.fixture(scope="module")
def result(pipe, env):
    events = []
    res = pipe.generate(env, request(), progress=events.append)
    return res, events


def test_the_motion_json_has_the_design_shape(result):
    res, _ = result
    m = res.motions[0]
    json.dumps(m)  # serializable
    f = m["frames"]
    assert f == 120 and m["fps"] == 30 and len(m["joint_names"]) == 22
    assert np.asarray(m["positions"]).shape == (f, 22, 3)
    assert np.asarray(m["rotations_6d"]).shape == (f, 22, 6)
    assert np.asarray(m["root_translation"]).shape == (f, 3)
    assert set(m["key_joints"]) == {"pelvis", "right_wrist"}
    assert set(m["metrics"]) >= {
        "dist_to_goal_m",
        "max_penetration_m",
        "collision_frame_ratio",
        "foot_skating_ratio",
        "seconds",
    }
    assert set(res.seconds) == {"stage1", "stage2", "metrics", "total"}
    assert m["model_versions"]["stage1"]["reach"].startswith("stage1_reach")


def test_the_goal_is_reached_without_collision(pipe, env, result):
    """The defaults (Stage 1 at the reach task's 6 steps, and the faster code behind them: LBS
    as one GEMM, the culled metrics) reach the goal, out of the table, feet on the floor, on
    four seeds. In this scene 3 of 32 seeds left a limb more than 4 cm in the table at 6 steps
    and 2 of 32 at 8, each a different seed on another CPU's rounding, so one seed may miss
    the depth; the goal and the floor hold on all."""
    motions = [result[0].motions[0]]
    motions += [pipe.generate(env, request(seed=s)).motions[0] for s in (1, 2, 3)]
    for m in motions:
        assert m["metrics"]["dist_to_goal_m"][0] <= 0.10
        assert m["metrics"]["grounded"]
    assert sum(m["metrics"]["max_penetration_m"] > 0.04 for m in motions) <= 1
    assert np.median([m["metrics"]["max_penetration_m"] for m in motions]) <= 0.02
    m = motions[0]
    wrist = np.asarray(m["positions"])[-1, JOINT_INDEX["right_wrist"]]
    assert np.linalg.norm(wrist - GOAL) == pytest.approx(
        m["metrics"]["dist_to_goal_m"][0], abs=1e-3
    )


def test_the_distilled_stage1_serves_its_8_steps_and_reaches_the_goal(pipe, env):
    """`stage1_steps=8` with `distilled` runs the reach model distilled to 8 DDIM steps
    (models/stage1/distill.py): it reaches the goal in the test scene, out of the table, feet
    on the floor; without `distilled` the full model runs at those steps (the reach default),
    and the student refuses other grids."""
    m = pipe.generate(env, request(options={"stage1_steps": 8, "distilled": True})).motions[0]
    assert m["model_versions"]["stage1"]["reach"].startswith("stage1_reach_ddim8.pt@")
    assert m["metrics"]["dist_to_goal_m"][0] <= 0.10
    assert m["metrics"]["max_penetration_m"] <= 0.04
    assert m["metrics"]["grounded"]
    full = request(options={"stage1_steps": 8})
    assert (
        pipe.generate(env, full)
        .motions[0]["model_versions"]["stage1"]["reach"]
        .startswith("stage1_reach.pt@")
    )
    student = pipe.stage1.for_steps("reach", 8, "ddim", distilled=True)
    assert pipe.stage1.for_steps("reach", 8, "ddim") is pipe.stage1["reach"]
    assert student.model.config.sampling_steps == 8
    assert pipe.stage1.for_steps("reach", 8, "ddpm", distilled=True) is pipe.stage1["reach"]
    with pytest.raises(ValueError, match="distilled for DDIM-8"):
        student.sample(None, 120, steps=15)


def _wrist_error(m: dict) -> np.ndarray:
    pos = np.asarray(m["positions"])
    return np.linalg.norm(
        pos[:, JOINT_INDEX["right_wrist"]] - np.asarray(m["key_joints"]["right_wrist"]), axis=-1
    )


def test_fk_of_the_output_follows_the_stage1_key_joints(result):
    m = result[0].motions[0]
    pos = np.asarray(m["positions"])
    off = pos[:, 0] - np.asarray(m["key_joints"]["pelvis"])
    assert np.abs(off[:, 1]).max() < 1e-3  # imputed into the root channels: the height exactly
    # horizontally too, but where the final collision push stepped the body back
    horiz = np.linalg.norm(off[:, [0, 2]], axis=-1)
    assert horiz[0] < 1e-3 and horiz.mean() < 0.01 and horiz.max() < 0.05
    wrist = _wrist_error(m)
    # the projection's tracking; its worst frame is where the final push keeps the arm out
    # of the table (seeds 0-3 on one thread: 1.5-3.3 cm at DDIM-15, 2.1-3.7 cm at DDIM-8)
    assert wrist.mean() < 0.01 and wrist.max() < 0.04


def test_the_key_joint_projection_is_what_makes_stage2_track(pipe, env):
    # (the smoothing's IK also puts the wrist back: off, to see the projection alone)
    opts = {"projection": False, "body_collision": False, "smoothing_sigma": 0, "stage1_steps": 10}
    bare = pipe.generate(env, request(options=opts)).motions[0]
    proj = pipe.generate(env, request(options={**opts, "projection": True})).motions[0]
    assert _wrist_error(proj).mean() * 3 < _wrist_error(bare).mean()


def test_the_collision_push_runs_the_tasks_adam_steps(pipe, env, monkeypatch):
    """A reach's pushes before the last denoising step run its task's 3 Adam steps
    (`TaskSpec.collision_iters`), the last one its 24; contact and climb keep 6
    (tests/models/test_climb_task.py: at 3 a limb ended 30 cm off its hold)."""
    seen = []
    push = BodyCollision.push

    def spy(self, *args, final=False, **kw):
        seen.append((final, self.config.final_iters if final else self.config.iters))
        return push(self, *args, final=final, **kw)

    monkeypatch.setattr(BodyCollision, "push", spy)
    pipe.generate(env, request())
    assert seen == [(False, 3)] * 3 + [(True, 24)]
    assert TASKS["climb"].collision_iters == TASKS["contact"].collision_iters == 6


def test_the_smoothing_lowers_jitter_and_keeps_the_hand_on_its_goal(pipe, env):
    opts = {"stage1_steps": 10}
    raw = pipe.generate(env, request(options={**opts, "smoothing_sigma": 0})).motions[0]
    smooth = pipe.generate(env, request(options={**opts, "smoothing_sigma": 3})).motions[0]
    # (by how much depends on the sample, which differs across CPUs by float rounding: under
    # 0.8 of the raw acceleration on the earlier Intel machines, 0.83 on an AMD one, jerk 0.78)
    assert mean_acceleration(smooth["positions"]) < 0.9 * mean_acceleration(raw["positions"])
    assert mean_jerk(smooth["positions"]) < 0.9 * mean_jerk(raw["positions"])
    assert _wrist_error(smooth).mean() < 0.01
    assert smooth["metrics"]["dist_to_goal_m"][0] <= 0.10


def test_the_first_frame_is_the_start_pose(pipe, env):
    req = request(options={"stage1_steps": 10})
    prep = pipe.validate(env, req)
    m = pipe.generate(env, req).motions[0]
    # the start frame is the world frame here (start at the origin facing +Z)
    assert np.allclose(m["root_translation"][0], prep.start_root, atol=1e-4)
    assert np.allclose(np.asarray(m["rotations_6d"][0]), prep.start_rot6d, atol=1e-4)


def test_the_ik_polish_can_be_added(pipe, env):
    m = pipe.generate(env, request(options={"polish": True, "stage1_steps": 10})).motions[0]
    assert m["metrics"]["dist_to_goal_m"][0] <= 0.10 and _wrist_error(m).mean() < 0.03


def test_bone_lengths_are_the_bodys_and_constant(pipe, env):
    res = pipe.generate(env, request(body={"height_m": 1.85}, options={"stage1_steps": 10}))
    m = res.motions[0]
    pos = np.asarray(m["positions"])
    expected = np.linalg.norm(pipe.body.offsets_for_height(1.85), axis=-1)
    for j, p in enumerate(PARENTS):
        if p >= 0:
            length = np.linalg.norm(pos[:, j] - pos[:, p], axis=-1)
            assert np.allclose(length, expected[j], atol=2e-4), j


def test_same_seed_same_motion_other_seed_other_motion(pipe, env):
    req = request(options={"stage1_steps": 8, "stage2_steps": 6})
    a = pipe.generate(env, req).motions[0]["positions"]
    b = pipe.generate(env, req).motions[0]["positions"]
    c = pipe.generate(env, request(seed=7, options={"stage1_steps": 8, "stage2_steps": 6}))
    assert a == b
    assert not np.allclose(a, c.motions[0]["positions"])


def test_progress_reports_every_step_and_the_stage1_preview(result):
    _, events = result
    s1 = [e for e in events if e.stage == "stage1" and e.preview is None]
    s2 = [e for e in events if e.stage == "stage2"]
    req = request()
    opt = req.options
    assert req.stage1_steps == 6  # the reach task's default
    assert [e.step for e in s1] == list(range(1, req.stage1_steps + 1))
    assert [e.step for e in s2] == list(range(1, opt.stage2_steps + 1))
    previews = [e for e in events if e.preview is not None]
    assert len(previews) == 1 and len(previews[0].preview["right_wrist"]) == 120


def test_stage2_on_dpm_solver_takes_its_steps_and_reaches_the_goal(pipe, env, monkeypatch):
    """`stage2_sampler=dpmpp` puts Stage 2 alone on DPM-Solver++(2M) (Stage 1 keeps `sampler`):
    6 Stage 2 steps, second order between the first and the last two, and grounded motions on
    their goal, out of the table, on four seeds (seed 0 leaves 6 cm of a limb in it: DDIM-10
    2.5 cm, DDIM-6 2.9 cm)."""
    from models.diffusion import dpmsolver

    orders: list[int] = []
    step = dpmsolver.DPMSolverPlusPlusScheduler.step

    def spy(self, *a, **k):
        out = step(self, *a, **k)
        orders.append(out.order)
        return out

    monkeypatch.setattr(dpmsolver.DPMSolverPlusPlusScheduler, "step", spy)
    events = []
    req = request(options={"stage2_sampler": "dpmpp", "stage2_steps": 6})
    res = pipe.generate(env, req, progress=events.append)
    assert orders == [1, 2, 2, 2, 1, 1]  # Stage 2's 6 steps only: Stage 1 stayed on DDIM
    assert [e.step for e in events if e.stage == "stage2"] == list(range(1, 7))
    monkeypatch.undo()
    motions = [res.motions[0]]
    motions += [
        pipe.generate(env, request(seed=s, options=req.options)).motions[0] for s in (1, 2, 3)
    ]
    for m in motions:  # the criterion of the defaults' test above, on the same four seeds
        assert m["metrics"]["dist_to_goal_m"][0] <= 0.10 and m["metrics"]["grounded"]
    pens = [m["metrics"]["max_penetration_m"] for m in motions]
    assert sum(p > 0.04 for p in pens) <= 1 and np.median(pens) <= 0.02


def test_cancel_stops_within_a_step(pipe, env):
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(JobCanceled):
        pipe.generate(env, request(), cancel=cancel)
    assert len(calls) == 4


def test_samples_are_ranked_and_longer_durations_work(pipe, env):
    res = pipe.generate(env, request(samples=2, frames=200, options={"stage1_steps": 10}))
    assert len(res.motions) == 2
    for m in res.motions:
        assert m["frames"] == 200 and np.asarray(m["positions"]).shape == (200, 22, 3)
    assert res.motions[0]["metrics"]["dist_to_goal_m"][0] <= 0.12


def test_without_corrections_the_root_is_still_the_pelvis_key_joint(pipe, env):
    opts = {"projection": False, "body_collision": False, "stage1_steps": 10}
    m = pipe.generate(env, request(options=opts)).motions[0]
    pos = np.asarray(m["positions"])
    assert np.abs(pos[:, 0] - np.asarray(m["key_joints"]["pelvis"])).max() < 1e-3


def test_the_path_feature_can_be_switched_off(pipe, env):
    res = pipe.generate(env, request(options={"path_feature": False, "stage1_steps": 10}))
    assert res.motions[0]["suggestive_path"] is None
    assert res.motions[0]["metrics"]["dist_to_goal_m"][0] <= 0.15


@pytest.mark.parametrize(
    ("change", "code", "field"),
    [
        (
            {"goals": [{"joint": "right_wrist", "position": [0.1, 0.3, 1.05]}]},
            "inside_obstacle",
            "goals[0].position",
        ),
        (
            {"goals": [{"joint": "right_wrist", "position": [0.0, 1.0, 2.9]}], "frames": 30},
            "too_far",
            "goals[0].position",
        ),
        ({"goals": [{"joint": "left_foot", "position": GOAL}]}, "invalid_goal", "goals[0].joint"),
        (
            {"goals": [{"joint": "right_wrist", "position": GOAL, "frame": 500}]},
            "invalid_goal",
            "goals[0].frame",
        ),
        ({"start": {"position": [0.1, 1.05]}}, "inside_obstacle", "start.position"),
        ({"task": "climb"}, "missing_goals", "goals"),  # one of its eight goals
        (
            {"body": {"height_m": 1.7, "segment_scales": {"tail": 1.1}}},
            "invalid_body",
            "body.segment_scales",
        ),
    ],
)
def test_bad_requests_are_refused_with_a_reason(pipe, env, change, code, field):
    with pytest.raises(PipelineError) as e:
        pipe.validate(env, request(**change))
    assert e.value.code == code and e.value.field == field
    assert e.value.detail


def test_bvh_export_reproduces_the_positions(result, tmp_path):
    m = result[0].motions[0]
    path = tmp_path / "m.bvh"
    path.write_text(motion_to_bvh(m))
    clip = read_bvh(path)
    assert clip.frames == m["frames"]
    rot = sixd_to_matrix(torch.tensor(m["rotations_6d"], dtype=torch.float64))
    pos, _ = fk(
        rot,
        torch.tensor(m["root_translation"], dtype=torch.float64),
        torch.tensor(m["offsets"], dtype=torch.float64),
    )
    assert np.abs(pos.numpy() - np.asarray(m["positions"])).max() < 1e-3
    _, p = clip.global_transforms()  # file units: meters, as written; depth-first joint order
    p = p[:, [clip.index(n) for n in m["joint_names"]]]
    assert np.abs(p - np.asarray(m["positions"])).max() < 2e-3


def test_a_high_goal_is_reached_standing_on_the_floor(pipe):
    """A 1.70 m goal on an open floor: the arm goes up, the body does not (it levitated before
    the grounding term, the mesh-based floor and the support constraint)."""
    open_floor = BoxEnvironment(np.zeros((0, 7)))
    req = request(
        goals=[{"joint": "right_wrist", "position": [0.3, 1.70, 1.6]}], options={"stage1_steps": 10}
    )
    prep = pipe.validate(open_floor, req)
    m = pipe.generate(open_floor, req).motions[0]
    metrics = m["metrics"]
    assert abs(metrics["start_sole_m"]) < 0.005  # the start pose's soles on the floor
    assert metrics["grounded"], metrics
    assert metrics["below_floor_m"] <= 0.02 and metrics["unsupported_frame_ratio"] <= 0.05
    assert metrics["max_hover_m"] < 0.05
    pelvis = np.asarray(m["root_translation"])[:, 1]
    bound = float(prep.start_root[1]) + req.options.guidance.ground_rise_m
    assert pelvis.max() <= bound + 1e-4  # no rising into the air
    assert metrics["dist_to_goal_m"][0] < 0.10


def test_reaching_onto_a_counter_keeps_knees_and_hands_out_of_the_cabinets(pipe):
    """A kitchen counter: base cabinets (0-0.86 m) under a top (0.86-0.90 m) that overhangs
    them by 5 cm; the goal 8 cm above the top, 25 cm in from its front edge. The skinned body
    (every vertex, exact box SDF) stays out of both."""
    base = [0.0, 0.43, 2.0, 1.0, 0.43, 0.3, 0.0]  # front face at z = 1.70
    top = [0.0, 0.88, 1.975, 1.0, 0.02, 0.325, 0.0]  # front edge at z = 1.65
    counter = BoxEnvironment(np.array([base, top]))
    req = request(goals=[{"joint": "right_wrist", "position": [0.2, 0.98, 1.90]}],
                  options={"stage1_steps": 10})  # fmt: skip
    m = pipe.generate(counter, req).motions[0]["metrics"]
    assert m["dist_to_goal_m"][0] < 0.10
    assert m["max_penetration_m"] <= 0.04, m
    assert m["grounded"], m
