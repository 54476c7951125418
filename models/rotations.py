"""Rotation conversions in torch: a thin layer over `roma`.

6D = the first two columns of the rotation matrix (Zhou et al. 2019), stored column-major as
(r00, r10, r20, r01, r11, r21); back to a matrix by Gram-Schmidt (roma.special_gramschmidt).
Quaternions are roma's XYZW.
"""

from __future__ import annotations

import roma
import torch


def matrix_to_6d(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6)."""
    return mat[..., :, :2].transpose(-1, -2).reshape(*mat.shape[:-2], 6)


def sixd_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3), orthonormalized (Gram-Schmidt), differentiable."""
    cols = d6.reshape(*d6.shape[:-1], 2, 3).transpose(-1, -2)  # (..., 3, 2)
    return roma.special_gramschmidt(cols)


def matrix_to_quat(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternion, XYZW."""
    return roma.rotmat_to_unitquat(mat)


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) XYZW -> (..., 3, 3)."""
    return roma.unitquat_to_rotmat(quat)


def sixd_to_quat(d6: torch.Tensor) -> torch.Tensor:
    return matrix_to_quat(sixd_to_matrix(d6))


def quat_to_6d(quat: torch.Tensor) -> torch.Tensor:
    return matrix_to_6d(quat_to_matrix(quat))


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    return roma.rotvec_to_rotmat(rotvec)


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """Rotation about +Y by `yaw` radians (...,) -> (..., 3, 3)."""
    zeros = torch.zeros_like(yaw)
    return roma.rotvec_to_rotmat(torch.stack([zeros, yaw, zeros], dim=-1))
