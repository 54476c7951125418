"""What the samplers need from a scene, behind one small interface, and the canonical frame.

Both stages work in a *canonical frame*: the start's floor point at the origin, facing +Z,
+Y up (as the training windows are). `Frame` (`models.frame`) maps canonical points to the
world and back.
An `Environment` answers, in world coordinates: the differentiable signed distance (m,
negative inside obstacles), the unsigned distance to the nearest surface (for BPS features),
the floor height, start validation and the end-effector suggestive path (A*). Two kinds:

- `SceneEnvironment` wraps an ingested `models.scene.Scene` (mesh SDF grid, libigl distances).
- `BoxEnvironment` holds oriented boxes (procedural clutter) with an exact analytic SDF, and a
  grid sampled from it for A*; the floor is the plane y = 0, open beyond the grid (starts and
  paths may leave the grid's bounds, as on a scene's open floor).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import torch

from models.frame import Frame as Frame  # re-exported: the samplers import it from here
from models.scene.config import SceneConfig
from models.scene.errors import InvalidStart, Unreachable
from models.scene.grid import GridSpec, OpenFloor, SdfGrid
from models.scene.path import PathPlanner, SuggestivePath
from models.scene.scene import Scene
from models.scene.walkable import Floor, WalkableMap


class Environment:
    """Interface (see the module docstring); subclasses implement the queries."""

    floor_y: float = 0.0

    def sdf(self, points: torch.Tensor) -> torch.Tensor:  # world, differentiable
        raise NotImplementedError

    def surface_distance(self, points: np.ndarray) -> np.ndarray:  # world, unsigned
        raise NotImplementedError

    def sdf_numpy(self, points: np.ndarray) -> np.ndarray:  # world
        raise NotImplementedError

    def validate_start(self, position) -> np.ndarray:
        raise NotImplementedError

    def end_effector_path(
        self, start: np.ndarray, goal: np.ndarray, n_frames: int, body_height_m: float = 1.70
    ) -> SuggestivePath:
        raise NotImplementedError


class SceneEnvironment(Environment):
    """A scene as the pipeline queries it. One is made per job: it remembers the suggestive
    paths it planned (validation plans the goal's path, Stage 1's path feature asks for the
    same one again, its ends rounded through the canonical frame)."""

    PATH_KEY_DECIMALS = 5  # 10 um: ends closer than this are the same request

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.floor_y = float(scene.floor.y)
        self._paths: dict[tuple, SuggestivePath | Exception] = {}

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        return self.scene.sdf(points)

    def sdf_numpy(self, points: np.ndarray) -> np.ndarray:
        return self.scene.sdf_numpy(points)

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        return self.scene.bps.distances(np.asarray(points))

    def validate_start(self, position) -> np.ndarray:
        return self.scene.validate_start(position)

    def end_effector_path(self, start, goal, n_frames, body_height_m=1.70) -> SuggestivePath:
        d = self.PATH_KEY_DECIMALS
        key = (
            tuple(np.round(np.asarray(start, np.float64), d)),
            tuple(np.round(np.asarray(goal, np.float64), d)),
            n_frames,
            round(body_height_m, d),
        )
        if key not in self._paths:
            try:
                self._paths[key] = self.scene.end_effector_path(
                    start, goal, n_frames, body_height_m
                )
            except (Unreachable, InvalidStart) as e:
                self._paths[key] = e
        found = self._paths[key]
        if isinstance(found, Exception):
            raise found
        return found


def box_sdf_numpy(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Signed distance from points (..., 3) to the union of boxes (M, 7) =
    [cx, cy, cz, hx, hy, hz, yaw] (yaw about +Y); +inf with no boxes."""
    p = np.asarray(points, dtype=np.float64)
    if len(boxes) == 0:
        return np.full(p.shape[:-1], np.inf)
    c, h, yaw = boxes[:, :3], boxes[:, 3:6], boxes[:, 6]
    rel = p[..., None, :] - c  # (..., M, 3)
    cs, sn = np.cos(yaw), np.sin(yaw)
    lx = cs * rel[..., 0] - sn * rel[..., 2]  # R^T rel with R = R_y(yaw)
    lz = sn * rel[..., 0] + cs * rel[..., 2]
    q = np.abs(np.stack([lx, rel[..., 1], lz], axis=-1)) - h
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return (outside + inside).min(axis=-1)


