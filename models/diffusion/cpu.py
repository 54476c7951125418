"""CPU kernel choice for sampling.

The denoisers' convolutions are small (batch 1-4, 32-128 channels, 30-120 frames), and at these
sizes ATen's native Conv1d kernels beat oneDNN's (mkldnn) on the CPUs this runs on. The
result is the same convolution (float rounding aside).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import torch

P = ParamSpec("P")
R = TypeVar("R")


def native_convolutions(fn: Callable[P, R]) -> Callable[P, R]:
    """Run `fn` with oneDNN convolutions off."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        before = torch.backends.mkldnn.enabled
        torch.backends.mkldnn.enabled = False
        try:
            return fn(*args, **kwargs)
        finally:
            torch.backends.mkldnn.enabled = before

    return wrapper
