"""Stage 1 episodes: real motion windows with procedural clutter, path and BPS features.

An episode is one canonicalized window (optionally mirrored) of the motion set, a clutter draw
around it (`models.stage1.clutter`), the goal (the task's goal joint at the last frame) and the
suggestive-path condition computed in that clutter. Episodes are built once per (split, task,
clutter types, draws, seed) with two processes and cached as an .npz under the cache dir.
"""

from __future__ import annotations

import hashlib
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch

from models.body.model import BodyModel
from models.data.build import MotionData
from models.data.windows import WINDOW_STRIDE, WindowSampler
from models.environment import BoxEnvironment, Frame
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.scene.config import SceneConfig
from models.stage1.clutter import ClutterConfig, generate_clutter
from models.stage1.keyjoints import key_joint_features
from models.stage1.pathfeatures import path_condition, scene_basis
from models.tasks import ALL_KEY_JOINTS, GOAL_JOINT

EPISODE_VERSION = "1"
MAX_BOXES = 48


@dataclass
class Episodes:
    rows: np.ndarray  # (E, 2) clip, start frame
    mirrored: np.ndarray  # (E,) bool
    features: np.ndarray  # (E, N, 5, 9) ALL_KEY_JOINTS features, canonical frame
    shape: np.ndarray  # (E, 10)
    offsets: np.ndarray  # (E, 22, 3)
    path: np.ndarray  # (E, N, 3)
    planned: np.ndarray  # (E,) bool
    bps: np.ndarray  # (E, S, B)
    boxes: np.ndarray  # (E, MAX_BOXES, 7), zero-padded
    n_boxes: np.ndarray  # (E,)
    seeds: np.ndarray  # (E,) the clutter seed of each episode

    def __len__(self) -> int:
        return len(self.rows)

    def environment(self, i: int) -> BoxEnvironment:
        """The episode's clutter, on a grid covering the motion with a 1.5 m margin."""
        pts = self.features[i, :, :, :3].reshape(-1, 3)
        lo, hi = np.minimum(pts.min(0), 0) - 1.5, np.maximum(pts.max(0), 0) + 1.5
        lo[1], hi[1] = 0.0, max(2.6, float(hi[1]))
        return BoxEnvironment(self.boxes[i, : self.n_boxes[i]], bounds=(lo, hi))

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
        np.savez(tmp, **self.__dict__)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> Episodes:
        with np.load(path) as z:
            return cls(**{k: z[k] for k in z.files})


_STATE: dict = {}


def _init(data: MotionData, body: BodyModel, split: str, windows: dict) -> None:
    _STATE["data"], _STATE["body"], _STATE["split"] = data, body, split
    _STATE["windows"] = windows
    _STATE["samples"] = body.sample_surface_points(384, seed=7)
    torch.set_num_threads(1)


def _build_chunk(args) -> list[dict]:
    rows, mirror_flags, seeds, types, task, every = args
    data, body = _STATE["data"], _STATE["body"]
    cfg = SceneConfig()
    basis = scene_basis(cfg)
    out = []
    for mirrored in (False, True):
        sel = np.flatnonzero(mirror_flags == mirrored)
        if len(sel) == 0:
            continue
        sampler = WindowSampler(
            data, _STATE["split"], mirror_prob=1.0 if mirrored else 0.0, **_STATE["windows"]
        )
        b = sampler.batch(rows[sel])
        rot = sixd_to_matrix(b["rot6d"])
        pos, grot = fk(rot, b["root"], b["offsets"][:, None])
        feats = key_joint_features(pos, grot, ALL_KEY_JOINTS)
        n = pos.shape[1]
        goal_j = ALL_KEY_JOINTS.index(GOAL_JOINT[task])
        for k, i in enumerate(sel):
            frames = np.arange(0, n, every)
            pts = body.skin_surface_points(
                _STATE["samples"], b["rot6d"][k, frames], b["root"][k, frames], b["offsets"][k]
            )
            pts = pts.reshape(-1, 3).numpy().astype(np.float64)
            start = feats[k, 0, goal_j, :3].numpy().astype(np.float64)
            goal = feats[k, -1, goal_j, :3].numpy().astype(np.float64)
            anchors = pos[k, ::10, 0].numpy().astype(np.float64)
            rng = np.random.default_rng(int(seeds[i]))
            objects = generate_clutter(pts, anchors, goal, types, rng, ClutterConfig())
            lo = np.minimum(pts.min(0), 0) - 1.0
            hi = np.maximum(pts.max(0), 0) + 1.0
            lo[1], hi[1] = 0.0, max(2.6, hi[1])
            frame = Frame((0.0, 0.0, 0.0), 0.0)
            while True:
                boxes = np.concatenate(objects) if objects else np.zeros((0, 7))
                env = BoxEnvironment(boxes, cfg, bounds=(lo, hi), voxel=0.08)
                cond = path_condition(
                    env, frame, start, goal, n, basis, cfg.bps_path_samples, strict=False
                )
                if cond.planned or not objects:
                    break
                objects = objects[:-1]
            pad = np.zeros((MAX_BOXES, 7))
            m = min(len(boxes), MAX_BOXES)
            pad[:m] = boxes[:m]
            out.append(
                {
                    "i": int(i),
                    "features": feats[k].numpy(),
                    "shape": b["shape"][k].numpy(),
                    "offsets": b["offsets"][k].numpy(),
                    "path": cond.path,
                    "planned": cond.planned,
                    "bps": cond.bps,
                    "boxes": pad,
                    "n_boxes": m,
                }
            )
    return out


