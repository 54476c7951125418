"""Posing one body in numpy: 6D rotations to matrices, forward kinematics, linear blend
skinning. The API process validates jobs and writes glb / BVH / npz with these, so it never
imports torch; `models.rotations`, `models.kinematics` and `models.body.model` hold the
batched, differentiable torch versions the samplers use (the same formulas; the tests check
one against the other).
"""

from __future__ import annotations

import numpy as np

from models.skeleton import PARENTS, rest_positions


def sixd_to_matrix(d6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (as `models.rotations.sixd_to_matrix`)."""
    a = np.asarray(d6, dtype=np.float64).reshape(*np.shape(d6)[:-1], 2, 3)
    x = a[..., 0, :] / np.linalg.norm(a[..., 0, :], axis=-1, keepdims=True)
    y = a[..., 1, :] - (x * a[..., 1, :]).sum(-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack((x, y, np.cross(x, y)), axis=-1)


def matrix_to_6d(mat: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): the first two columns, column-major."""
    return np.swapaxes(mat[..., :, :2], -1, -2).reshape(*mat.shape[:-2], 6)


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about +Y by `yaw` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def fk(
    local_rot: np.ndarray, root: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (..., 22, 3, 3), root translation (..., 3), offsets (22, 3) -> joint
    positions (..., 22, 3) and global rotations (..., 22, 3, 3)."""
    glob = np.empty_like(local_rot)
    pos = np.empty((*local_rot.shape[:-2], 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            glob[..., j, :, :], pos[..., j, :] = local_rot[..., j, :, :], root
        else:
            glob[..., j, :, :] = glob[..., p, :, :] @ local_rot[..., j, :, :]
            pos[..., j, :] = pos[..., p, :] + glob[..., p, :, :] @ offsets[j]
    return pos, glob


def skin(
    weights: np.ndarray,
    rest_vertices: np.ndarray,
    global_rot: np.ndarray,
    positions: np.ndarray,
    offsets: np.ndarray,
) -> np.ndarray:
    """Linear blend skinning of one pose: dense weights (V, 22), the rest mesh fitted to
    `offsets` (V, 3), FK output (22, 3, 3) / (22, 3) -> posed vertices (V, 3)."""
    trans = positions - np.einsum("jab,jb->ja", global_rot, rest_positions(offsets))
    mats = np.concatenate([global_rot, trans[..., None]], axis=-1)  # (22, 3, 4)
    rest_h = np.concatenate([rest_vertices, np.ones((len(rest_vertices), 1))], axis=1)
    blended = np.einsum("vj,jab->vab", weights, mats)  # (V, 3, 4)
    return np.einsum("vab,vb->va", blended, rest_h)
