"""Feet on the floor, measured on the skinned mesh (models/stage2/grounding.py)."""

import numpy as np
import pytest
import torch

from models.body import load_body
from models.kinematics import fk
from models.rotations import axis_angle_to_matrix, matrix_to_6d, sixd_to_matrix
from models.settings import get_settings
from models.skeleton import JOINT_INDEX
from models.stage2.grounding import (
    GroundingConfig,
    corrections,
    foot_soles,
    foot_vertex_ids,
    ground_feet,
    lock_offsets,
    planted,
)
from tests.data import needs_body

pytestmark = needs_body


@pytest.fixture(scope="module")
def body():
    return load_body(get_settings().body_dir)


def _standing(body, frames: int):
    off = torch.as_tensor(body.rest_offsets, dtype=torch.float32)
    rot = torch.eye(3).expand(1, frames, 22, 3, 3).clone()
    floor = float(body.floor_height(off))  # the root height that puts the soles on y = 0
    root = torch.tensor([0.0, floor, 0.0]).expand(1, frames, 3).clone()
    return rot, root, off


def test_corrections_lift_a_sunk_foot_and_drop_the_lower_of_two_hovering_feet():
    soles = torch.tensor([[[-0.03, 0.0], [0.10, 0.20], [0.0, 0.15]]])  # (1, 3 frames, 2 feet)
    move = corrections(soles, GroundingConfig())
    assert move[0, 0].tolist() == pytest.approx([0.03, 0.0])  # up by its depth
    assert move[0, 1].tolist() == pytest.approx([-0.10, 0.0])  # the lower one comes down
    assert move[0, 2].tolist() == pytest.approx([0.0, 0.0])  # one foot on the floor: fine


def test_ground_feet_puts_a_hovering_bent_leg_pose_back_on_the_floor(body):
    n = 12
    rot, root, off = _standing(body, n)
    bent = rot.clone()  # a crouch whose feet float: knees bent, the root kept up
    for side in ("left", "right"):
        bent[0, :, JOINT_INDEX[f"{side}_hip"]] = axis_angle_to_matrix(torch.tensor([-0.9, 0, 0]))
        bent[0, :, JOINT_INDEX[f"{side}_knee"]] = axis_angle_to_matrix(torch.tensor([1.5, 0, 0]))
    feet = foot_vertex_ids(body)
    before = foot_soles(body, feet, bent, root, off)
    assert before.min(-1).values.min() > 0.05  # both feet in the air
    out = ground_feet(body, matrix_to_6d(bent), root, off, keep_first=False)
    after = foot_soles(body, feet, sixd_to_matrix(out), root, off)
    low = after.min(-1).values
    assert low.abs().max() < 0.01 and after.min() > -0.01  # one foot on it, none through it
    pos0, _ = fk(bent, root, off)
    pos1, _ = fk(sixd_to_matrix(out), root, off)
    upper = [JOINT_INDEX[j] for j in ("spine3", "head", "right_wrist", "left_wrist")]
    assert torch.allclose(pos0[..., upper, :], pos1[..., upper, :], atol=1e-5)  # legs only


def test_ground_feet_keeps_the_start_frame(body):
    rot, root, off = _standing(body, 8)
    root = root.clone()
    root[..., 1] += 0.05  # every frame 5 cm up
    out = ground_feet(body, matrix_to_6d(rot), root, off)
    assert torch.allclose(out[:, 0], matrix_to_6d(rot)[:, 0])
    soles = foot_soles(body, foot_vertex_ids(body), sixd_to_matrix(out), root, off)
    assert soles[0, 1:].min(-1).values.max() < 0.015
    assert np.isfinite(out.numpy()).all()


def test_lock_offsets_hold_a_sliding_foot_fade_after_lift_off_and_reanchor():
    cfg = GroundingConfig(lock_drift=0.10, release=4)
    n = 20
    xz = torch.zeros(1, n, 1, 2)
    xz[0, :, 0, 0] = 0.01 * torch.arange(n)  # slides 1 cm per frame
    on = torch.zeros(1, n, 1, dtype=torch.bool)
    on[0, :8] = True  # planted for 8 frames, then lifted
    held = xz + lock_offsets(xz, on, cfg)
    assert held[0, :8, 0, 0].tolist() == pytest.approx([0.0] * 8)  # at the anchor
    fade = (held - xz)[0, 8:13, 0, 0].abs()
    assert fade[0] > fade[1] > fade[2] > fade[3] > 0 and fade[4] == 0  # eased out, then free
    on[0] = True  # planted all along: re-anchored every time it slid 10 cm
    held = xz + lock_offsets(xz, on, cfg)
    assert (held - xz).norm(dim=-1).max() <= 0.10 + 1e-6
    assert len(torch.unique(held[0, :, 0, 0])) == 2  # anchors at 0 and 11 cm


