"""Skinned body model (stands in for SMPL): the CC0 MakeHuman base mesh on our 22-joint skeleton.

- `models.body.rig`: the source files (OBJ, rig, weights) parsed and posed into our T-pose.
- `models.body.mesh`: `BodyMesh` (arrays, shape fitting, one pose skinned; no torch) and
  `load_body_mesh`: what the API process needs.
- `models.body.model`: `BodyModel` (batched torch skinning, surface samples, boxes) and
  `load_body`.
- `models.body.boxes`: the upper / lower body boxes and the point helpers on them.

`BodyModel` and `load_body` are re-exported here, imported on first use (so that importing
`models.body.mesh` does not import torch).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from models.body.model import BodyModel, load_body

__all__ = ["BodyModel", "load_body"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from models.body import model

        return getattr(model, name)
    raise AttributeError(f"module 'models.body' has no attribute {name!r}")
