"""The canonical frame: the start's floor point at the origin, facing +Z, +Y up (as the
training windows are), and its map to the world: p_w = R_y(yaw) p_c + origin."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class Frame:
    """Canonical -> world: p_w = R_y(yaw) p_c + origin."""

    origin: tuple[float, float, float]
    yaw: float  # radians, 0 = facing +Z, pi/2 = facing +X

    def _r(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def to_world(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p)  # as (n, 3) rows: one GEMM (a stacked matmul is 10x slower)
        return (p.reshape(-1, 3) @ self._r().T + np.asarray(self.origin)).reshape(p.shape)

    def to_canonical(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p)
        return ((p.reshape(-1, 3) - np.asarray(self.origin)) @ self._r()).reshape(p.shape)

    def to_world_torch(self, p: torch.Tensor) -> torch.Tensor:
        # as (n, 3) rows, one GEMM: a (..., n, 3) @ (3, 3) matmul is 1.8x slower on the
        # skinned mesh (120 x 13,380 vertices), with the same values
        rows = p.reshape(-1, 3) @ p.new_tensor(self._r()).T + p.new_tensor(self.origin)
        return rows.reshape(p.shape)

    def rotation_torch(self, dtype: torch.dtype | None = None) -> torch.Tensor:
        import torch

        return torch.as_tensor(self._r(), dtype=dtype or torch.float32)
