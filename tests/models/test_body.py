"""Tests of the skinned body model (models/body/) on the shipped CC0 body data."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from models.rotations import axis_angle_to_matrix, matrix_to_6d
from models.settings import get_settings
from models.skeleton import JOINT_INDEX, NUM_JOINTS, standing_height

BODY_DIR = get_settings().body_dir
if not (BODY_DIR / "3dobjs" / "base.obj").exists():
    pytest.skip(f"body data not found in {BODY_DIR}", allow_module_level=True)

from models.body.boxes import (  # noqa: E402
    LOWER,
    UPPER,
    BodyBoxes,
    box_signed_distance,
    points_in_boxes,
    sample_box_points,
)
from models.body.model import BodyModel, load_body, rest_positions_torch  # noqa: E402
from models.body.rig import BONE_TO_JOINT  # noqa: E402

J = JOINT_INDEX


@pytest.fixture(scope="module")
def body() -> BodyModel:
    return load_body(BODY_DIR)


def identity(*batch: int) -> torch.Tensor:
    return torch.eye(3, dtype=torch.float64).expand(*batch, NUM_JOINTS, 3, 3).clone()


def rot(axis: tuple[float, float, float], degrees: float) -> torch.Tensor:
    v = torch.tensor(axis, dtype=torch.float64)
    return axis_angle_to_matrix(v / v.norm() * math.radians(degrees))


def arms_down_pose() -> torch.Tensor:
    """Local rotations with both upper arms hanging down and the elbows a little bent."""
    local = identity()
    local[J["left_shoulder"]] = rot((0, 0, 1), -80)  # +X -> about -Y
    local[J["right_shoulder"]] = rot((0, 0, 1), 80)
    local[J["left_elbow"]] = rot((0, 1, 0), -30)
    local[J["right_elbow"]] = rot((0, 1, 0), 30)
    return local


def test_mesh_is_the_body_surface(body: BodyModel) -> None:
    assert body.num_vertices == 13380  # base.obj minus helper geometry and joint cubes
    assert body.faces.shape == (26756, 3)  # the body's 13,378 quads, split
    assert body.faces.min() == 0 and body.faces.max() == body.num_vertices - 1
    used = np.zeros(body.num_vertices, dtype=bool)
    used[body.faces.ravel()] = True
    assert used.all()


def test_weights_have_at_most_four_normalized_influences(body: BodyModel) -> None:
    w, idx = body.vertex_weights, body.joint_indices
    assert w.shape == idx.shape == (body.num_vertices, 4)
    assert (w >= 0).all() and np.allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert idx.min() >= 0 and idx.max() < NUM_JOINTS
    assert np.all(np.diff(w, axis=1) <= 1e-12)  # sorted, strongest first
    assert np.allclose(body.dense_weights.sum(axis=1), 1.0)
    assert ((body.dense_weights > 0).sum(axis=1) <= 4).all()


def test_weight_transfer_follows_the_bone_table(body: BodyModel) -> None:
    raw = json.loads((BODY_DIR / "rigs" / "standard" / "weights.cmu_mb.json").read_text())
    new_id = {int(v): i for i, v in enumerate(body.data.source_vertex_ids)}
    assert set(raw["weights"]) == set(BONE_TO_JOINT)
    # where a bone dominates, its joint dominates
    for bone in ("LeftHandFinger1", "RThumb", "LeftToeBase", "LHipJoint", "LowerBack", "Head"):
        main = [new_id[int(v)] for v, wt in raw["weights"][bone] if wt > 0.5 and v in new_id]
        assert main, bone
        assert (body.joint_indices[main, 0] == J[BONE_TO_JOINT[bone]]).all(), bone
    # Neck1 never dominates; its weight goes to the head joint
    neck1 = [(new_id[int(v)], wt) for v, wt in raw["weights"]["Neck1"] if wt > 0.4 and v in new_id]
    rows, wts = np.array([i for i, _ in neck1]), np.array([w for _, w in neck1])
    assert len(rows) > 10
    head = body.dense_weights[rows, J["head"]]
    assert (head >= 0.9 * wts).all()


def test_rest_mesh_stands_on_the_floor_in_a_t_pose(body: BodyModel) -> None:
    verts = body.skin(identity(), torch.as_tensor(body.rest_root_translation)).numpy()
    assert abs(verts[:, 1].min()) < 1e-9
    height = verts[:, 1].max()
    assert 1.5 < height < 1.95
    assert abs(height - float(standing_height(body.rest_offsets))) < 0.06
    joints = body.rest_joints
    for side, sign in (("left", 1.0), ("right", -1.0)):
        shoulder, elbow, wrist = (joints[J[f"{side}_{n}"]] for n in ("shoulder", "elbow", "wrist"))
        assert abs(wrist[1] - shoulder[1]) < 0.01 and abs(elbow[1] - shoulder[1]) < 0.01
        assert sign * shoulder[0] < sign * elbow[0] < sign * wrist[0]
        # the legs hang straight down, the toes point forward (+Z)
        hip, ankle = joints[J[f"{side}_hip"]], joints[J[f"{side}_ankle"]]
        assert abs(hip[0] - ankle[0]) < 0.01 and sign * hip[0] > 0.05
        assert joints[J[f"{side}_foot"], 2] > ankle[2] + 0.08
    # the arms are the widest part: fingertips at about +-0.8 m
    assert np.isclose(verts[:, 0].max(), -verts[:, 0].min(), atol=1e-6)
    assert verts[:, 0].max() > joints[J["left_wrist"], 0] + 0.1


def test_identity_pose_skins_to_the_rest_mesh(body: BodyModel) -> None:
    root = torch.tensor([0.3, 0.9, -1.2], dtype=torch.float64)
    verts = body.skin(identity(), root)
    assert torch.allclose(verts, torch.as_tensor(body.rest_vertices) + root, atol=1e-9)
    d6 = matrix_to_6d(identity(2, 3)).float()
    batched = body.skin(d6, root.float().expand(2, 3, 3))
    assert batched.shape == (2, 3, body.num_vertices, 3) and batched.dtype == torch.float32
    assert torch.allclose(batched[1, 2].double(), verts, atol=1e-5)


def test_right_elbow_moves_the_right_forearm_only(body: BodyModel) -> None:
    root = torch.zeros(3, dtype=torch.float64)
    local = identity()
    local[J["right_elbow"]] = rot((0, 1, 0), 90)
    verts = body.skin(local, root).numpy()
    moved = np.linalg.norm(verts - body.rest_vertices, axis=1)
    main = body.joint_indices[:, 0]
    hand = main == J["right_wrist"]
    forearm = main == J["right_elbow"]
    left_leg = np.isin(main, [J[n] for n in ("left_hip", "left_knee", "left_ankle", "left_foot")])
    assert moved[hand].min() > 0.15 and np.median(moved[forearm]) > 0.05
    assert moved[left_leg].max() < 1e-12
    assert moved[main == J["left_elbow"]].max() < 1e-12
    # vertices bound to the elbow only turn rigidly about it
    rigid = body.vertex_weights[:, 0] > 0.9999
    elbow = body.rest_joints[J["right_elbow"]]
    sel = forearm & rigid
    before = np.linalg.norm(body.rest_vertices[sel] - elbow, axis=1)
    after = np.linalg.norm(verts[sel] - elbow, axis=1)
    assert sel.sum() > 50 and np.allclose(before, after, atol=1e-9)


def test_skinning_is_differentiable(body: BodyModel) -> None:
    d6 = matrix_to_6d(arms_down_pose()).clone().requires_grad_(True)
    offsets = torch.as_tensor(body.rest_offsets).clone().requires_grad_(True)
    verts = body.skin(d6, torch.zeros(3, dtype=torch.float64), offsets)
    target = torch.as_tensor(body.rest_vertices)
    ((verts - target) ** 2).sum().backward()
    assert d6.grad is not None and offsets.grad is not None
    assert torch.isfinite(d6.grad).all() and torch.isfinite(offsets.grad).all()
    assert d6.grad[J["left_shoulder"]].abs().sum() > 0
    assert d6.grad[J["left_knee"]].abs().max() < 1e-9  # no vertex error below the knee here
    assert offsets.grad[J["left_elbow"]].abs().sum() > 0


def test_own_offsets_reproduce_the_rest_mesh(body: BodyModel) -> None:
    fitted = body.rest_vertices_for(torch.as_tensor(body.rest_offsets))
    assert torch.allclose(fitted, torch.as_tensor(body.rest_vertices), atol=1e-9)


@pytest.mark.parametrize("height_m", [1.5, 1.9])
def test_mesh_scales_to_the_requested_height(body: BodyModel, height_m: float) -> None:
    offsets = torch.as_tensor(body.offsets_for_height(height_m))
    rest = body.rest_vertices_for(offsets)
    height = float(rest[:, 1].max() - rest[:, 1].min())
    assert abs(height - height_m) < 0.03
    assert float(body.floor_height(offsets)) == pytest.approx(-float(rest[:, 1].min()))
    # the limbs follow their joints: hands stay about their wrist joints
    wrist = rest_positions_torch(offsets)[J["left_wrist"]].numpy()
    hand = body.joint_indices[:, 0] == J["left_wrist"]
    spread = np.linalg.norm(rest[hand].numpy() - wrist, axis=1).max()
    own = np.linalg.norm(body.rest_vertices[hand] - body.rest_joints[J["left_wrist"]], axis=1)
    assert spread == pytest.approx(own.max() * height_m / body.mesh_height, rel=0.02)


def test_per_subject_offsets_batch(body: BodyModel) -> None:
    offsets = torch.stack([torch.as_tensor(body.offsets_for_height(h)) for h in (1.5, 1.9)])
    local = arms_down_pose().expand(2, 3, NUM_JOINTS, 3, 3)
    root = torch.zeros(2, 3, 3, dtype=torch.float64)
    verts = body.skin(local, root, offsets[:, None])
    assert verts.shape == (2, 3, body.num_vertices, 3)
    for k in range(2):
        single = body.skin(arms_down_pose(), root[0, 0], offsets[k])
        assert torch.allclose(verts[k, 2], single, atol=1e-12)
    heights = verts[:, 0, :, 1].amax(dim=-1) - verts[:, 0, :, 1].amin(dim=-1)
    assert float(heights[1] - heights[0]) == pytest.approx(0.4, abs=0.03)


def test_segment_scales_stretch_the_limb(body: BodyModel) -> None:
    base = torch.as_tensor(body.offsets_for_height(1.7))
    long = torch.as_tensor(body.offsets_for_height(1.7, {"upper_arm": 1.25}))
    a, b = body.rest_vertices_for(base), body.rest_vertices_for(long)
    upper_arm = float(base[J["left_elbow"]].norm())
    gain = float(b[:, 0].max() - a[:, 0].max())
    assert gain == pytest.approx(0.25 * upper_arm, rel=0.05)
    legs = body.lower_mask
    assert torch.allclose(a[legs], b[legs], atol=1e-9)
    with pytest.raises(ValueError, match="unknown segment"):
        body.offsets_for_height(1.7, {"tail": 2.0})


def test_surface_samples_are_seeded_and_on_the_mesh(body: BodyModel) -> None:
    s1, s2 = body.sample_surface_points(500, seed=3), body.sample_surface_points(500, seed=3)
    s3 = body.sample_surface_points(500, seed=4)
    assert np.array_equal(s1.face_index, s2.face_index)
    assert np.array_equal(s1.barycentric, s2.barycentric)
    assert not np.array_equal(s1.face_index, s3.face_index)
    assert (s1.barycentric >= 0).all() and np.allclose(s1.barycentric.sum(axis=1), 1.0)
    verts = body.skin(arms_down_pose(), torch.zeros(3, dtype=torch.float64))
    pts = body.surface_points(verts, s1).numpy()
    tri = verts.numpy()[body.faces[s1.face_index]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    assert np.abs(((pts - tri[:, 0]) * normal).sum(axis=1)).max() < 1e-9
    # skinning only the sampled faces' vertices gives the same points
    direct = body.skin_surface_points(s1, arms_down_pose(), torch.zeros(3, dtype=torch.float64))
    assert np.allclose(direct.numpy(), pts, atol=1e-12)


def test_t_pose_boxes_have_the_body_proportions(body: BodyModel) -> None:
    root = torch.as_tensor(body.rest_root_translation)
    boxes = body.boxes(identity(), root)
    assert boxes.center.shape == (2, 3) and boxes.rotation.shape == (2, 3, 3)
    assert torch.allclose(boxes.rotation, torch.eye(3, dtype=torch.float64).expand(2, 3, 3))
    lower_height = 2 * float(boxes.half_extents[LOWER, 1])
    pelvis_height = float(root[1])
    assert abs(lower_height - pelvis_height) < 0.1 * pelvis_height
    assert abs(float(boxes.center[LOWER, 1]) - lower_height / 2) < 1e-9  # from the floor up
    span = body.rest_vertices[:, 0].max() - body.rest_vertices[:, 0].min()
    assert abs(2 * float(boxes.half_extents[UPPER, 0]) - span) < 0.1 * span
    top = float(boxes.center[UPPER, 1] + boxes.half_extents[UPPER, 1])
    assert top == pytest.approx(body.mesh_height, abs=1e-9)
    assert 2 * float(boxes.half_extents[LOWER, 0]) < 0.45  # legs only, no arms


def test_boxes_follow_a_bent_pose(body: BodyModel) -> None:
    local = arms_down_pose()
    local[J["spine2"]] = rot((1, 0, 0), 20)  # lean forward
    root = torch.as_tensor(body.rest_root_translation)
    verts, _, glob = body.skin_with_joints(local, root)
    boxes = body.boxes(local, root)
    inside = points_in_boxes(verts, boxes)
    lower = torch.as_tensor(body.lower_mask)
    assert inside[lower, LOWER].float().mean() >= 0.95
    assert inside[~lower, UPPER].float().mean() >= 0.95
    assert torch.allclose(boxes.rotation[UPPER], glob[J["spine3"]])
    t_pose = body.boxes(identity(), root)
    assert 2 * float(boxes.half_extents[UPPER, 0]) < 0.6  # arms down: about shoulder width
    assert 2 * float(t_pose.half_extents[UPPER, 0]) > 1.4

    # Round trip: turn the whole posed body by 90 degrees and move it; the boxes move with it.
    turn = rot((0, 1, 0), 90)
    shift = torch.tensor([2.0, 0.0, -1.0], dtype=torch.float64)
    moved_local = local.clone()
    moved_local[J["pelvis"]] = turn @ local[J["pelvis"]]
    moved = body.boxes(moved_local, turn @ root + shift)
    assert torch.allclose(moved.center, boxes.center @ turn.T + shift, atol=1e-9)
    assert torch.allclose(moved.half_extents, boxes.half_extents, atol=1e-9)
    assert torch.allclose(moved.rotation, turn @ boxes.rotation, atol=1e-9)


def test_box_points_are_inside_and_differentiable(body: BodyModel) -> None:
    root = torch.as_tensor(body.rest_root_translation)
    fitted = body.boxes(arms_down_pose(), root)
    center = fitted.center.clone().requires_grad_(True)
    half = fitted.half_extents.clone().requires_grad_(True)
    boxes = BodyBoxes(center, half, fitted.rotation)
    pts = sample_box_points(boxes, 256, seed=1)
    assert pts.shape == (2, 256, 3)
    assert torch.equal(pts, sample_box_points(boxes, 256, seed=1))
    for b in (UPPER, LOWER):
        assert points_in_boxes(pts[b], boxes)[:, b].all()
    pts[..., 1].sum().backward()
    assert center.grad is not None and half.grad is not None
    assert torch.allclose(center.grad[..., 1], torch.full((2,), 256.0, dtype=torch.float64))
    assert half.grad.abs().sum() > 0


def test_box_signed_distance() -> None:
    boxes = BodyBoxes(
        center=torch.tensor([[0.0, 1.0, 0.0], [5.0, 0.0, 0.0]]),
        half_extents=torch.tensor([[0.5, 1.0, 0.25], [1.0, 1.0, 1.0]]),
        rotation=torch.eye(3).expand(2, 3, 3),
    )
    pts = torch.tensor([[0.0, 1.0, 0.0], [1.5, 1.0, 0.0], [0.0, 1.0, 0.1], [7.0, 2.0, 0.0]])
    d = box_signed_distance(pts, boxes)
    assert torch.allclose(d[:3, 0], torch.tensor([-0.25, 1.0, -0.15]))
    assert torch.allclose(d[1:, 1], torch.tensor([2.5, 4.0, math.sqrt(2.0)]))


def test_the_parsed_body_is_kept_in_the_cache_and_a_damaged_copy_is_parsed_again(tmp_path):
    from dataclasses import asdict

    from models.body.rig import load_body_data, parse_body

    fresh = asdict(parse_body(BODY_DIR))
    first = load_body_data(BODY_DIR, tmp_path)
    (cached,) = tmp_path.glob("body-*.npz")
    second = load_body_data(BODY_DIR, tmp_path)
    for data in (first, second):
        for k, v in asdict(data).items():
            assert np.array_equal(np.asarray(v), np.asarray(fresh[k])), k
            assert np.asarray(v).dtype == np.asarray(fresh[k]).dtype, k
    cached.write_bytes(b"not a zip")
    again = load_body_data(BODY_DIR, tmp_path)
    assert np.array_equal(again.rest_vertices, fresh["rest_vertices"])
    assert cached.read_bytes()[:2] == b"PK"  # rewritten


def test_the_metrics_world_vertices_are_the_skin_moved_to_the_world(body: BodyModel) -> None:
    """`skinned_world_vertices` moves the joints to the world before the skinning: the same
    vertices as skinning in the canonical frame and moving every vertex, to float32 rounding,
    frame-major and contiguous (the report reads them as (F x V, 3) rows)."""
    from models.frame import Frame
    from models.skinned_metrics import skinned_world_vertices

    gen = torch.Generator().manual_seed(3)
    axis = torch.randn(30, NUM_JOINTS, 3, generator=gen) * 0.4
    rot6d = matrix_to_6d(axis_angle_to_matrix(axis)).float()
    root = torch.randn(30, 3, generator=gen) * 0.5 + torch.tensor([0.0, 0.9, 0.0])
    offsets = torch.as_tensor(body.rest_offsets, dtype=torch.float32)
    frame = Frame(origin=(7.5, 0.02, -3.25), yaw=2.1)
    got = skinned_world_vertices(body, frame, rot6d, root, offsets)
    want = frame.to_world_torch(body.skin(rot6d, root, offsets))
    assert got.shape == (30, body.num_vertices, 3) and got.is_contiguous()
    assert (got - want).abs().max().item() < 1e-5
    # a frame that matters: the world vertices are not the canonical ones
    assert (got - body.skin(rot6d, root, offsets)).abs().max().item() > 1.0
