"""Stage 2's corrections on x_0: key-joint projection (IK, foot lock, floor) and the body-scene
collision push."""

import numpy as np
import torch

from models.body.model import load_body
from models.environment import BoxEnvironment, Frame
from models.kinematics import fk
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.settings import get_settings
from models.skeleton import FEET, FLOOR_CLEARANCE_M, JOINT_INDEX
from models.stage2.collision import BodyCollision, CollisionConfig, _Watched
from models.stage2.projection import ProjectionConfig, foot_anchors, project
from tests.data import needs_body

pytestmark = needs_body

WRIST = JOINT_INDEX["right_wrist"]


def _standing(frames: int = 12):
    body = load_body(get_settings().body_dir)
    off = torch.as_tensor(body.rest_offsets, dtype=torch.float32)
    rot6d = matrix_to_6d(torch.eye(3).expand(1, frames, 22, 3, 3).clone())
    root = torch.as_tensor(body.rest_root_translation, dtype=torch.float32).expand(1, frames, 3)
    return body, rot6d, root.clone(), off


def _through_the_hips():
    """The standing body over 8 frames, its joint positions, and a slab 4 cm deep into the
    body's front at hip height in every frame (the push leaves frame 0, the start, as is)."""
    body, rot6d, root, off = _standing(8)
    pos, _ = fk(sixd_to_matrix(rot6d), root, off)
    hip = pos[0, 0, 0].numpy()
    env = BoxEnvironment(np.array([[hip[0], hip[1], hip[2] + 0.16, 0.5, 0.15, 0.1, 0.0]]))
    return body, rot6d, root, off, pos, env


def test_foot_anchors_hold_the_first_contact_position_per_segment():
    x = torch.arange(6, dtype=torch.float32)
    ankle = torch.stack([x, torch.full_like(x, 0.1), -x], dim=-1)[None, :, None]  # (1, 6, 1, 3)
    on = torch.tensor([0, 1, 1, 0, 1, 1], dtype=torch.bool)[None, :, None]
    a = foot_anchors(ankle, on)[0, :, 0]
    assert a[1:3, 0].tolist() == [1.0, 1.0] and a[4:6, 0].tolist() == [4.0, 4.0]
    assert a[1:3, 2].tolist() == [-1.0, -1.0]
    assert torch.allclose(a[:, 1], ankle[0, :, 0, 1])  # the height is not locked


def _rot(rotvecs: torch.Tensor) -> torch.Tensor:
    from models.rotations import axis_angle_to_matrix

    return matrix_to_6d(axis_angle_to_matrix(rotvecs))


def test_projection_puts_the_wrist_on_target_and_locks_a_planted_foot():
    _, rot6d, root, off = _standing()
    n = rot6d.shape[1]
    pos, _ = fk(torch.eye(3).expand(1, n, 22, 3, 3), root, off)
    rise = torch.linspace(0, 0.2, n)[None, :, None, None] * torch.tensor([0.5, 0.8, 0.3])
    wrist_t = pos[:, :, [WRIST]] + rise  # a wrist path rising forward
    targets = torch.cat([pos[:, :, [0]], wrist_t], dim=2)
    bad = rot6d.clone()  # the left leg swings forward: the planted ankle slides
    swing = torch.stack([torch.linspace(0, 0.25, n), torch.zeros(n), torch.zeros(n)], -1)
    bad[0, :, JOINT_INDEX["left_hip"]] = _rot(swing)
    contacts = torch.zeros(1, n, 4)
    contacts[:, :, 0] = 1.0  # the left ankle is planted all along
    out = project(
        bad, root, off, targets, ("pelvis", "right_wrist"), contacts, ProjectionConfig(iters=15)
    )
    p_bad, _ = fk(sixd_to_matrix(bad), root, off)
    p2, _ = fk(sixd_to_matrix(out), root, off)
    assert (p2[0, :, WRIST] - wrist_t[0, :, 0]).norm(dim=-1).max() < 0.01
    slide_before = (p_bad[0, :, FEET[0], [0, 2]] - p_bad[0, 0, FEET[0], [0, 2]]).norm(dim=-1)
    slide_after = (p2[0, :, FEET[0], [0, 2]] - p2[0, 0, FEET[0], [0, 2]]).norm(dim=-1)
    assert slide_before.max() > 0.1 and slide_after.max() < 0.02
    # without contact channels there is no lock
    free = project(
        bad, root, off, targets, ("pelvis", "right_wrist"), None, ProjectionConfig(iters=15)
    )
    p3, _ = fk(sixd_to_matrix(free), root, off)
    assert (p3[0, :, FEET[0], [0, 2]] - p3[0, 0, FEET[0], [0, 2]]).norm(dim=-1).max() > 0.1


