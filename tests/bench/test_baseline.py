"""The non-learned baseline: analytic two-bone IK and a walk-and-reach on an open floor."""

import numpy as np
import pytest
import torch

from bench.baseline import _ARM, _fk, find_walk_cycle, reach_motion, two_bone_ik
from models.environment import BoxEnvironment
from models.kinematics import local_from_global
from models.rotations import sixd_to_matrix
from models.skeleton import FEET, JOINT_INDEX
from models.startpose import load_start_pose


def _standing(dataset, height: float = 0.9):
    rot6d = torch.tensor(load_start_pose()["rotations_6d"])
    off = np.asarray(dataset.offsets[0], dtype=np.float64)
    return rot6d, np.array([0.0, height, 0.0]), off


def test_two_bone_ik_puts_the_wrist_on_every_reachable_target(dataset):
    rot6d, root, off = _standing(dataset)
    rot = sixd_to_matrix(rot6d).double().numpy()[None].repeat(50, 0)
    pos, glob = _fk(rot, root[None].repeat(50, 0), off)
    rng = np.random.default_rng(0)
    a = pos[:, _ARM[0]]
    lab = np.linalg.norm(pos[:, _ARM[1]] - a, axis=-1)
    lcb = np.linalg.norm(pos[:, _ARM[2]] - pos[:, _ARM[1]], axis=-1)
    d = rng.uniform(np.abs(lab - lcb) + 0.02, lab + lcb - 0.01)
    target = a + d[:, None] * (v := rng.normal(size=(50, 3))) / np.linalg.norm(v, axis=1)[:, None]
    new = local_from_global(torch.from_numpy(two_bone_ik(glob, pos, _ARM, target))).numpy()
    p2, _ = _fk(new, root[None].repeat(50, 0), off)
    assert np.linalg.norm(p2[:, _ARM[2]] - target, axis=-1).max() < 1e-3
    others = [j for j in range(22) if j not in (_ARM[1], _ARM[2])]
    assert np.abs(p2[:, others] - pos[:, others]).max() < 1e-6  # only the arm moved
    far = a + np.array([2.0, 0.0, 0.0])  # out of reach: the arm points at it, fully stretched
    new = local_from_global(torch.from_numpy(two_bone_ik(glob, pos, _ARM, far))).numpy()
    p3, _ = _fk(new, root[None].repeat(50, 0), off)
    reach = p3[:, _ARM[2]] - a
    assert np.allclose(reach / np.linalg.norm(reach, axis=1)[:, None], [1, 0, 0], atol=1e-3)


def test_baseline_walks_to_a_goal_across_an_open_floor_and_reaches_it(dataset):
    cycle = find_walk_cycle(dataset)
    assert 24 <= len(cycle.rot) <= 48 and 0.9 < cycle.stride_m / len(cycle.rot) * 30 < 1.8
    env = BoxEnvironment(np.array([[1.0, 0.4, 2.0, 0.3, 0.4, 0.3, 0.0]]))  # one box aside
    rot6d, root, off = _standing(dataset)
    p0, _ = _fk(sixd_to_matrix(rot6d).double().numpy()[None], root[None], off)
    root = root - np.array([0.0, p0[0, list(FEET), 1].min() - 0.03, 0.0])  # on the floor
    goal = np.array([0.0, 1.1, 2.5])
    rot, rt = reach_motion(env, cycle, rot6d.numpy(), root, off, goal, 120)
    pos, _ = _fk(rot, rt, off)
    wrist = pos[:, JOINT_INDEX["right_wrist"]]
    assert np.linalg.norm(wrist[-1] - goal) < 0.05
    assert rt[-1, 2] > 1.5  # it walked there
    feet = pos[:, list(FEET), 1].min(1)
    assert np.abs(feet - feet[0]).max() < 1e-6  # the lowest foot stays on the floor
    speed = np.linalg.norm(np.diff(rt[:, [0, 2]], axis=0), axis=1) * 30
    assert speed.max() < 2.5


@pytest.mark.parametrize("cm", [1, 10])
def test_noise_moves_the_fid_features(cm):
    from models.fid.encoder import EncoderConfig, MotionAutoencoder, motion_features

    rng = np.random.default_rng(0)
    t = np.arange(120) / 30.0
    pos = np.zeros((1, 120, 22, 3))
    pos[..., 2] = 1.2 * t[None, :, None]
    pos[..., 1] = np.linspace(0.0, 1.6, 22)[None, None]
    pos[..., 0] = np.linspace(-0.2, 0.2, 22)[None, None]
    feats = motion_features(torch.tensor(pos))
    assert feats.shape == (1, 119, 134)
    noisy = motion_features(torch.tensor(pos + rng.normal(0, cm / 100, pos.shape)))
    assert (noisy - feats).abs().mean() > 0.1 * cm  # velocities amplify the noise
    z = MotionAutoencoder(EncoderConfig()).embed(torch.tensor(pos))
    assert z.shape == (1, 32) and torch.isfinite(z).all()
