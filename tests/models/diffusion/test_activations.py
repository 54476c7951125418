"""The CPU-cheap Mish is torch's Mish (values and gradients), and sampling restores the
oneDNN flag it turns off."""

import pytest
import torch
import torch.nn.functional as F

from models.diffusion.activations import Mish, mish
from models.diffusion.cpu import native_convolutions


def test_mish_matches_torch_in_value_and_gradient_over_a_wide_range():
    x = torch.linspace(-40.0, 40.0, 4001, dtype=torch.float32, requires_grad=True)
    ours = mish(x)
    (g_ours,) = torch.autograd.grad(ours.sum(), x)
    ref = F.mish(x)
    (g_ref,) = torch.autograd.grad(ref.sum(), x)
    assert torch.isfinite(ours).all() and torch.isfinite(g_ours).all()
    assert (ours - ref).abs().max() < 1e-5
    assert (g_ours - g_ref).abs().max() < 1e-5
    with torch.no_grad():  # the graph-free branch
        assert (Mish()(x) - ref).abs().max() < 1e-5


def test_mish_gradient_matches_finite_differences():
    x = (torch.randn(64, dtype=torch.float64) * 4).requires_grad_(True)
    assert torch.autograd.gradcheck(mish, (x,))


def test_native_convolutions_restores_the_flag_even_on_error():
    before = torch.backends.mkldnn.enabled

    @native_convolutions
    def inside() -> bool:
        return torch.backends.mkldnn.enabled

    @native_convolutions
    def fails() -> None:
        raise RuntimeError("boom")

    assert inside() is False
    with pytest.raises(RuntimeError):
        fails()
    assert torch.backends.mkldnn.enabled == before
