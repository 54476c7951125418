"""Foot-contact labels from joint heights and speeds."""

from __future__ import annotations

import numpy as np

from models.skeleton import FEET

# Per foot joint (left/right ankle, left/right toe): contact when the joint is within this
# height of the floor and moves slower than CONTACT_SPEED_MPS.
CONTACT_HEIGHT_M = np.array([0.12, 0.12, 0.07, 0.07])
CONTACT_SPEED_MPS = 0.5


def foot_contacts(positions: np.ndarray, fps: float) -> np.ndarray:
    """(F, 22, 3) positions -> (F, 4) bool contacts for FEET."""
    feet = positions[:, list(FEET)]
    vel = np.gradient(feet, axis=0) * fps if len(feet) > 1 else np.zeros_like(feet)
    speed = np.linalg.norm(vel, axis=-1)
    return (feet[..., 1] < CONTACT_HEIGHT_M) & (speed < CONTACT_SPEED_MPS)
