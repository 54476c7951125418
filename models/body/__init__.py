"""Skinned body model (stands in for SMPL): the CC0 MakeHuman base mesh on our 22-joint skeleton.

- `models.body.rig`: the source files (OBJ, rig, weights) parsed and posed into our T-pose.
- `models.body.model`: `BodyModel` (shape fitting, skinning, surface samples) and `load_body`.
- `models.body.boxes`: the upper / lower body boxes and the point helpers on them.

The names other modules use are re-exported here.
"""

from models.body.boxes import (
    LOWER,
    UPPER,
    BodyBoxes,
    box_points,
    box_signed_distance,
    points_in_boxes,
    sample_box_points,
    unit_box_grid,
    unit_box_points,
)
from models.body.model import BodyModel, SurfaceSamples, load_body, rest_positions_torch
from models.body.rig import BONE_TO_JOINT

__all__ = [
    "BONE_TO_JOINT",
    "LOWER",
    "UPPER",
    "BodyBoxes",
    "BodyModel",
    "SurfaceSamples",
    "box_points",
    "box_signed_distance",
    "load_body",
    "points_in_boxes",
    "rest_positions_torch",
    "sample_box_points",
    "unit_box_grid",
    "unit_box_points",
]
