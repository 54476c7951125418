"""mb vs daz: the same take retargeted from the two cgspeed conversions should agree.

The daz conversion retargets every subject onto one generic figure (its bone lengths differ
from the subject's by up to ~10 cm per segment), so joint positions differ by proportions as
well as by retargeting errors. We report both:
  position_m: mean per-joint distance of the two results, both with the root at the origin;
  pose_m:     the same, after FK of both clips' local rotations on one skeleton (mb's
              offsets) — this isolates what the retargeting controls (rest-pose alignment,
              joint mapping, rotation conventions) from the figures' proportions;
  bone_angle_deg: mean angle between the two results' world bone directions, per bone: the
              measure that neither proportions nor the figures' different rest geometry
              (daz's collar bones slope down where mb's slope up) can inflate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from models.data.clips import Clip, fk_numpy, load_clip
from models.data.index import TakeInfo
from models.skeleton import JOINT_NAMES, PARENTS


def compare(mb: Clip, daz: Clip) -> dict:
    """Compare two clips of one take at the source rate, aligned on source frame numbers."""
    shift = daz.first_source_frame - mb.first_source_frame
    mb_rot, mb_pos = mb.local_rot[max(shift, 0) :], mb.positions[max(shift, 0) :]
    daz_rot, daz_pos = daz.local_rot[max(-shift, 0) :], daz.positions[max(-shift, 0) :]
    n = min(len(mb_pos), len(daz_pos))
    a = mb_pos[:n] - mb_pos[:n, :1]
    b = daz_pos[:n] - daz_pos[:n, :1]
    pos_err = np.linalg.norm(a - b, axis=-1)  # (F, 22)
    pa = fk_numpy(mb_rot[:n], np.zeros((n, 3)), mb.offsets)
    pb = fk_numpy(daz_rot[:n], np.zeros((n, 3)), mb.offsets)
    pose_err = np.linalg.norm(pa - pb, axis=-1)
    parents = [p for p in PARENTS if p >= 0]
    kids = [j for j, p in enumerate(PARENTS) if p >= 0]
    da = a[:, kids] - a[:, parents]
    db = b[:, kids] - b[:, parents]
    na, nb = np.linalg.norm(da, axis=-1), np.linalg.norm(db, axis=-1)
    ok = (na.min(0) > 1e-4) & (nb.min(0) > 1e-4)  # skip zero-length (folded) bones
    cos = (da * db).sum(-1)[:, ok] / (na[:, ok] * nb[:, ok])
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))  # (F, bones)
    return {
        "take": mb.name,
        "bone_angle_deg": float(angle.mean()),
        "bone_angle_per_bone_deg": dict(
            zip(
                [JOINT_NAMES[k] for k, o in zip(kids, ok, strict=True) if o],
                angle.mean(0).round(2).tolist(),
                strict=True,
            )
        ),
        "frames": n,
        "frames_trimmed": [mb.first_source_frame, daz.first_source_frame],
        "position_m": float(pos_err.mean()),
        "pose_m": float(pose_err.mean()),
        "pose_per_joint_m": dict(zip(JOINT_NAMES, pose_err.mean(0).round(4).tolist(), strict=True)),
    }


def compare_files(mb_path: Path, daz_path: Path, info: TakeInfo) -> dict:
    return compare(load_clip(mb_path, info, info.fps), load_clip(daz_path, info, info.fps))