def build_episodes(
    data: MotionData,
    body: BodyModel,
    split: str,
    task: str,
    types: tuple[str, ...],
    draws: int,
    mirror: bool,
    seed: int,
    cache_dir: Path,
    limit: int | None = None,
    workers: int = 2,
    every: int = 3,
    stride: int = WINDOW_STRIDE,
    grounded: bool = False,
) -> Episodes:
    """Episodes for every window of `split` (x2 mirrored if `mirror`, x `draws` clutter draws);
    `limit` keeps the first episodes of a seeded shuffle; `stride` and `grounded` choose the
    windows (`models.data.windows.window_index`)."""
    spec = {
        "v": EPISODE_VERSION,
        "data": data.key,
        "split": split,
        "task": task,
        "types": list(types),
        "draws": draws,
        "mirror": mirror,
        "seed": seed,
        "limit": limit,
        "every": every,
    }
    windows = {"stride": stride, "grounded": grounded}
    if windows != {"stride": WINDOW_STRIDE, "grounded": False}:  # older caches stay valid
        spec["windows"] = windows
    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]
    path = cache_dir / "stage1" / f"episodes-{split}-{key}.npz"
    if path.exists():
        return Episodes.load(path)
    index = WindowSampler(data, split, mirror_prob=0.0, **windows).index
    rows = np.arange(len(index))
    rows = np.repeat(rows, draws * (2 if mirror else 1))
    flags = np.tile(np.repeat([False, True] if mirror else [False], draws), len(index))
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(rows))
    if limit is not None:
        order = order[:limit]
    rows, flags = rows[order], flags[order]
    seeds = rng.integers(0, 2**31, size=len(rows))
    chunks = [
        (rows[s : s + 64], flags[s : s + 64], seeds[s : s + 64], types, task, every)
        for s in range(0, len(rows), 64)
    ]
    results: list[dict] = []
    offsets = [s for s in range(0, len(rows), 64)]
    if workers > 1:
        ctx = get_context("fork")
        with ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_init, initargs=(data, body, split, windows)
        ) as pool:
            for off, part in zip(offsets, pool.map(_build_chunk, chunks), strict=True):
                results += [dict(r, i=r["i"] + off) for r in part]
    else:
        _init(data, body, split, windows)
        for off, ch in zip(offsets, chunks, strict=True):
            results += [dict(r, i=r["i"] + off) for r in _build_chunk(ch)]
    results.sort(key=lambda r: r["i"])
    ep = Episodes(
        rows=index[rows],
        mirrored=flags,
        seeds=seeds,
        **{
            k: np.stack([r[k] for r in results])
            for k in ("features", "shape", "offsets", "path", "planned", "bps", "boxes", "n_boxes")
        },
    )
    for k in ("features", "shape", "offsets", "path", "bps"):
        setattr(ep, k, getattr(ep, k).astype(np.float32))
    ep.save(path)
    return ep
