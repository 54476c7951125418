"""motion.npz: a motion in the AMASS / SMPL style that this field's tools read.

Arrays (numpy .npz, float32 unless noted):
  poses           (F, 66)  local axis-angle per joint, 22 joints in SMPL order (joint 0 global)
  root_orient     (F, 3)   = poses[:, :3];  pose_body (F, 63) = poses[:, 3:]
  trans           (F, 3)   the pelvis position (m), world
  mocap_framerate ()       30.0
  up_axis         ()       "y" (str)
  joint_names     (22,)    str;  parents (22,) int32;  offsets (22, 3): our rest offsets (m)
  betas           absent: the body is ours (a CC0 mesh rigged to the CMU skeleton), not SMPL

Where a SMPL-based tool differs (docs/motion-format.md says the same): its rest pose is SMPL's
template for `betas` (bone lengths and joint places differ from `offsets` here), its pelvis is
`trans + J_0(betas)` while here `trans` *is* the pelvis, and AMASS files are Z-up while these
are Y-up (rotate by -90 degrees about X to put one into the other's frame).
"""

from __future__ import annotations

import io

import numpy as np
from scipy.spatial.transform import Rotation

from models.request import FPS


def motion_to_npz(motion: dict) -> bytes:
    """The .npz bytes of one motion.json dict."""
    d6 = np.asarray(motion["rotations_6d"], dtype=np.float64)  # (F, 22, 6)
    a, b = d6[..., 0:3], d6[..., 3:6]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (x * b).sum(-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    mats = np.stack([x, y, np.cross(x, y)], axis=-1)  # columns: the 6D convention
    f, j = mats.shape[:2]
    aa = Rotation.from_matrix(mats.reshape(-1, 3, 3)).as_rotvec().reshape(f, j * 3)
    buf = io.BytesIO()
    np.savez(
        buf,
        poses=aa.astype(np.float32),
        root_orient=aa[:, :3].astype(np.float32),
        pose_body=aa[:, 3:].astype(np.float32),
        trans=np.asarray(motion["root_translation"], dtype=np.float32),
        mocap_framerate=np.float32(motion.get("fps", FPS)),
        up_axis=np.str_("y"),
        joint_names=np.array(motion["joint_names"]),
        parents=np.array(motion["parents"], dtype=np.int32),
        offsets=np.asarray(motion["offsets"], dtype=np.float32),
    )
    return buf.getvalue()
