"""Procedural clutter around real motions: the training and evaluation scenes of Stage 1.

The CMU takes have no scenes, so each episode places furniture-like boxes *around* a captured
motion, in its canonical frame (start on the origin, facing +Z, floor y = 0), so that the
motion stays collision-free while the free space around it is narrow:

1. Posed body surface points are taken every few frames (the skinned body model).
2. An object of a drawn type is put 1.5 m from an anchor (the goal, a pelvis position along
   the motion, or a body point) in a random horizontal direction with a random yaw, then slid
   back towards the anchor until its clearance from the body equals a drawn gap
   (`gap_m`, 3-20 cm); it is kept only if the body clears it by `min_clearance_m`.
   With probability `support_prob` the first object is a table or crate whose top sits just
   under the goal (a hand goal "on a surface").
3. Objects whose presence leaves the goal without a suggestive path are dropped.

Types: `crate`, `table`, `wall` (training) and `shelf`, `beam` (an overhang at 1.0-2.0 m),
`pillar` (held out: the "novel scenes" of the evaluation). Everything is drawn from a
`numpy.random.Generator`, so an episode is reproducible from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.environment import box_sdf_numpy

TRAIN_TYPES = ("crate", "table", "wall")
NOVEL_TYPES = ("shelf", "beam", "pillar")


@dataclass(frozen=True)
class ClutterConfig:
    objects: tuple[int, int] = (2, 6)  # how many objects to try (inclusive range)
    gap_m: tuple[float, float] = (0.03, 0.20)
    min_clearance_m: float = 0.02
    support_prob: float = 0.5
    start_distance_m: float = 1.5
    slide_iterations: int = 4


def _box(c, h, yaw) -> np.ndarray:
    return np.array([*c, *h, yaw], dtype=np.float64)


def make_object(kind: str, rng: np.random.Generator, top: float | None = None) -> np.ndarray:
    """Boxes (M, 7) of one object, centred at x = z = 0 in its own yaw frame, standing on y = 0.
    `top` fixes the height of a crate / table top."""
    u = rng.uniform
    if kind == "crate":
        h = top if top is not None else u(0.3, 1.0)
        return _box((0, h / 2, 0), (u(0.15, 0.4), h / 2, u(0.15, 0.4)), 0)[None]
    if kind == "table":
        h = top if top is not None else u(0.68, 0.8)
        w, d, t = u(0.4, 0.7), u(0.25, 0.45), 0.02
        legs = [
            _box(
                (sx * (w - 0.03), (h - 2 * t) / 2, sz * (d - 0.03)),
                (0.025, (h - 2 * t) / 2, 0.025),
                0,
            )
            for sx in (-1, 1)
            for sz in (-1, 1)
        ]
        return np.stack([_box((0, h - t, 0), (w, t, d), 0), *legs])
    if kind == "wall":
        return _box((0, 1.2, 0), (u(0.75, 1.75), 1.2, 0.05), 0)[None]
    if kind == "shelf":
        w, d, h = u(0.3, 0.6), u(0.15, 0.22), u(1.6, 2.0)
        parts = [_box((sx * w, h / 2, 0), (0.015, h / 2, d), 0) for sx in (-1, 1)]
        parts.append(_box((0, h / 2, -d + 0.01), (w, h / 2, 0.01), 0))
        levels = int(rng.integers(3, 6))
        parts += [_box((0, y, 0), (w, 0.012, d), 0) for y in np.linspace(0.05, h - 0.02, levels)]
        return np.stack(parts)
    if kind == "beam":
        y = u(1.0, 2.0)
        return _box((0, y, 0), (u(0.75, 1.5), u(0.06, 0.12), u(0.06, 0.12)), 0)[None]
    if kind == "pillar":
        s = u(0.12, 0.2)
        return _box((0, 1.25, 0), (s, 1.25, s), 0)[None]
    raise ValueError(f"unknown clutter type {kind!r}")


def place(obj: np.ndarray, xz: np.ndarray, yaw: float) -> np.ndarray:
    """Rotate an object (M, 7) by `yaw` about +Y and move its origin to (x, 0, z)."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = obj.copy()
    x, z = obj[:, 0], obj[:, 2]
    out[:, 0] = c * x + s * z + xz[0]
    out[:, 2] = -s * x + c * z + xz[1]
    out[:, 6] = obj[:, 6] + yaw
    return out


def generate_clutter(
    body_points: np.ndarray,
    anchors: np.ndarray,
    goal: np.ndarray,
    types: tuple[str, ...],
    rng: np.random.Generator,
    config: ClutterConfig = ClutterConfig(),
) -> list[np.ndarray]:
    """Objects (each boxes (M_i, 7)) around a motion. body_points (P, 3): posed surface samples;
    anchors (A, 3): points the objects crowd (pelvis positions along the motion); goal (3,)."""
    cfg = config
    pts = np.asarray(body_points, dtype=np.float64)
    boxes: list[np.ndarray] = []
    n_obj = int(rng.integers(cfg.objects[0], cfg.objects[1] + 1))
    for i in range(n_obj):
        support = i == 0 and rng.random() < cfg.support_prob and 0.3 <= goal[1] <= 1.3
        if support:
            kind = str(
                rng.choice([k for k in ("crate", "table", "shelf") if k in types] or ["crate"])
            )
            top = float(goal[1] - rng.uniform(0.02, 0.12))
            obj = make_object("crate" if kind == "shelf" else kind, rng, top=top)
            anchor = goal
        else:
            kind = str(rng.choice(types))
            obj = make_object(kind, rng)
            pick = rng.random()
            if pick < 0.3:
                anchor = goal
            elif pick < 0.8:
                anchor = anchors[rng.integers(len(anchors))]
            else:
                anchor = pts[rng.integers(len(pts))]
        theta = rng.uniform(0, 2 * np.pi)
        u = np.array([np.sin(theta), np.cos(theta)])
        yaw = float(rng.uniform(0, 2 * np.pi)) if kind != "wall" else float(theta)
        gap = rng.uniform(*cfg.gap_m)
        dist = cfg.start_distance_m
        placed = None
        for _ in range(cfg.slide_iterations):
            cand = place(obj, anchor[[0, 2]] + u * dist, yaw)
            clear = float(box_sdf_numpy(pts, cand).min())
            if abs(clear - gap) < 0.01:
                placed = cand
                break
            dist = max(0.0, dist - (clear - gap))
            placed = cand
        if placed is None:
            continue
        clear = float(box_sdf_numpy(pts, placed).min())
        if clear < cfg.min_clearance_m:
            continue
        if float(box_sdf_numpy(goal[None], placed)[0]) < 0.0:
            continue
        boxes.append(placed)
    return boxes
