"""Procedural clutter, analytic box SDF and the guidance losses (no trained model needed)."""

import numpy as np
import pytest
import torch

from models.environment import BoxEnvironment, Frame, box_sdf_numpy, box_sdf_torch
from models.request import GuidanceConfig
from models.stage1.boxmlp import BoxMLP, box_iou
from models.stage1.clutter import NOVEL_TYPES, TRAIN_TYPES, generate_clutter, make_object
from models.stage1.guidance import Goal, Objective


def test_box_sdf_is_exact_for_an_axis_aligned_and_a_rotated_box():
    box = np.array([[0.0, 0.5, 0.0, 0.5, 0.5, 0.25, 0.0]])
    pts = np.array([[0.0, 0.5, 0.0], [1.0, 0.5, 0.0], [0.0, 0.5, 0.5], [1.5, 2.0, 0.0]])
    assert np.allclose(box_sdf_numpy(pts, box), [-0.25, 0.5, 0.25, np.hypot(1.0, 1.0)])
    rot = box.copy()
    rot[0, 6] = np.pi / 2  # the long side now lies along z
    assert np.allclose(box_sdf_numpy(np.array([[0.0, 0.5, 1.0]]), rot), [0.5])
    t = box_sdf_torch(torch.tensor(pts), torch.tensor(box))
    assert np.allclose(t.numpy(), box_sdf_numpy(pts, box))


def test_clutter_keeps_the_motion_clear_and_is_seeded():
    rng = np.random.default_rng(0)
    body = np.concatenate(
        [rng.normal([0, 1.0, z], [0.15, 0.4, 0.1], size=(200, 3)) for z in np.linspace(0, 1.5, 8)]
    )  # a body walking along +z
    body[:, 1] = np.clip(body[:, 1], 0.0, 1.8)
    anchors = np.array([[0, 0.9, z] for z in np.linspace(0, 1.5, 5)])
    goal = np.array([0.3, 1.0, 1.8])
    a = generate_clutter(body, anchors, goal, TRAIN_TYPES, np.random.default_rng(5))
    b = generate_clutter(body, anchors, goal, TRAIN_TYPES, np.random.default_rng(5))
    assert len(a) >= 1 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    boxes = np.concatenate(a)
    clear = box_sdf_numpy(body, boxes)
    assert clear.min() >= 0.02  # the motion stays collision-free
    assert clear.min() <= 0.25  # ...while the clutter crowds it
    assert box_sdf_numpy(goal[None], boxes)[0] >= 0.0


@pytest.mark.parametrize("kind", TRAIN_TYPES + NOVEL_TYPES)
def test_every_clutter_type_stands_on_the_floor(kind):
    obj = make_object(kind, np.random.default_rng(1))
    bottom = obj[:, 1] - obj[:, 4]
    if kind == "beam":
        assert bottom.min() > 0.8
    else:
        assert bottom.min() == pytest.approx(0.0, abs=1e-9)


def test_box_iou_of_identical_and_disjoint_boxes():
    from models.body.boxes import BodyBoxes

    c = torch.zeros(1, 2, 3)
    h = torch.ones(1, 2, 3) * 0.2
    r = torch.eye(3).expand(1, 2, 3, 3)
    same = box_iou(BodyBoxes(c, h, r), BodyBoxes(c, h, r))
    assert torch.allclose(same, torch.ones(1, 2))
    far = box_iou(BodyBoxes(c, h, r), BodyBoxes(c + 5.0, h, r))
    assert torch.allclose(far, torch.zeros(1, 2))
    half = box_iou(BodyBoxes(c, h, r), BodyBoxes(c + torch.tensor([0.2, 0, 0]), h, r), n=20000)
    assert torch.allclose(half, torch.full((1, 2), 1 / 3), atol=0.02)


def _objective(env, **cfg) -> Objective:
    torch.manual_seed(0)
    mlp = BoxMLP(2).double()
    start = torch.zeros(2, 9, dtype=torch.float64)
    start[:, 3] = 1.0
    start[:, 7] = 1.0
    goal = Goal(1, 5, np.array([0.3, 1.0, 0.6]))
    return Objective(
        GuidanceConfig(**cfg),
        env,
        Frame((0.2, 0.0, -0.1), 0.4),
        mlp,
        torch.rand(10, dtype=torch.float64),
        start,
        [goal],
    )


def test_guidance_gradients_match_finite_differences():
    env = BoxEnvironment(np.array([[0.3, 0.5, 0.4, 0.3, 0.5, 0.2, 0.3]]))
    obj = _objective(env, margin_m=0.3, collision_frame_stride=1)
    g = torch.Generator().manual_seed(1)
    feats = torch.randn(1, 8, 2, 9, generator=g, dtype=torch.float64) * 0.3 + torch.tensor(
        [0, 0.9, 0.3, 1, 0, 0, 0, 1, 0], dtype=torch.float64
    )
    feats.requires_grad_(True)
    losses = obj.losses(feats)
    assert losses["collision"].item() > 0 and losses["goal"].item() > 0
    (grad,) = torch.autograd.grad(obj.total(feats).sum(), feats)
    eps = 1e-6
    for idx in [(0, 0, 0, 1), (0, 5, 1, 0), (0, 3, 1, 2), (0, 2, 0, 4), (0, 7, 1, 6)]:
        f1, f2 = feats.detach().clone(), feats.detach().clone()
        f1[idx] += eps
        f2[idx] -= eps
        fd = (obj.total(f1) - obj.total(f2)).item() / (2 * eps)
        assert grad[idx].item() == pytest.approx(fd, rel=1e-4, abs=1e-7), idx