def test_projection_lifts_feet_that_went_through_the_floor():
    _, rot6d, root, off = _standing(4)
    bent = rot6d.clone()  # knees bent, as a crouch
    for side in ("left", "right"):
        bent[0, :, JOINT_INDEX[f"{side}_hip"]] = _rot(torch.tensor([-0.5, 0.0, 0.0]))
        bent[0, :, JOINT_INDEX[f"{side}_knee"]] = _rot(torch.tensor([1.0, 0.0, 0.0]))
    low = root.clone()
    p0, _ = fk(sixd_to_matrix(bent), low, off)
    low[..., 1] -= float(p0[0, 0, FEET[2], 1]) + 0.05  # the toes 5 cm below the floor
    p_bad, _ = fk(sixd_to_matrix(bent), low, off)
    assert p_bad[0, :, list(FEET), 1].min() < -0.04
    out = project(bent, low, off, p_bad[:, :, [0]], ("pelvis",), None, ProjectionConfig(iters=40))
    p2, _ = fk(sixd_to_matrix(out), low, off)
    for k, j in enumerate(FEET):  # from 5 cm below to (almost) the clearance
        assert p2[0, :, j, 1].min() > FLOOR_CLEARANCE_M[k] - 0.015


def test_the_collision_push_moves_the_body_out_of_a_box_and_keeps_the_wrist():
    body, rot6d, root, off = _standing(4)
    pos, _ = fk(torch.eye(3).expand(1, 4, 22, 3, 3), root, off)
    elbow = pos[0, 0, JOINT_INDEX["left_elbow"]].numpy()
    # a thin slab through the left upper arm
    env = BoxEnvironment(np.array([[elbow[0] + 0.1, elbow[1], elbow[2], 0.06, 0.3, 0.3, 0.0]]))
    coll = BodyCollision(
        env,
        Frame((0.0, 0.0, 0.0), 0.0),
        body,
        body.sample_surface_points(1024, seed=3),
        # the push alone, with the tracking weight it had before its smoothness term was
        # raised (the default 3 holds the wrist against that term, and resists the push more)
        CollisionConfig(iters=30, lr=0.05, w_track=1.0),
    )
    targets = pos[:, :, [0, WRIST]]
    before = coll.penalty(rot6d, root, off)
    out, _ = coll.push(rot6d, root, off, targets, ("pelvis", "right_wrist"))
    after = coll.penalty(out, root, off)
    assert float(before) > 0 and float(after) < 0.25 * float(before)
    p2, _ = fk(sixd_to_matrix(out), root, off)
    assert (p2[0, :, WRIST] - pos[0, :, WRIST]).norm(dim=-1).max() < 0.05  # IK restores it


def test_the_collision_push_leaves_frames_far_from_the_scene_untouched():
    body, rot6d, root, off = _standing(6)
    root = root.clone()
    root[0, 3:, 0] += 3.0  # the last three frames stand 3 m away from the slab
    pos, _ = fk(sixd_to_matrix(rot6d), root, off)
    elbow = pos[0, 0, JOINT_INDEX["left_elbow"]].numpy()
    env = BoxEnvironment(np.array([[elbow[0] + 0.1, elbow[1], elbow[2], 0.06, 0.3, 0.3, 0.0]]))
    coll = BodyCollision(
        env,
        Frame((0.0, 0.0, 0.0), 0.0),
        body,
        body.sample_surface_points(1024, seed=3),
        CollisionConfig(iters=10, lr=0.05),
    )
    # the far frames' feet are within centimetres of the floor: standing, not near the scene
    assert coll.near_frames(rot6d, root, off).tolist() == [0, 1, 2]
    out, _ = coll.push(rot6d, root, off, pos[:, :, [WRIST]], ("right_wrist",))
    assert torch.equal(out[:, 3:], rot6d[:, 3:])
    assert not torch.equal(out[:, :3], rot6d[:, :3])
    clear, _ = coll.push(rot6d[:, 3:], root[:, 3:], off, pos[:, 3:, [WRIST]], ("right_wrist",))
    assert torch.equal(clear, rot6d[:, 3:])  # nothing near: returned as is


