import numpy as np
import roma
import torch

from models.kinematics import (
    ancestors,
    canonicalize,
    facing_yaw,
    fk,
    fk_6d,
    fk_subset,
    local_from_global,
)
from models.rotations import (
    axis_angle_to_matrix,
    matrix_to_6d,
    matrix_to_quat,
    quat_to_matrix,
    sixd_to_matrix,
    yaw_matrix,
)
from models.skeleton import NUM_JOINTS, PARENTS, canonical_directions, rest_positions


def _offsets() -> torch.Tensor:
    d = canonical_directions() * 0.2
    return torch.from_numpy(d)


def test_6d_matrix_quat_round_trips():
    g = torch.Generator().manual_seed(0)
    r = roma.random_rotmat(64, generator=g).double()
    assert torch.allclose(sixd_to_matrix(matrix_to_6d(r)), r, atol=1e-10)
    assert torch.allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-10)
    # 6D of a non-orthonormal pair still gives a rotation
    m = sixd_to_matrix(torch.randn(10, 6, generator=g).double())
    assert torch.allclose(
        m @ m.transpose(-1, -2), torch.eye(3, dtype=m.dtype).expand(10, 3, 3), atol=1e-10
    )
    assert torch.allclose(torch.linalg.det(m), torch.ones(10, dtype=m.dtype))


def test_the_own_conversions_equal_romas():
    """sixd_to_matrix and axis_angle_to_matrix are written out (roma's import costs 1.4 s): the
    same results as roma's, values and gradients, small angles included."""
    g = torch.Generator().manual_seed(1)
    d6 = torch.randn(50, 6, generator=g, dtype=torch.float64)
    ref = roma.special_gramschmidt(d6.reshape(50, 2, 3).transpose(-1, -2))
    assert torch.allclose(sixd_to_matrix(d6), ref, atol=1e-12)
    v = torch.cat([torch.randn(50, 3, generator=g), torch.randn(5, 3, generator=g) * 1e-8])
    v = v.double().requires_grad_(True)
    ours, theirs = axis_angle_to_matrix(v), roma.rotvec_to_rotmat(v)
    assert torch.allclose(ours, theirs, atol=1e-12)
    (g1,) = torch.autograd.grad(ours.sum(), v)
    (g2,) = torch.autograd.grad(roma.rotvec_to_rotmat(v).sum(), v)
    assert torch.isfinite(g1).all() and torch.allclose(g1[:50], g2[:50], atol=1e-9)
    assert yaw_matrix(torch.tensor(0.5)).shape == (3, 3)


def test_fk_identity_is_rest_pose():
    off = _offsets()
    rot = torch.eye(3, dtype=off.dtype).expand(NUM_JOINTS, 3, 3)
    pos, glob = fk(rot, torch.zeros(3, dtype=off.dtype), off)
    assert np.allclose(pos.numpy(), rest_positions(off.numpy()))
    assert torch.allclose(glob, rot)


def test_fk_batched_and_differentiable():
    g = torch.Generator().manual_seed(1)
    d6 = matrix_to_6d(roma.random_rotmat((2, 5, NUM_JOINTS), generator=g)).double()
    d6.requires_grad_(True)
    root = torch.zeros(2, 5, 3, dtype=torch.float64)
    pos, _ = fk_6d(d6, root, _offsets())
    assert pos.shape == (2, 5, NUM_JOINTS, 3)
    pos[..., 21, :].sum().backward()
    assert d6.grad is not None and d6.grad.abs().sum() > 0
    # bones keep their lengths
    off_len = _offsets().norm(dim=-1)
    from models.skeleton import PARENTS

    for j, p in enumerate(PARENTS):
        if p >= 0:
            assert torch.allclose(
                (pos[..., j, :] - pos[..., p, :]).norm(dim=-1), off_len[j].expand(2, 5), atol=1e-9
            )


