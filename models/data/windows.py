"""Training windows: fixed-length crops with stride, canonicalized, with mirroring and yaw
augmentation, plus per-feature mean / std over the training split.

A window's features (what the trainers read):
  rot6d     (L, 22, 6)  local 6D rotations (root's is global, canonicalized)
  root      (L, 3)      root translation, canonicalized: frame 0 above the origin facing +Z
  positions (L, 22, 3)  global joint positions by FK, same frame
  contacts  (L, 4)      foot contacts (left/right ankle, left/right toe)
  offsets   (22, 3)     the subject's rest offsets;  shape (10,) its body-shape vector
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from models.data.build import MotionData
from models.data.support import grounded_window
from models.kinematics import canonicalize, fk
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.skeleton import MIRROR, shape_vector

WINDOW_FRAMES = 120  # 4 s at 30 fps: Stage 1's default length
WINDOW_STRIDE = 15
_CONTACT_MIRROR = [1, 0, 3, 2]
_REFLECT = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))


def window_index(
    data: MotionData,
    split: str,
    length: int = WINDOW_FRAMES,
    stride: int = WINDOW_STRIDE,
    grounded: bool = False,
) -> np.ndarray:
    """(W, 2) array of (clip, start frame) for every window of a split; `grounded` keeps only
    the windows with a foot on the floor in nearly every frame (`models.data.support`)."""
    rows = []
    for c in data.clip_indices(split):
        n, s0 = int(data.lengths[c]), int(data.starts[c])
        for s in range(0, n - length + 1, stride):
            if grounded and not grounded_window(data.positions[s0 + s : s0 + s + length]):
                continue
            rows.append((c, s))
    return np.array(rows, dtype=np.int64).reshape(-1, 2)


def mirror(
    rot: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    contacts: torch.Tensor | None = None,
):
    """Left/right mirror about the x = 0 plane: x -> -x, left and right joints swapped.

    rot (..., F, 22, 3, 3) local; root (..., F, 3); offsets (..., 22, 3). A rotation R becomes
    M R M with M = diag(-1, 1, 1), so FK of the mirrored motion is the mirrored FK.
    """
    m = _REFLECT.to(rot.dtype)
    idx = list(MIRROR)
    rot_m = (m @ rot @ m)[..., idx, :, :]
    root_m = root * torch.tensor([-1.0, 1.0, 1.0], dtype=root.dtype)
    off_m = (offsets @ m)[..., idx, :]
    con_m = None if contacts is None else contacts[..., _CONTACT_MIRROR]
    return rot_m, root_m, off_m, con_m


def rotate_yaw(rot: torch.Tensor, root: torch.Tensor, yaw: torch.Tensor):
    """Rotate a motion about +Y through the origin by `yaw` radians."""
    r = yaw_matrix(yaw).to(rot.dtype)
    rot = rot.clone()
    rot[..., :, 0, :, :] = r[..., None, :, :] @ rot[..., :, 0, :, :]
    root = torch.einsum("...ab,...fb->...fa", r, root)
    return rot, root


@dataclass
class WindowSampler:
    """Random training windows as batched torch tensors.

    mirror_prob: chance a window is mirrored. yaw_jitter_deg: after canonicalization, rotate
    by a uniform yaw in +-this (0 keeps every window facing +Z at frame 0).
    """

    data: MotionData
    split: str = "train"
    length: int = WINDOW_FRAMES
    stride: int = WINDOW_STRIDE
    mirror_prob: float = 0.5
    yaw_jitter_deg: float = 0.0
    grounded: bool = False

    def __post_init__(self) -> None:
        self.index = window_index(self.data, self.split, self.length, self.stride, self.grounded)

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, rows: np.ndarray, generator: torch.Generator | None = None) -> dict:
        d = self.data
        frames = [int(d.starts[c]) + s + np.arange(self.length) for c, s in self.index[rows]]
        fidx = np.stack(frames)
        rot = sixd_to_matrix(torch.from_numpy(np.asarray(d.rot6d)[fidx]))
        root = torch.from_numpy(np.asarray(d.root)[fidx])
        contacts = torch.from_numpy(np.asarray(d.contacts)[fidx])
        offsets = torch.from_numpy(np.asarray(d.offsets)[self.index[rows, 0]])
        rot, root, _, _ = canonicalize(rot, root)
        b = len(rows)
        if self.mirror_prob > 0:
            flip = torch.rand(b, generator=generator) < self.mirror_prob
            if flip.any():
                rm, tm, om, cm = mirror(rot[flip], root[flip], offsets[flip], contacts[flip])
                rot[flip], root[flip], offsets[flip], contacts[flip] = rm, tm, om, cm
        if self.yaw_jitter_deg > 0:
            yaw = (torch.rand(b, generator=generator) * 2 - 1) * np.deg2rad(self.yaw_jitter_deg)
            rot, root = rotate_yaw(rot, root, yaw.to(rot.dtype))
        pos, _ = fk(rot, root, offsets[:, None])
        return {
            "rot6d": matrix_to_6d(rot),
            "root": root,
            "positions": pos,
            "contacts": contacts,
            "offsets": offsets,
            "shape": torch.from_numpy(shape_vector(offsets.numpy())).float(),
        }

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict:
        rows = torch.randint(len(self.index), (batch_size,), generator=generator).numpy()
        return self.batch(rows, generator)


def feature_stats(
    data: MotionData,
    split: str = "train",
    length: int = WINDOW_FRAMES,
    stride: int = WINDOW_STRIDE,
    chunk: int = 256,
) -> dict[str, dict]:
    """Per-feature mean and std over every (unaugmented) window of a split."""
    sampler = WindowSampler(data, split, length, stride, mirror_prob=0.0)
    keys = ("rot6d", "root", "positions", "contacts")
    s1: dict[str, torch.Tensor] = {}
    s2: dict[str, torch.Tensor] = {}
    count = 0
    for start in range(0, len(sampler), chunk):
        rows = np.arange(start, min(start + chunk, len(sampler)))
        b = sampler.batch(rows)
        count += len(rows) * length
        for key in keys:
            x = b[key].double().reshape(len(rows) * length, -1)
            s1[key] = s1.get(key, 0) + x.sum(0)
            s2[key] = s2.get(key, 0) + (x * x).sum(0)
    out = {}
    for key in keys:
        mean = s1[key] / count
        std = (s2[key] / count - mean * mean).clamp_min(0).sqrt()
        out[key] = {"mean": mean.float(), "std": std.float().clamp_min(1e-4)}
    return out
