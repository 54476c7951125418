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
)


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
