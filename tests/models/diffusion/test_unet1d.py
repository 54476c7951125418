import pytest
import torch

from models.diffusion.unet1d import UNet1d


def test_unet_shapes_conditioning_and_gradients():
    torch.manual_seed(0)
    net = UNet1d(18, base=16, mults=(1, 2, 4), cond_dim=10)
    x = torch.randn(3, 18, 120)
    t = torch.tensor([0, 500, 999])
    cond = torch.randn(3, 10)
    y = net(x, t, cond)
    assert y.shape == (3, 18, 120)
    y.square().mean().backward()
    assert all(p.grad is not None for p in net.parameters() if p.requires_grad)


def test_fresh_adagn_ignores_the_condition_and_control_adds_to_skips():
    torch.manual_seed(1)
    net = UNet1d(6, base=16, mults=(1, 2), cond_dim=4).eval()
    x = torch.randn(2, 6, 32)
    t = torch.tensor([10, 10])
    # zero-initialized AdaGN: the condition only enters through the (zero) scale / shift
    a = net(x, t, torch.randn(2, 4))
    b = net(x, t, torch.randn(2, 4))
    assert torch.allclose(a, b)
    emb = net.embed(t, None)
    h, skips = net.encode(x, emb)
    zeros = [torch.zeros_like(s) for s in skips] + [torch.zeros_like(h)]
    assert torch.allclose(net(x, t, control=zeros), net(x, t))
    bumped = [torch.zeros_like(s) for s in skips] + [torch.ones_like(h)]
    assert not torch.allclose(net(x, t, control=bumped), net(x, t))


def test_unet_rejects_lengths_it_cannot_halve():
    net = UNet1d(4, base=16, mults=(1, 2, 4))
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(1, 4, 30), torch.tensor([1]))