def box_sdf_torch(points: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Differentiable `box_sdf_numpy` (smooth almost everywhere)."""
    if boxes.shape[0] == 0:
        return torch.full(points.shape[:-1], 1e3, dtype=points.dtype)
    c, h, yaw = boxes[:, :3], boxes[:, 3:6], boxes[:, 6]
    rel = points[..., None, :] - c
    cs, sn = torch.cos(yaw), torch.sin(yaw)
    lx = cs * rel[..., 0] - sn * rel[..., 2]
    lz = sn * rel[..., 0] + cs * rel[..., 2]
    q = torch.stack([lx, rel[..., 1], lz], dim=-1).abs() - h
    outside = (q.clamp_min(0.0).square().sum(-1) + 1e-12).sqrt()
    inside = q.max(dim=-1).values.clamp_max(0.0)
    return (outside + inside).min(dim=-1).values


class BoxEnvironment(Environment):
    """Oriented boxes on the floor plane y = floor_y (procedural clutter: 0), world frame."""

    def __init__(
        self,
        boxes: np.ndarray,
        config: SceneConfig | None = None,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
        voxel: float = 0.04,
        floor_y: float = 0.0,
    ) -> None:
        self.boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
        self.config = config or SceneConfig()
        self.floor_y = float(floor_y)
        self.voxel = voxel
        if bounds is None:
            lo, hi = np.array([-3.0, 0.0, -3.0]), np.array([3.0, 2.6, 3.0])
        else:
            lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        self.lo, self.hi = lo, hi
        self._boxes_t = torch.as_tensor(self.boxes, dtype=torch.float32)

    def sdf_numpy(self, points: np.ndarray) -> np.ndarray:
        """Obstacle SDF including the floor half-space y < 0."""
        p = np.asarray(points, dtype=np.float64)
        return np.minimum(box_sdf_numpy(p, self.boxes), p[..., 1] - self.floor_y)

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        floor = points[..., 1] - self.floor_y
        if len(self.boxes) == 0:
            return floor
        return torch.minimum(box_sdf_torch(points, self._boxes_t.to(points.dtype)), floor)

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        return np.abs(self.sdf_numpy(points))

    @cached_property
    def grid(self) -> SdfGrid:
        shape = tuple(int(v) for v in np.ceil((self.hi - self.lo) / self.voxel).astype(int) + 1)
        spec = GridSpec(tuple(float(v) for v in self.lo), float(self.voxel), shape)
        values = self.sdf_numpy(spec.points()).reshape(shape).astype(np.float32)
        # the floor plane is open beyond the boxes' grid, as the analytic SDF says
        floor = OpenFloor(
            self.floor_y,
            (float(self.lo[0]), float(self.lo[2])),
            (float(self.hi[0]), float(self.hi[2])),
        )
        return SdfGrid(values, spec, floor)

    @cached_property
    def planner(self) -> PathPlanner:
        return PathPlanner(self.grid, Floor(self.floor_y, "implicit", 1.0), self.config)

    @cached_property
    def walkable(self) -> WalkableMap:
        return WalkableMap(
            self.grid, Floor(self.floor_y, "implicit", 1.0), self.config.body_radius_m, self.config
        )

    def validate_start(self, position) -> np.ndarray:
        return self.walkable.validate_start(position)

    def end_effector_path(self, start, goal, n_frames, body_height_m=1.70) -> SuggestivePath:
        return self.planner.end_effector_path(
            np.asarray(start), np.asarray(goal), n_frames, body_height_m
        )