def test_planted_needs_the_floor_and_a_slow_joint():
    cfg = GroundingConfig()
    n = 10
    soles = torch.zeros(1, n, 2)
    soles[0, :, 1] = 0.2  # the right foot in the air
    xz = torch.zeros(1, n, 2, 2)
    xz[0, :, 0, 0] = 0.2 * torch.arange(n)  # the left one on the floor but at 6 m/s
    on = planted(soles, xz, torch.tensor([0, 1]), cfg)
    assert not on.any()
    xz[0, :, 0, 0] = 0.01 * torch.arange(n)  # 0.3 m/s: a sliding stance foot
    on = planted(soles, xz, torch.tensor([0, 1]), cfg)
    assert on[0, :, 0].all() and not on[0, :, 1].any()


def test_ground_feet_stops_a_standing_body_sliding_on_its_feet(body):
    n = 16
    rot, root, off = _standing(body, n)
    root = root.clone()
    root[0, :, 0] = 0.01 * torch.arange(n)  # the whole body glides 1 cm per frame (0.3 m/s)
    toes = [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]]
    before, _ = fk(rot, root, off)
    assert (before[0, -1, toes, 0] - before[0, 0, toes, 0]).abs().min() > 0.14
    out = ground_feet(body, matrix_to_6d(rot), root, off)
    after, _ = fk(sixd_to_matrix(out), root, off)
    slide = (after[0, 1:, toes][..., [0, 2]] - after[0, :-1, toes][..., [0, 2]]).norm(dim=-1)
    assert slide.max() < 0.004  # planted: the legs lean, the feet stay
    soles = foot_soles(body, foot_vertex_ids(body), sixd_to_matrix(out), root, off)
    assert soles.min() > -0.01 and soles.min(-1).values.max() < 0.015  # still on the floor


def test_a_pinned_foot_goal_holds_its_planted_segment_at_the_goal(body):
    """A standing body whose left toe has a goal 6 cm to the side at frame 8: the lock holds
    that planted segment at the goal, not where the foot first touched down; unpinned, the
    foot stays put."""
    n = 16
    rot, root, off = _standing(body, n)
    toe = JOINT_INDEX["left_foot"]
    before, _ = fk(rot, root, off)
    goal = before[0, 8, toe, [0, 2]] + torch.tensor([0.06, 0.0])
    free = ground_feet(body, matrix_to_6d(rot), root, off, keep_first=False)
    pinned = ground_feet(
        body, matrix_to_6d(rot), root, off, keep_first=False, pins=[("left_foot", 8, goal.tolist())]
    )
    p_free, _ = fk(sixd_to_matrix(free), root, off)
    p_pin, _ = fk(sixd_to_matrix(pinned), root, off)
    assert (p_free[0, 8, toe, [0, 2]] - goal).norm() > 0.05
    assert (p_pin[0, 8, toe, [0, 2]] - goal).norm() < 0.015
    slide = (p_pin[0, 1:, toe, [0, 2]] - p_pin[0, :-1, toe, [0, 2]]).norm(dim=-1)
    assert slide.max() < 0.004  # the whole planted segment moved with it: no slide


def test_a_sample_is_grounded_as_it_is_alone_whatever_the_batch_holds(body):
    """The rounds stop per sample: a hovering crouch beside a body standing 10 cm into the
    floor (which needs more rounds) gets exactly the correction it gets alone (the batch used
    to run every sample for as many rounds as its neediest one)."""
    n = 12
    rot, root, off = _standing(body, n)
    sunk = root - torch.tensor([0.0, 0.1, 0.0])
    bent = rot.clone()
    for side in ("left", "right"):
        bent[0, :, JOINT_INDEX[f"{side}_hip"]] = axis_angle_to_matrix(torch.tensor([-0.9, 0, 0]))
        bent[0, :, JOINT_INDEX[f"{side}_knee"]] = axis_angle_to_matrix(torch.tensor([1.5, 0, 0]))
    alone = ground_feet(body, matrix_to_6d(bent), root, off, keep_first=False)
    both = ground_feet(
        body, matrix_to_6d(torch.cat([bent, rot])), torch.cat([root, sunk]), off, keep_first=False
    )
    assert torch.equal(both[0], alone[0])


def test_a_sunk_start_frame_alone_does_not_keep_the_rounds_going(body, monkeypatch):
    """With `keep_first` frame 0 is never corrected, so a start pose with a foot under the
    floor is no reason for another round: a body standing on the floor but for frame 0 is
    done after the first measure, and frame 0 keeps its depth."""
    import models.stage2.grounding as grounding

    n = 10
    rot, root, off = _standing(body, n)
    root = root.clone()
    root[0, 0, 1] -= 0.02  # the start frame 2 cm into the floor, the rest on it
    solves = []
    real = grounding.solve_ik
    monkeypatch.setattr(grounding, "solve_ik", lambda *a, **k: solves.append(1) or real(*a, **k))
    out = ground_feet(body, matrix_to_6d(rot), root, off, GroundingConfig(foot_lock=False))
    assert solves == []
    assert torch.equal(out, matrix_to_6d(rot))
    soles = foot_soles(body, foot_vertex_ids(body), sixd_to_matrix(out), root, off)
    assert soles[0, 0].min() < -0.015  # the start pose as given
