"""Damped least-squares IK: reaches reachable targets, touches only the chain, keeps bones."""

import torch

from models.body.model import load_body
from models.ik import chain, solve_ik
from models.kinematics import fk
from models.settings import get_settings
from models.skeleton import JOINT_INDEX, PARENTS
from tests.data import needs_body

pytestmark = needs_body

WRIST = JOINT_INDEX["right_wrist"]


def _pose(frames: int = 8):
    body = load_body(get_settings().body_dir)
    off = torch.as_tensor(body.rest_offsets, dtype=torch.float32)
    g = torch.Generator().manual_seed(0)
    rotvec = 0.2 * torch.randn(frames, 22, 3, generator=g)
    from models.rotations import axis_angle_to_matrix

    rot = axis_angle_to_matrix(rotvec)
    root = torch.tensor([0.0, 0.95, 0.0]).expand(frames, 3)
    return rot, root, off


def test_chain_is_the_ancestors_without_the_root():
    names = [
        JOINT_INDEX[n]
        for n in ("spine1", "spine2", "spine3", "right_collar", "right_shoulder", "right_elbow")
    ]
    assert chain(WRIST) == names
    assert 0 not in chain(JOINT_INDEX["left_ankle"])


def test_a_reachable_wrist_target_is_met_and_only_its_chain_moves():
    rot, root, off = _pose()
    pos, _ = fk(rot, root, off)
    target = pos[:, [WRIST]] + torch.tensor([0.12, 0.08, -0.10])  # 18 cm away, reachable
    new = solve_ik(rot, root, off, [WRIST], target, iters=4)
    p2, _ = fk(new, root, off)
    assert (p2[:, WRIST] - target[:, 0]).norm(dim=-1).max() < 0.005
    moved = (new - rot).abs().amax((0, 2, 3)) > 1e-6
    assert set(torch.nonzero(moved).flatten().tolist()) <= set(chain(WRIST))
    for j, p in enumerate(PARENTS):  # rigid bones
        if p >= 0:
            assert torch.allclose(
                (p2[:, j] - p2[:, p]).norm(dim=-1), (pos[:, j] - pos[:, p]).norm(dim=-1), atol=1e-4
            )
    det = torch.linalg.det(new)
    assert torch.allclose(det, torch.ones_like(det), atol=1e-3)


def test_inactive_targets_leave_the_pose_alone():
    rot, root, off = _pose()
    pos, _ = fk(rot, root, off)
    target = pos[:, [WRIST]] + 0.2
    active = torch.zeros(rot.shape[0], 1)
    active[3] = 1.0
    new = solve_ik(rot, root, off, [WRIST], target, active, iters=3)
    p2, _ = fk(new, root, off)
    keep = [f for f in range(rot.shape[0]) if f != 3]
    assert torch.allclose(p2[keep], pos[keep], atol=1e-5)
    assert (p2[3, WRIST] - target[3, 0]).norm() < (pos[3, WRIST] - target[3, 0]).norm() / 4


def test_a_given_first_fk_gives_the_same_solve():
    """`posed`: the caller's FK of the chain, reused by the first iteration (the grounding
    measures it anyway): the same rotations to the bit."""
    from models.kinematics import ancestors, fk_subset

    rot, root, off = _pose()
    pos, _ = fk(rot, root, off)
    target = pos[:, [WRIST]] + torch.tensor([0.05, -0.04, 0.08])
    posed = fk_subset(rot, root, off, ancestors([WRIST]))
    plain = solve_ik(rot, root, off, [WRIST], target, iters=3)
    reused = solve_ik(rot, root, off, [WRIST], target, iters=3, posed=posed)
    assert torch.equal(plain, reused)