def test_fk_is_the_parent_recursion_for_any_batch_shape_and_subset():
    """p_j = p_parent + G_parent o_j, G_j = G_parent R_j, written out per frame, against fk
    and fk_subset for unbatched, batched and broadcast inputs (a shared root, offsets per
    sample), values and gradients."""
    g = torch.Generator().manual_seed(2)

    def recursion(rot, root, off):  # (J, 3, 3), (3,), (J, 3) one frame
        pos, glob = [root], [rot[0]]
        for j in range(1, NUM_JOINTS):
            p = PARENTS[j]
            glob.append(glob[p] @ rot[j])
            pos.append(pos[p] + glob[p] @ off[j])
        return torch.stack(pos), torch.stack(glob)

    for batch in ((), (7,), (2, 5)):
        rot = roma.random_rotmat((*batch, NUM_JOINTS), generator=g).double()
        root = torch.randn(*batch, 3, generator=g, dtype=torch.float64)
        per = batch[:1] + (1,) * (len(batch) - 1)  # one body per sample, shared by its frames
        off = _offsets() * (1 + torch.rand(*per, NUM_JOINTS, 1, generator=g).double())
        pos, glob = fk(rot.requires_grad_(True), root, off)
        flat = rot.reshape(-1, NUM_JOINTS, 3, 3)
        roots, offs = (
            root.reshape(-1, 3),
            off.expand(*batch, NUM_JOINTS, 3).reshape(-1, NUM_JOINTS, 3),
        )
        for i in range(flat.shape[0]):
            ref_p, ref_g = recursion(flat[i], roots[i], offs[i])
            assert torch.allclose(pos.reshape(-1, NUM_JOINTS, 3)[i], ref_p, atol=1e-12)
            assert torch.allclose(glob.reshape(-1, NUM_JOINTS, 3, 3)[i], ref_g, atol=1e-12)
        legs = ancestors([10, 11])
        sub_p, sub_g = fk_subset(rot, root, off, legs)
        assert torch.equal(sub_p, pos[..., legs, :]) and torch.equal(sub_g, glob[..., legs, :, :])
        (a,) = torch.autograd.grad(sub_p.sum(), rot, retain_graph=True)
        (b,) = torch.autograd.grad(pos[..., legs, :].sum(), rot)
        assert torch.allclose(a, b, atol=1e-12)
    shared = fk(rot, torch.zeros(3, dtype=rot.dtype), off)[0]  # one root for every frame
    assert torch.allclose(shared, fk(rot, torch.zeros(2, 5, 3, dtype=rot.dtype), off)[0])


def test_local_from_global_inverts_fk():
    g = torch.Generator().manual_seed(2)
    loc = roma.random_rotmat((4, NUM_JOINTS), generator=g).double()
    _, glob = fk(loc, torch.zeros(4, 3, dtype=torch.float64), _offsets())
    assert torch.allclose(local_from_global(glob), loc, atol=1e-6)


def test_canonicalize_puts_root_at_origin_facing_plus_z():
    g = torch.Generator().manual_seed(3)
    rot = roma.random_rotmat((3, 10, NUM_JOINTS), generator=g).double()
    rot[:, :, 0] = yaw_matrix(torch.tensor([0.7, -2.0, 3.0], dtype=torch.float64))[:, None]
    root = torch.randn(3, 10, 3, generator=g, dtype=torch.float64)
    new_rot, new_root, yaw, _shift = canonicalize(rot, root)
    assert torch.allclose(
        new_root[:, 0, [0, 2]], torch.zeros(3, 2, dtype=torch.float64), atol=1e-10
    )
    assert torch.allclose(new_root[:, 0, 1], root[:, 0, 1])
    assert torch.allclose(
        facing_yaw(new_rot[:, 0, 0]), torch.zeros(3, dtype=torch.float64), atol=1e-9
    )
    assert torch.allclose(yaw, torch.tensor([0.7, -2.0, 3.0], dtype=torch.float64))
    # joint positions are moved rigidly
    p0, _ = fk(rot, root, _offsets())
    p1, _ = fk(new_rot, new_root, _offsets())
    d0 = (p0[:, :, 21] - p0[:, :, 0]).norm(dim=-1)
    d1 = (p1[:, :, 21] - p1[:, :, 0]).norm(dim=-1)
    assert torch.allclose(d0, d1)
