"""The box MLP (paper 3.1.1): from one frame's key joints + body shape to the upper- and
lower-body boxes that stand in for the body in the collision guidance.

Input: the frame's key-joint features expressed in a per-frame heading frame (origin at the
key joints' mean x/z, yaw of the first key joint's forward axis), concatenated with the shape
vector. Output per box: centre (3) and 6D rotation (6) in that heading frame and log half
extents (3). Two linear layers with a Mish between. Targets are the tight boxes fitted to the
skinned body model (`models.body.BodyModel.boxes`) on training frames (and their mirrors).
Reported: the mean IoU of predicted vs fitted boxes on test frames (Monte-Carlo volumes).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from models.body.boxes import BodyBoxes, unit_box_points
from models.body.model import BodyModel
from models.diffusion.activations import Mish
from models.kinematics import facing_yaw, fk
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.skeleton import SHAPE_DIM, shape_vector
from models.stage1.keyjoints import key_joint_features

if TYPE_CHECKING:
    from models.data.build import MotionData

HIDDEN = 256


class BoxMLP(nn.Module):
    def __init__(self, n_joints: int, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.n_joints = n_joints
        self.net = nn.Sequential(
            nn.Linear(n_joints * 9 + SHAPE_DIM, hidden), Mish(), nn.Linear(hidden, 2 * 12)
        )

    @staticmethod
    def heading(feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-frame heading frame of features (..., K, 9): origin (..., 3), R (..., 3, 3)."""
        origin = feats[..., :, :3].mean(dim=-2) * feats.new_tensor([1.0, 0.0, 1.0])
        r = yaw_matrix(facing_yaw(sixd_to_matrix(feats[..., 0, 3:9])))
        return origin, r

    def forward(self, feats: torch.Tensor, shape: torch.Tensor) -> BodyBoxes:
        """feats (..., K, 9) world/canonical, shape (..., 10) -> boxes in the same frame."""
        origin, r = self.heading(feats)
        rt = r.transpose(-1, -2)
        pos = (rt[..., None, :, :] @ (feats[..., :3] - origin[..., None, :])[..., None])[..., 0]
        rot = rt[..., None, :, :] @ sixd_to_matrix(feats[..., 3:9])
        x = torch.cat([pos, matrix_to_6d(rot)], dim=-1).flatten(-2)
        y = self.net(torch.cat([x, shape.expand(*x.shape[:-1], SHAPE_DIM)], dim=-1))
        y = y.unflatten(-1, (2, 12))
        center = (r[..., None, :, :] @ y[..., :3, None])[..., 0] + origin[..., None, :]
        half = y[..., 3:6].exp()
        rotation = r[..., None, :, :] @ sixd_to_matrix(y[..., 6:12])
        return BodyBoxes(center, half, rotation)


def _frames(data: MotionData, split: str, n: int, rng: np.random.Generator) -> np.ndarray:
    clips = data.clip_indices(split)
    lengths = np.asarray(data.lengths)[clips]
    c = rng.choice(clips, size=n, p=lengths / lengths.sum())
    f = (rng.random(n) * np.asarray(data.lengths)[c]).astype(int)
    return np.stack([c, np.asarray(data.starts)[c] + f], axis=1)


def box_targets(
    data: MotionData,
    body: BodyModel,
    joints: tuple[str, ...],
    split: str,
    n: int,
    seed: int,
    chunk: int = 256,
) -> dict[str, torch.Tensor]:
    """Key-joint features, shape vectors and fitted boxes of `n` random frames of a split;
    half of them mirrored."""
    from models.data.windows import mirror  # the dataset's code: training only

    rng = np.random.default_rng(seed)
    rows = _frames(data, split, n, rng)
    out: dict[str, list] = {"feats": [], "shape": [], "center": [], "half": [], "rotation": []}
    for s in range(0, n, chunk):
        c, f = rows[s : s + chunk, 0], rows[s : s + chunk, 1]
        rot = sixd_to_matrix(torch.from_numpy(np.asarray(data.rot6d)[f]))[:, None]
        root = torch.from_numpy(np.asarray(data.root)[f])[:, None]
        off = torch.from_numpy(np.asarray(data.offsets)[c])
        flip = torch.from_numpy(rng.random(len(c)) < 0.5)
        rm, tm, om, _ = mirror(rot[flip], root[flip], off[flip])
        rot[flip], root[flip], off[flip] = rm, tm, om
        rot, root = rot[:, 0], root[:, 0]
        pos, grot = fk(rot, root, off)
        with torch.no_grad():
            boxes = body.boxes(rot, root, off)
        out["feats"].append(key_joint_features(pos, grot, joints))
        out["shape"].append(torch.from_numpy(shape_vector(off.numpy())).float())
        out["center"].append(boxes.center)
        out["half"].append(boxes.half_extents)
        out["rotation"].append(boxes.rotation)
    return {k: torch.cat(v).float() for k, v in out.items()}


