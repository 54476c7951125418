"""Result exports: the motion JSON (DESIGN.md) to BVH text."""

from __future__ import annotations

import numpy as np

from models.bvh import bvh_text
from models.posing import sixd_to_matrix


def motion_to_bvh(motion: dict) -> str:
    """BVH (meters, ZYX Euler channels, XYZ root position) of a motion JSON dict."""
    rot = sixd_to_matrix(np.asarray(motion["rotations_6d"], dtype=np.float64))
    return bvh_text(
        list(motion["joint_names"]),
        list(motion["parents"]),
        np.asarray(motion["offsets"], dtype=np.float64),
        rot,
        np.asarray(motion["root_translation"], dtype=np.float64),
        float(motion["fps"]),
    )