def test_the_smoothness_term_spreads_the_push_over_neighbouring_frames():
    body, rot6d, root, off = _standing(8)
    root = root.clone()
    root[0, 4, 0] -= 0.08  # frame 4 stands 8 cm off: its arm crosses the slab elsewhere
    pos, _ = fk(sixd_to_matrix(rot6d), root, off)
    elbow = pos[0, 0, JOINT_INDEX["left_elbow"]].numpy()
    env = BoxEnvironment(np.array([[elbow[0] + 0.1, elbow[1], elbow[2], 0.06, 0.3, 0.3, 0.0]]))
    samples = body.sample_surface_points(1024, seed=3)

    def change(w_smooth: float) -> torch.Tensor:
        coll = BodyCollision(
            env,
            Frame((0.0, 0.0, 0.0), 0.0),
            body,
            samples,
            CollisionConfig(iters=30, lr=0.05, w_smooth=w_smooth),
        )
        out, _ = coll.push(rot6d, root, off, pos[:, :, [WRIST]], ("right_wrist",))
        assert float(coll.penalty(out, root, off)) < 0.5 * float(coll.penalty(rot6d, root, off))
        return (out - rot6d)[0]

    def jerk(d: torch.Tensor) -> float:  # squared second difference in time
        return float((d[2:] - 2 * d[1:-1] + d[:-2]).square().sum())

    rough, smooth = change(0.0), change(10.0)
    assert jerk(smooth) < 0.5 * jerk(rough)


def test_the_final_push_steps_the_body_back_out_of_a_slab_through_its_hips():
    """A slab through the pelvis cannot be left by bending: on the last step the root moves
    back horizontally (not up), frame 0 stays, and the wrist keeps its key joint."""
    body, rot6d, root, off, pos, env = _through_the_hips()
    samples = body.sample_surface_points(1024, seed=3)
    targets = pos[:, :, [0, WRIST]]

    def pushed(root_lr: float):
        coll = BodyCollision(
            env, Frame((0.0, 0.0, 0.0), 0.0), body, samples, CollisionConfig(root_lr=root_lr)
        )
        out, out_root = coll.push(rot6d, root, off, targets, ("pelvis", "right_wrist"), True)
        return coll, out, out_root

    coll, still, kept = pushed(0.0)
    assert torch.equal(kept, root)
    coll, out, moved = pushed(0.01)
    before = float(coll.penalty(rot6d, root, off))
    assert before > 0
    assert float(coll.penalty(out, moved, off)) < 0.5 * float(coll.penalty(still, root, off))
    assert torch.equal(moved[:, 0], root[:, 0])  # the start pose stays
    assert torch.equal(moved[..., 1], root[..., 1])  # no rising: x and z only
    assert float(moved[0, -1, 2] - root[0, -1, 2]) < -0.01  # back, away from the slab
    p2, _ = fk(sixd_to_matrix(out), moved, off)
    assert (p2[0, :, WRIST] - pos[0, :, WRIST]).norm(dim=-1).max() < 0.05


def test_each_sample_is_pushed_on_its_own_frames_whatever_the_batch_holds():
    """A batch of two samples, one clear of the slab: the colliding one moves as it does
    alone (to float rounding), the clear one not at all (it used to be optimized on the
    other's frames, and every term averaged over their union)."""
    body, rot6d, root, off, pos, env = _through_the_hips()
    clear = root.clone()
    clear[..., 2] -= 1.0  # a metre back: nothing near
    rot2, root2 = rot6d.expand(2, -1, -1, -1), torch.cat([root, clear])
    targets = pos[:, :, [0, WRIST]]
    targets2 = torch.cat([targets, targets - torch.tensor([0.0, 0.0, 1.0])])
    coll = BodyCollision(
        env, Frame((0.0, 0.0, 0.0), 0.0), body, body.sample_surface_points(1024, seed=3)
    )
    for final in (False, True):
        alone, alone_root = coll.push(rot6d, root, off, targets, ("pelvis", "right_wrist"), final)
        both, both_root = coll.push(rot2, root2, off, targets2, ("pelvis", "right_wrist"), final)
        assert (alone - rot6d).abs().max() > 1e-3  # it did move
        assert torch.allclose(both[0], alone[0], atol=1e-5)
        assert torch.allclose(both_root[0], alone_root[0], atol=1e-5)
        assert torch.equal(both[1], rot2[1]) and torch.equal(both_root[1], root2[1])