def box_iou(a: BodyBoxes, b: BodyBoxes, n: int = 2048, seed: int = 0) -> torch.Tensor:
    """Monte-Carlo IoU (..., 2) of oriented boxes: the intersection volume estimated from
    samples in each box, averaged over both estimates."""
    u = torch.as_tensor(unit_box_points(n, seed), dtype=a.center.dtype)

    def pts(bx: BodyBoxes) -> torch.Tensor:  # (..., 2, n, 3)
        return bx.center[..., None, :] + (
            bx.half_extents[..., None, :] * u
        ) @ bx.rotation.transpose(-1, -2)

    def inside(p: torch.Tensor, bx: BodyBoxes) -> torch.Tensor:  # fraction of p in bx
        one = BodyBoxes(
            bx.center[..., :, None, :],
            bx.half_extents[..., :, None, :],
            bx.rotation[..., :, None, :, :],
        )
        loc = p[..., None, :] - one.center[..., None, :]
        loc = (one.rotation[..., None, :, :, :].transpose(-1, -2) @ loc[..., None])[..., 0]
        hit = (loc.abs() <= one.half_extents[..., None, :, :] + 1e-9).all(-1)
        return hit.float().mean(-2)[..., 0]

    va = (2 * a.half_extents).prod(-1)
    vb = (2 * b.half_extents).prod(-1)
    inter = 0.5 * (va * inside(pts(a), b) + vb * inside(pts(b), a))
    return inter / (va + vb - inter)


def train_box_mlp(
    data: MotionData,
    body: BodyModel,
    joints: tuple[str, ...],
    seed: int = 0,
    n_train: int = 16384,
    n_test: int = 2048,
    steps: int = 3000,
    log=print,
) -> dict:
    t0 = time.perf_counter()
    tr = box_targets(data, body, joints, "train", n_train, seed)
    te = box_targets(data, body, joints, "test", n_test, seed + 1)
    torch.manual_seed(seed)
    mlp = BoxMLP(len(joints))
    opt = torch.optim.Adam(mlp.parameters(), lr=2e-3)
    gen = torch.Generator().manual_seed(seed)
    for step in range(steps):
        idx = torch.randint(n_train, (512,), generator=gen)
        pred = mlp(tr["feats"][idx], tr["shape"][idx])
        loss = (
            (pred.center - tr["center"][idx]).square().sum(-1).mean()
            + (pred.half_extents.log() - tr["half"][idx].log()).square().sum(-1).mean()
            + 0.1 * (pred.rotation - tr["rotation"][idx]).square().sum((-1, -2)).mean()
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
        for g in opt.param_groups:
            g["lr"] = 2e-3 * 0.5 * (1 + np.cos(np.pi * step / steps))
    with torch.no_grad():
        pred = mlp(te["feats"], te["shape"])
        target = BodyBoxes(te["center"], te["half"], te["rotation"])
        iou = box_iou(pred, target)
        center_err = (pred.center - te["center"]).norm(dim=-1)
    metrics = {
        "test_iou_upper": round(float(iou[:, 0].mean()), 4),
        "test_iou_lower": round(float(iou[:, 1].mean()), 4),
        "test_center_error_m": round(float(center_err.mean()), 4),
        "train_frames": n_train,
        "test_frames": n_test,
        "steps": steps,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    log(f"box MLP: {metrics}")
    return {"state_dict": mlp.state_dict(), "config": {"n_joints": len(joints)}, "metrics": metrics}
