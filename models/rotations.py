"""Rotation conversions in torch.

6D = the first two columns of the rotation matrix (Zhou et al. 2019), stored column-major as
(r00, r10, r20, r01, r11, r21); back to a matrix by Gram-Schmidt. Axis-angle by Rodrigues'
formula. Quaternions (XYZW) are `roma`'s, imported on first use: importing roma imports
torch._dynamo, 1.4 s of a process start on this 2-core machine, and the sampler needs only the
two conversions written out here (the same formulas as roma's `special_gramschmidt` and
`rotvec_to_rotmat`; tests/models/test_rotations_kinematics.py checks them against roma).
"""

from __future__ import annotations

import torch

SMALL_ANGLE = 1e-6  # rad: below it, axis-angle -> matrix is I + [v]x (first order)


def matrix_to_6d(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6)."""
    return mat[..., :, :2].transpose(-1, -2).reshape(*mat.shape[:-2], 6)


def sixd_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3), orthonormalized (Gram-Schmidt), differentiable."""
    a = d6.reshape(*d6.shape[:-1], 2, 3)
    x = a[..., 0, :] / a[..., 0, :].norm(dim=-1, keepdim=True)
    y = a[..., 1, :] - (x * a[..., 1, :]).sum(-1, keepdim=True) * x
    y = y / y.norm(dim=-1, keepdim=True)
    return torch.stack((x, y, torch.cross(x, y, dim=-1)), dim=-1)


def matrix_to_quat(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternion, XYZW."""
    import roma

    return roma.rotmat_to_unitquat(mat)


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) XYZW -> (..., 3, 3)."""
    import roma

    return roma.unitquat_to_rotmat(quat)


def sixd_to_quat(d6: torch.Tensor) -> torch.Tensor:
    return matrix_to_quat(sixd_to_matrix(d6))


def quat_to_6d(quat: torch.Tensor) -> torch.Tensor:
    return matrix_to_6d(quat_to_matrix(quat))


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 3, 3): R = I + sin(t) K + (1 - cos(t)) K^2 with K
    the skew matrix of the unit axis (Rodrigues), I + [v]x below SMALL_ANGLE (the clamp keeps
    the gradient finite there)."""
    t = rotvec.norm(dim=-1, keepdim=True)[..., None]  # (..., 1, 1)
    k = skew(rotvec / rotvec.norm(dim=-1, keepdim=True).clamp_min(SMALL_ANGLE))
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand_as(k)
    rodrigues = eye + torch.sin(t) * k + (1 - torch.cos(t)) * (k @ k)
    return torch.where(t < SMALL_ANGLE, eye + skew(rotvec), rodrigues)


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) with skew(v) @ u = v x u."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack((o, -z, y, z, o, -x, -y, x, o), dim=-1).unflatten(-1, (3, 3))


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """Rotation about +Y by `yaw` radians (...,) -> (..., 3, 3)."""
    zeros = torch.zeros_like(yaw)
    return axis_angle_to_matrix(torch.stack([zeros, yaw, zeros], dim=-1))
