"""Forward kinematics and canonicalization in torch, batched and differentiable.

Local rotations are relative to the parent joint's frame; a joint's position is its parent's
position plus the parent's global rotation applied to the joint's rest offset.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from models.rotations import sixd_to_matrix, yaw_matrix
from models.skeleton import JOINT_INDEX, PARENTS


def fk(
    local_rot: torch.Tensor, root_translation: torch.Tensor, offsets: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward kinematics.

    local_rot: (..., J, 3, 3); root_translation: (..., 3); offsets: (J, 3) or broadcastable to
    (..., J, 3). Returns global positions (..., J, 3) and global rotations (..., J, 3, 3).
    """
    return fk_subset(local_rot, root_translation, offsets, list(range(local_rot.shape[-3])))


def ancestors(joints: Sequence[int]) -> list[int]:
    """`joints` and every ancestor, sorted: the joints `fk_subset` must compute for them."""
    out = set()
    for j in joints:
        while j >= 0:
            out.add(j)
            j = PARENTS[j]
    return sorted(out)


def fk_subset(
    local_rot: torch.Tensor,
    root_translation: torch.Tensor,
    offsets: torch.Tensor,
    joints: list[int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """`fk` of `joints` only (sorted, the root and every ancestor included): positions
    (..., len(joints), 3) and global rotations in that order. IK on the legs needs 9 of the
    22 joints: the same arithmetic for those, none for the rest.

    The batch dimensions are flattened into one and every joint's slices taken by one
    `unbind`, so each joint costs two `bmm`s and an add: a broadcasting `matmul` on (..., 3,
    3) folds its batch and slices every operand anew on each call, and at these sizes those
    views cost more than the products (the same `bmm` kernel either way, so the same bits,
    forward and backward)."""
    at = {j: i for i, j in enumerate(joints)}
    batch = local_rot.shape[:-3]
    n_j, b = local_rot.shape[-3], batch.numel()
    rots = local_rot.reshape(b, n_j, 3, 3).unbind(1)
    offs = offsets.to(local_rot.dtype).expand(*batch, n_j, 3).reshape(b, n_j, 3, 1).unbind(1)
    glob_r: list[torch.Tensor] = []
    glob_p: list[torch.Tensor] = []
    for j in joints:
        p = PARENTS[j]
        if p < 0:
            glob_r.append(rots[j])
            glob_p.append(root_translation.expand(*batch, 3).reshape(b, 3))
        else:
            gr = glob_r[at[p]]
            glob_r.append(torch.bmm(gr, rots[j]))
            glob_p.append(glob_p[at[p]] + torch.bmm(gr, offs[j])[..., 0])
    n = len(joints)
    return (
        torch.stack(glob_p, dim=1).reshape(*batch, n, 3),
        torch.stack(glob_r, dim=1).reshape(*batch, n, 3, 3),
    )


def fk_6d(
    local_6d: torch.Tensor, root_translation: torch.Tensor, offsets: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """FK from local 6D rotations (..., J, 6)."""
    return fk(sixd_to_matrix(local_6d), root_translation, offsets)


def local_from_global(glob_rot: torch.Tensor) -> torch.Tensor:
    """Global rotations (..., J, 3, 3) -> local rotations (..., J, 3, 3)."""
    out = glob_rot.clone()
    for j, p in enumerate(PARENTS[: glob_rot.shape[-3]]):
        if p >= 0:
            out[..., j, :, :] = glob_rot[..., p, :, :].transpose(-1, -2) @ glob_rot[..., j, :, :]
    return out


def facing_yaw(glob_rot_pelvis: torch.Tensor) -> torch.Tensor:
    """Yaw (radians about +Y, 0 = facing +Z) of the pelvis' forward (+Z) axis, (...,)."""
    fwd = glob_rot_pelvis[..., :, 2]
    return torch.atan2(fwd[..., 0], fwd[..., 2])


def canonicalize(
    local_rot: torch.Tensor, root_translation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move a motion (..., F, J, 3, 3), (..., F, 3) so that at frame 0 the root is above the
    origin (x = z = 0; height kept) and the character faces +Z.

    Returns the new local rotations, root translation, and the applied yaw (radians) and
    horizontal shift (..., 3), so that the transform can be undone.
    """
    yaw0 = facing_yaw(local_rot[..., 0, JOINT_INDEX["pelvis"], :, :])
    rot = yaw_matrix(-yaw0)  # (..., 3, 3)
    shift = root_translation[..., 0, :].clone()
    shift[..., 1] = 0.0
    new_root = torch.einsum("...ab,...fb->...fa", rot, root_translation - shift[..., None, :])
    new_rot = local_rot.clone()
    new_rot[..., :, 0, :, :] = torch.einsum("...ab,...fbc->...fac", rot, local_rot[..., :, 0, :, :])
    return new_rot, new_root, yaw0, shift