def test_collision_term_is_zero_when_the_boxes_are_clear():
    far = BoxEnvironment(np.array([[50.0, 0.5, 50.0, 0.2, 0.5, 0.2, 0.0]]), floor_y=-100.0)
    obj = _objective(far)
    feats = torch.zeros(2, 8, 2, 9, dtype=torch.float64)
    feats[..., 1] = 0.9
    feats[..., 3] = 1.0
    feats[..., 7] = 1.0
    assert torch.all(obj.losses(feats)["collision"] == 0)


def test_the_grounding_term_holds_the_pelvis_down_and_only_above_its_bound():
    far = BoxEnvironment(np.zeros((0, 7)), floor_y=-100.0)
    obj = _objective(far, collision=False)
    obj.pelvis, obj.pelvis_max_y = 0, 1.0
    feats = torch.zeros(1, 6, 2, 9, dtype=torch.float64)
    feats[..., 3] = feats[..., 7] = 1.0
    feats[0, :, 0, 1] = torch.tensor([0.9, 0.95, 1.0, 1.1, 1.2, 0.8], dtype=torch.float64)
    feats.requires_grad_(True)
    ground = obj.losses(feats)["ground"]
    assert ground.item() == pytest.approx(0.1**2 + 0.2**2)
    (grad,) = torch.autograd.grad(ground.sum(), feats)
    assert (grad[0, [3, 4], 0, 1] > 0).all() and (grad[0, [0, 1, 2, 5], 0, 1] == 0).all()
    clamped = obj.clamp_ground(feats.detach())
    assert clamped[0, :, 0, 1].max().item() == pytest.approx(1.0)
    assert torch.equal(clamped[0, :, 1], feats.detach()[0, :, 1])  # the wrist is untouched
    obj.pelvis_max_y = None  # no bound: no term
    assert obj.losses(feats)["ground"].item() == 0.0


def test_the_reach_term_pulls_pelvis_and_wrist_together_only_beyond_the_reach():
    far = BoxEnvironment(np.zeros((0, 7)), floor_y=-100.0)
    obj = _objective(far, collision=False)
    obj.pelvis, obj.reach_joints, obj.reach_m = 0, (1,), 0.6
    obj.goals = []
    feats = torch.zeros(1, 3, 2, 9, dtype=torch.float64)
    feats[..., 3] = feats[..., 7] = 1.0
    # the wrist 0.3, 0.6 and 0.9 m in front of the pelvis (and 1 m above it: height is free)
    feats[0, :, 1, 2] = torch.tensor([0.3, 0.6, 0.9], dtype=torch.float64)
    feats[0, :, 1, 1] = 1.0
    feats.requires_grad_(True)
    reach = obj.losses(feats)["reach"]
    assert reach.item() == pytest.approx(0.3**2)
    (grad,) = torch.autograd.grad(reach.sum(), feats)
    assert grad[0, 2, 0, 2] < 0 < grad[0, 2, 1, 2]  # the pelvis forward, the wrist back
    assert (grad[0, :2] == 0).all()
    obj.reach_joints = ()  # no guided wrist: no term
    assert obj.losses(feats)["reach"].item() == 0.0


def test_the_snap_carries_a_near_miss_onto_its_goal_and_fades_in():
    from models.stage1.sampler import snap

    far = BoxEnvironment(np.zeros((0, 7)), floor_y=-100.0)
    obj = _objective(far)
    obj.goals = [Goal(1, 30, np.array([0.3, 1.0, 0.6]))]
    feats = torch.zeros(2, 45, 2, 9, dtype=torch.float64)
    feats[..., 3] = feats[..., 7] = 1.0
    feats[0, :, 1, :3] = torch.tensor([0.3, 1.0, 0.5], dtype=torch.float64)  # 10 cm short
    feats[1, :, 1, :3] = torch.tensor([0.3, 1.0, 0.2], dtype=torch.float64)  # 40 cm short
    out = snap(feats, obj, frames=10, max_m=0.25)
    assert torch.allclose(out[0, 30, 1, :3], torch.tensor([0.3, 1.0, 0.6], dtype=torch.float64))
    assert torch.equal(out[1], feats[1])  # too far: the miss is kept, not hidden
    assert torch.equal(out[0, :21], feats[0, :21])  # before the fade and frame 0
    assert torch.equal(out[0, 40:], feats[0, 40:])  # faded out after it
    lift = out[0, 20:31, 1, 2] - feats[0, 20:31, 1, 2]
    assert (lift[1:] >= lift[:-1]).all()  # a monotone fade-in
    assert torch.equal(out[..., 0, :], feats[..., 0, :])  # other joints untouched


def test_the_support_term_holds_the_lower_foot_down_without_a_pelvis():
    far = BoxEnvironment(np.zeros((0, 7)), floor_y=-100.0)
    obj = _objective(far, collision=False)
    obj.goals, obj.feet, obj.feet_max_y = [], (0, 1), 0.1
    feats = torch.zeros(1, 3, 2, 9, dtype=torch.float64)
    feats[..., 3] = feats[..., 7] = 1.0
    # frame 0: one foot down; frame 1: both 0.3 m up (mid-air); frame 2: one at 0.15
    feats[0, :, 0, 1] = torch.tensor([0.05, 0.3, 0.4], dtype=torch.float64)
    feats[0, :, 1, 1] = torch.tensor([0.5, 0.3, 0.15], dtype=torch.float64)
    assert obj.losses(feats)["ground"].item() == pytest.approx(0.2**2 + 0.05**2)
    obj.feet_max_y = None
    assert obj.losses(feats)["ground"].item() == 0.0
