"""Oriented upper / lower body boxes and the point helpers on them.

Lower body = vertices whose strongest joint is the pelvis or a leg joint, boxed in an upright
frame with the pelvis' yaw; upper body = the rest (spine, arms, head), boxed in spine3's global
frame. Both are tight min/max boxes (`fit_body_boxes`; `BodyModel.boxes` skins a pose first).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from models.kinematics import facing_yaw
from models.rotations import yaw_matrix
from models.skeleton import JOINT_INDEX

# Vertices dominated by these joints form the lower-body box; the rest the upper-body box.
LOWER_JOINTS = (
    "pelvis",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_foot",
    "right_foot",
)
BOX_NAMES = ("upper", "lower")
UPPER, LOWER = 0, 1


@dataclass(frozen=True)
class BodyBoxes:
    """Oriented boxes, index UPPER = 0 and LOWER = 1 along the second-to-last batch dim.

    A point x lies in box b when |R_b^T (x - center_b)| <= half_extents_b (per axis).
    """

    center: torch.Tensor  # (..., 2, 3)
    half_extents: torch.Tensor  # (..., 2, 3)
    rotation: torch.Tensor  # (..., 2, 3, 3), columns = box axes in world coordinates


def box_frames(global_rot: torch.Tensor) -> torch.Tensor:
    """(..., 2, 3, 3) box frames from global joint rotations (..., 22, 3, 3): upper = spine3's
    global frame, lower = upright with the pelvis' yaw (heading)."""
    upper = global_rot[..., JOINT_INDEX["spine3"], :, :]
    lower = yaw_matrix(facing_yaw(global_rot[..., JOINT_INDEX["pelvis"], :, :]))
    return torch.stack([upper, lower], dim=-3)


def fit_body_boxes(
    vertices: torch.Tensor, global_rot: torch.Tensor, lower_mask: np.ndarray
) -> BodyBoxes:
    """Tight min/max boxes of the upper (~lower_mask) and lower (lower_mask) vertices
    (..., V, 3), in the frames of `box_frames(global_rot)`."""
    frames = box_frames(global_rot)
    lower_idx = torch.as_tensor(np.flatnonzero(lower_mask), device=vertices.device)
    upper_idx = torch.as_tensor(np.flatnonzero(~lower_mask), device=vertices.device)
    centers, halves = [], []
    for b, idx in ((UPPER, upper_idx), (LOWER, lower_idx)):
        r = frames[..., b, :, :]
        local = vertices[..., idx, :] @ r  # row vectors: R^T x
        lo, hi = local.min(dim=-2).values, local.max(dim=-2).values
        centers.append((r @ (0.5 * (lo + hi))[..., None])[..., 0])
        halves.append(0.5 * (hi - lo))
    return BodyBoxes(torch.stack(centers, dim=-2), torch.stack(halves, dim=-2), frames)


def box_local(points: torch.Tensor, boxes: BodyBoxes) -> torch.Tensor:
    """Points (..., P, 3) in each box's frame, relative to its center: (..., P, 2, 3)."""
    rel = points[..., :, None, :] - boxes.center[..., None, :, :]
    return (boxes.rotation[..., None, :, :, :].transpose(-1, -2) @ rel[..., None])[..., 0]


def points_in_boxes(points: torch.Tensor, boxes: BodyBoxes, margin: float = 1e-6) -> torch.Tensor:
    """(..., P, 2) bool: point inside box (upper, lower), with a small tolerance."""
    local = box_local(points, boxes)
    return (local.abs() <= boxes.half_extents[..., None, :, :] + margin).all(dim=-1)


def box_signed_distance(points: torch.Tensor, boxes: BodyBoxes) -> torch.Tensor:
    """(..., P, 2) signed distance from each point to each box (negative inside)."""
    q = box_local(points, boxes).abs() - boxes.half_extents[..., None, :, :]
    outside = q.clamp(min=0.0).norm(dim=-1)
    inside = q.max(dim=-1).values.clamp(max=0.0)
    return outside + inside


def unit_box_points(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) seeded uniform points in [-1, 1]^3."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 3))


def unit_box_grid(per_axis: int) -> np.ndarray:
    """(per_axis^3, 3) cell-centred grid points in [-1, 1]^3."""
    t = (np.arange(per_axis) + 0.5) / per_axis * 2.0 - 1.0
    return np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)


def box_points(boxes: BodyBoxes, unit: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Map unit-cube points (P, 3) into each box: (..., 2, P, 3), differentiable w.r.t. the
    box parameters."""
    u = torch.as_tensor(unit, dtype=boxes.center.dtype, device=boxes.center.device)
    scaled = boxes.half_extents[..., None, :] * u  # (..., 2, P, 3)
    return boxes.center[..., None, :] + scaled @ boxes.rotation.transpose(-1, -2)


def sample_box_points(boxes: BodyBoxes, n: int, seed: int = 0) -> torch.Tensor:
    """(..., 2, n, 3) seeded uniform points inside each box (the same unit samples each call)."""
    return box_points(boxes, unit_box_points(n, seed))
