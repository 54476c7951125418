"""A procedural climbing wall (the climb task's sample scene): a floor plate, a vertical wall and
box holds on its face, seeded.

Frame: +Y up, meters. The wall's face is the plane z = 0; the wall, 1 m thick, is behind it
(z < 0: a thin slab would let a limb pass through it). It spans x in [-WIDTH/2, WIDTH/2] and
y in [0, HEIGHT]; a climber stands at z > 0 facing -Z. Holds sit on a jittered grid of rows
every ROW_M from FIRST_ROW_M, columns every COL_M; each is a box HOLD_W wide, HOLD_H tall,
protruding HOLD_D from the face. `hold_tops` gives the point on top of each hold, front half,
where a hand or foot goal goes.
"""

from __future__ import annotations

import numpy as np
import trimesh

VERSION = 2  # bump on any change to the geometry (cached GLBs are keyed by it)
WIDTH, HEIGHT, THICKNESS = 3.0, 3.6, 1.0
FLOOR = (4.0, 0.05, 3.5)  # x, y (thickness, below y = 0), z extent of the floor plate
ROW_M, FIRST_ROW_M, COL_M = 0.32, 0.30, 0.36
HOLD_W, HOLD_H, HOLD_D = 0.14, 0.05, 0.10
JITTER_M = 0.05


def hold_centers(seed: int = 0) -> np.ndarray:
    """(H, 3) centers of the holds' boxes."""
    rng = np.random.default_rng(seed)
    rows = np.arange(FIRST_ROW_M, HEIGHT - 0.3, ROW_M)
    cols = np.arange(-WIDTH / 2 + 0.3, WIDTH / 2 - 0.29, COL_M)
    out = []
    for r, y in enumerate(rows):
        shift = COL_M / 2 if r % 2 else 0.0  # staggered rows
        for x in cols + shift:
            if x > WIDTH / 2 - 0.2:
                continue
            jx, jy = rng.uniform(-JITTER_M, JITTER_M, 2)
            out.append((x + jx, y + jy, HOLD_D / 2))
    return np.array(out)


def hold_tops(seed: int = 0) -> np.ndarray:
    """(H, 3) the goal point of each hold: on its top face, 3 cm in front of the wall."""
    c = hold_centers(seed)
    return np.stack([c[:, 0], c[:, 1] + HOLD_H / 2, np.full(len(c), 0.03 + HOLD_D / 2)], 1)


def climbing_wall(seed: int = 0) -> trimesh.Trimesh:
    parts = [
        trimesh.creation.box(
            FLOOR,
            trimesh.transformations.translation_matrix(
                (0.0, -FLOOR[1] / 2, FLOOR[2] / 2 - THICKNESS - 0.5)
            ),
        ),
        trimesh.creation.box(
            (WIDTH, HEIGHT, THICKNESS),
            trimesh.transformations.translation_matrix((0.0, HEIGHT / 2, -THICKNESS / 2)),
        ),
    ]
    for c in hold_centers(seed):
        parts.append(
            trimesh.creation.box(
                (HOLD_W, HOLD_H, HOLD_D), trimesh.transformations.translation_matrix(c)
            )
        )
    return trimesh.util.concatenate(parts)
