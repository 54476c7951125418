"""Training windows: shapes, canonical frame, mirroring, yaw augmentation, feature stats."""

import numpy as np
import torch

from models.data.windows import WindowSampler, feature_stats, mirror, rotate_yaw
from models.kinematics import facing_yaw, fk
from models.rotations import sixd_to_matrix


def test_windows_are_canonical_and_consistent(dataset):
    s = WindowSampler(dataset, "train", mirror_prob=0.0)
    b = s.sample(8, torch.Generator().manual_seed(0))
    assert b["rot6d"].shape == (8, 120, 22, 6) and b["contacts"].shape == (8, 120, 4)
    assert b["shape"].shape == (8, 10)
    assert torch.allclose(b["root"][:, 0, [0, 2]], torch.zeros(8, 2), atol=1e-5)
    yaw = facing_yaw(sixd_to_matrix(b["rot6d"][:, 0, 0]))
    assert torch.allclose(yaw, torch.zeros(8), atol=1e-4)
    pos, _ = fk(sixd_to_matrix(b["rot6d"]), b["root"], b["offsets"][:, None])
    assert torch.allclose(pos, b["positions"], atol=1e-5)


def test_mirroring_mirrors_the_forward_kinematics(dataset):
    s = WindowSampler(dataset, "train", mirror_prob=0.0)
    b = s.sample(4, torch.Generator().manual_seed(1))
    rot = sixd_to_matrix(b["rot6d"]).double()
    root, off = b["root"].double(), b["offsets"].double()
    rm, tm, om, cm = mirror(rot, root, off, b["contacts"])
    p, _ = fk(rot, root, off[:, None])
    pm, _ = fk(rm, tm, om[:, None])
    from models.skeleton import MIRROR

    expected = p[..., list(MIRROR), :] * torch.tensor([-1.0, 1.0, 1.0], dtype=p.dtype)
    assert torch.allclose(pm, expected, atol=1e-9)
    assert torch.equal(cm[..., 0], b["contacts"][..., 1])
    rmm, _tmm, omm, _ = mirror(rm, tm, om)
    assert torch.allclose(rmm, rot, atol=1e-12) and torch.allclose(omm, off)


def test_yaw_augmentation_rotates_rigidly(dataset):
    s = WindowSampler(dataset, "train", mirror_prob=0.0)
    b = s.sample(3, torch.Generator().manual_seed(2))
    rot, root = sixd_to_matrix(b["rot6d"]), b["root"]
    yaw = torch.tensor([0.5, -1.0, 3.0])
    r2, t2 = rotate_yaw(rot, root, yaw)
    p1, _ = fk(rot, root, b["offsets"][:, None])
    p2, _ = fk(r2, t2, b["offsets"][:, None])
    assert torch.allclose(p1[..., 1], p2[..., 1], atol=1e-5)  # heights unchanged
    d1 = (p1[..., 21, :] - p1[..., 0, :]).norm(dim=-1)
    d2 = (p2[..., 21, :] - p2[..., 0, :]).norm(dim=-1)
    assert torch.allclose(d1, d2, atol=1e-5)
    assert torch.allclose(facing_yaw(r2[:, 0, 0]), yaw, atol=1e-4)


def test_feature_stats_cover_every_feature(dataset):
    stats = feature_stats(dataset, "val")
    assert stats["rot6d"]["mean"].shape == (22 * 6,)
    assert stats["root"]["std"].shape == (3,)
    assert (stats["positions"]["std"] > 0).all()
    # contacts are a probability
    assert ((stats["contacts"]["mean"] >= 0) & (stats["contacts"]["mean"] <= 1)).all()


def test_contacts_alternate_while_walking(dataset):
    c = [m["name"] for m in dataset.clips].index("02_01")
    con = np.asarray(dataset.clip_arrays(c)["contacts"])
    left, right = con[:, 0], con[:, 1]
    assert 0.2 < left.mean() < 0.8 and 0.2 < right.mean() < 0.8
    assert (left & ~right).any() and (right & ~left).any()