def test_the_push_queries_the_sdf_near_the_scene_only_and_gets_what_querying_all_gets():
    """The push's SDF is queried at the samples within margin + `watch_m` of the scene
    (`_Watched`): the motion and root it returns are those of querying every sample, in the
    final push whose root steps back (the samples move, the watched set is chosen again)."""
    body, rot6d, root, off, pos, env = _through_the_hips()
    samples = body.sample_surface_points(1024, seed=3)
    targets = pos[:, :, [0, WRIST]]
    calls = []

    def pushed(watch_m: float):
        coll = BodyCollision(
            env, Frame((0.0, 0.0, 0.0), 0.0), body, samples, CollisionConfig(watch_m=watch_m)
        )
        sdf = env.sdf
        env.sdf = lambda p: calls.append(p.reshape(-1, 3).shape[0]) or sdf(p)
        try:
            return coll.push(rot6d, root, off, targets, ("pelvis", "right_wrist"), True)
        finally:
            env.sdf = sdf

    every = pushed(1e9)
    n_all = max(calls)
    calls.clear()
    out, out_root = pushed(CollisionConfig().watch_m)
    assert torch.equal(out, every[0]) and torch.equal(out_root, every[1])
    assert not torch.equal(out_root, root)  # the root did step back
    chosen = [n for n in calls if n == n_all]  # the near mask's and the watch's full queries
    watched = [n for n in calls if n < n_all]
    # the floor is part of this SDF: the feet are watched too, about half of the body here
    assert len(watched) == CollisionConfig().final_iters and max(watched) < 0.6 * n_all
    assert len(chosen) < len(watched)


def test_a_watched_set_is_chosen_again_once_a_left_out_point_may_have_come_near():
    env = BoxEnvironment(np.array([[0.0, 1.0, 0.0, 0.1, 0.1, 0.1, 0.0]]))  # x in [-0.1, 0.1]
    watched = _Watched(env, margin=0.02, watch=0.2, slope=2.0)
    far = torch.tensor([[0.6, 1.0, 0.0], [0.15, 1.0, 0.0]])  # SDF 0.5 and 0.05
    assert watched.update(far).tolist() == [1]  # the near one
    # the far one may move (0.5 - 0.02) / 2 = 0.24 before it could be within the margin
    assert watched.update(far - torch.tensor([0.2, 0.0, 0.0])).tolist() == [1]
    moved = far - torch.tensor([0.3, 0.0, 0.0])  # 0.3 >= 0.24: chosen again, now near
    assert watched.update(moved).tolist() == [0, 1]


def test_the_push_stops_at_an_iterate_clear_of_the_scene_with_its_key_joints_on_target():
    """A slab 6 cm in front of a standing body (its frames near the scene, no sample within
    the margin): with the wrist 5 mm off its key joint the push returns the motion as it is
    (`stop_when_clear`); with the rule off, or the wrist 3 cm off, the tracking term moves it
    (and then the wrist ends nearer its key joint)."""
    body, rot6d, root, off = _standing(4)
    pos, _ = fk(sixd_to_matrix(rot6d), root, off)
    front = float(body.skin(rot6d, root, off)[..., 2].max())
    env = BoxEnvironment(np.array([[0.0, 1.0, front + 0.06 + 0.05, 1.0, 1.0, 0.05, 0.0]]))
    samples = body.sample_surface_points(1024, seed=3)

    def push(offset_m: float, stop: bool):
        coll = BodyCollision(
            env,
            Frame((0.0, 0.0, 0.0), 0.0),
            body,
            samples,
            CollisionConfig(iters=12, stop_when_clear=stop),
        )
        assert coll.near_frames(rot6d, root, off).tolist() == [0, 1, 2, 3]
        assert float(coll.penalty(rot6d, root, off)) == 0.0
        targets = pos[:, :, [WRIST]] + torch.tensor([offset_m, 0.0, 0.0])
        out, _ = coll.push(rot6d, root, off, targets, ("right_wrist",))
        wrist = fk(sixd_to_matrix(out), root, off)[0][:, :, WRIST]
        return out, float((wrist - targets[:, :, 0]).norm(dim=-1).max())

    assert torch.equal(push(0.005, True)[0], rot6d)
    assert not torch.equal(push(0.005, False)[0], rot6d)
    moved, miss = push(0.03, True)
    assert not torch.equal(moved, rot6d) and miss < 0.03
