"""One take -> one clip on our skeleton: retarget, resample to 30 fps, put the feet on y = 0."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from models.bvh import read_bvh
from models.data.index import TakeInfo
from models.retarget import retarget
from models.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

FPS = 30.0
TOE_JOINT_HEIGHT_M = 0.03  # height of the toe-base joint above the sole when standing
FLOOR_PERCENTILE = 5.0  # of the per-frame lowest toe: robust to the odd tiptoe / jump frame
# Converter artifacts at the ends of a take: a second T-pose frame (mb 07_12, 09_10) and a
# ~3-frame blend out of the T-pose (every daz take). A frame is trimmed while some joint
# moves faster than this to the next frame, up to EDGE_TRIM_MAX_S into the take.
EDGE_SPEED_MPS = 10.0
EDGE_TRIM_MAX_S = 0.1


@dataclass
class Clip:
    name: str
    source: str  # "mb" | "daz" | "asf"
    path: str
    info: TakeInfo
    offsets: np.ndarray  # (22, 3)
    local_rot: np.ndarray  # (F, 22, 3, 3)
    root_translation: np.ndarray  # (F, 3)
    positions: np.ndarray  # (F, 22, 3): the source joints, retargeted (not our FK)
    first_source_frame: int = 0  # index in the source take (after its T-pose) of frame 0

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])


def resample(
    local_rot: np.ndarray, root: np.ndarray, positions: np.ndarray, src_fps: float, dst_fps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample a motion in time. Integer ratios take every k-th frame (exact); others
    interpolate (slerp for rotations, linear for translations and positions)."""
    ratio = src_fps / dst_fps
    if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1:
        k = round(ratio)
        return local_rot[::k], root[::k], positions[::k]
    n = local_rot.shape[0]
    t_src = np.arange(n) / src_fps
    t_dst = np.arange(0.0, t_src[-1] + 1e-9, 1.0 / dst_fps)
    rots = np.empty((len(t_dst), NUM_JOINTS, 3, 3))
    for j in range(NUM_JOINTS):
        rots[:, j] = Slerp(t_src, Rotation.from_matrix(local_rot[:, j]))(t_dst).as_matrix()

    def lerp(a: np.ndarray) -> np.ndarray:
        flat = a.reshape(n, -1)
        out = np.stack([np.interp(t_dst, t_src, flat[:, c]) for c in range(flat.shape[1])], 1)
        return out.reshape(len(t_dst), *a.shape[1:])

    return rots, lerp(root), lerp(positions)


def floor_height(positions: np.ndarray) -> float:
    """Floor y under a clip: a low percentile of the per-frame lowest toe, minus toe height."""
    toes = positions[:, [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]], 1].min(axis=1)
    return float(np.percentile(toes, FLOOR_PERCENTILE) - TOE_JOINT_HEIGHT_M)


def edge_trim(positions: np.ndarray, fps: float) -> tuple[int, int]:
    """(first, end) frame range without the converter's artifact frames at either end."""
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max(axis=1) * fps
    limit = min(int(EDGE_TRIM_MAX_S * fps), len(speed))
    fast = np.flatnonzero(speed > EDGE_SPEED_MPS)
    head = fast[fast < limit]
    tail = fast[fast >= len(speed) - limit]
    first = int(head.max()) + 1 if len(head) else 0
    end = int(tail.min()) + 1 if len(tail) else len(positions)
    if end - first < 2:
        return 0, len(positions)
    return first, end


def load_clip(path: Path, info: TakeInfo, fps: float = FPS) -> Clip:
    bvh = read_bvh(path)
    rt = retarget(bvh)
    a, b = edge_trim(rt.positions, info.fps)
    rot, root, pos = resample(
        rt.local_rot[a:b], rt.root_translation[a:b], rt.positions[a:b], info.fps, fps
    )
    floor = floor_height(pos)
    root = root.copy()
    pos = pos.copy()
    root[:, 1] -= floor
    pos[..., 1] -= floor
    return Clip(info.name, rt.kind, str(path), info, rt.offsets, rot, root, pos, a)


def fk_numpy(local_rot: np.ndarray, root: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Plain numpy FK (F, 22, 3, 3), (F, 3), (22, 3) -> (F, 22, 3), for data checks."""
    glob = np.empty_like(local_rot)
    pos = np.empty((local_rot.shape[0], NUM_JOINTS, 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            glob[:, j] = local_rot[:, j]
            pos[:, j] = root
        else:
            glob[:, j] = glob[:, p] @ local_rot[:, j]
            pos[:, j] = pos[:, p] + glob[:, p] @ offsets[j]
    return pos
